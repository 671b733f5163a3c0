"""The gaps and ablation stages and the data stage's dvs_source and generator settings, on the stand-ins."""

import dataclasses
import json

import pandas as pd
import pytest
from test_reproduce import TINY, _run, stand_ins  # noqa: F401 (fixture)

from rgbdvs import reproduce
from rgbdvs.stats import VERDICTS


def test_gaps_and_ablation_stages_write_their_tables(tmp_path, stand_ins):  # noqa: F811
    result = _run(tmp_path, stages=["gaps", "ablation"])
    out = tmp_path / "results" / "tiny"
    gaps = pd.read_csv(out / "gaps.csv")
    assert (out / "gaps.png").stat().st_size > 0
    assert set(zip(gaps["model_a"], gaps["model_b"])) == {("A1", "A0"), ("A1", "W-Net")}
    assert set(gaps["set"].astype(str)) == {"A", "B"}
    a1_a0 = gaps[(gaps["model_b"] == "A0") & (gaps["metric"] == "tm") & (gaps["condition"] == "all")]
    assert set(a1_a0["verdict"]) <= set(VERDICTS) and (a1_a0["ci_low"] <= a1_a0["ci_high"]).all()
    ablation = pd.read_csv(out / "ablation.csv")
    assert set(ablation["mode"]) == {"zero", "swap"} and set(ablation["set"]) == {"A", "B"}
    assert set(ablation["model"]) == {"A1"}
    tm = ablation[(ablation["metric"] == "tm") & (ablation["subset"] == "all")]
    assert ((tm["ablated"] - tm["intact"] - tm["change"]).abs() < 1e-9).all()
    names = [r.name for r in result.stages]
    assert "gaps" in names and "ablation" in names and "evaluate/A_A1_seed0" in names
    again = _run(tmp_path, stages=["gaps", "ablation"])  # cached the second time
    assert all(r.cached for r in again.stages if r.name in ("gaps", "ablation"))


def test_data_stage_key_and_writer_get_the_dvs_source(tmp_path, monkeypatch, stand_ins):  # noqa: F811
    seen = []
    fake = __import__("sys").modules["rgbdvs.data"]
    plain = fake.write_dataset

    def write_dataset(root, set_name, *, dvs_source="linear", **kwargs):
        seen.append(dvs_source)
        plain(root, set_name, **kwargs)

    monkeypatch.setattr(fake, "write_dataset", write_dataset)
    _run(tmp_path, stages=["data"])
    linear_key = json.loads((tmp_path / "runs" / "tiny" / "data" / "A" / "reproduce_key.json").read_text())
    assert "dvs_source" not in linear_key  # implicit for linear: ci/medium keys unchanged
    _run(tmp_path, scale=dataclasses.replace(TINY, dvs_source="carla"), stages=["data"])
    carla_key = json.loads((tmp_path / "runs" / "tiny" / "data" / "A" / "reproduce_key.json").read_text())
    assert carla_key["dvs_source"] == "carla" and seen == ["linear", "linear", "carla", "carla"]
    assert reproduce._hash(linear_key) != reproduce._hash(carla_key)


def test_a_scale_with_generator_settings_keys_and_writes_them(tmp_path, monkeypatch, stand_ins):  # noqa: F811
    seen = []
    fake = __import__("sys").modules["rgbdvs.data"]
    plain = fake.write_dataset

    def write_dataset(root, set_name, *, degradation=None, **kwargs):
        seen.append(degradation)
        plain(root, set_name, **kwargs)

    monkeypatch.setattr(fake, "write_dataset", write_dataset)
    _run(tmp_path, stages=["data"], sets=("A",))
    today = json.loads((tmp_path / "runs" / "tiny" / "data" / "A" / "reproduce_key.json").read_text())
    assert "degradation" not in today and seen == [None]  # no setting: keys and writer as before
    dark = dataclasses.replace(TINY, degradation={"night_light": 0.1, "lamp_occlusion": True})
    _run(tmp_path, scale=dark, stages=["data"], sets=("A",))
    key = json.loads((tmp_path / "runs" / "tiny" / "data" / "A" / "reproduce_key.json").read_text())
    assert key["degradation"] == {"night_light": 0.1, "lamp_occlusion": True}
    assert (seen[1].night_light, seen[1].lamp_occlusion, seen[1].read_noise) == (0.1, True, 6.0)
    for name in ("ci", "medium", "converged"):  # the committed scales' data keys hold no setting
        assert not reproduce._degradation(reproduce.get_scale(name))


def test_bad_generator_settings_of_a_scale_are_named():
    with pytest.raises(ValueError, match="night_light"):
        dataclasses.replace(TINY, degradation={"night_light": -1.0})
    with pytest.raises(ValueError, match=r"unknown generator setting\(s\) \['brightness'\].*valid: night_light"):
        dataclasses.replace(TINY, degradation={"brightness": 2.0})
    with pytest.raises(ValueError, match="Scale.dvs_source"):
        dataclasses.replace(TINY, degradation={"dvs_source": "carla"})

"""The gaps and ablation stages and the data stage's dvs_source and generator settings, on the stand-ins."""

import dataclasses
import json

import pandas as pd
import pytest
from test_reproduce import TINY, _run, stand_ins  # noqa: F401 (fixture)

from rgbdvs import reproduce
from rgbdvs.committed import data_key


def test_gaps_and_ablation_stages_write_their_tables(tmp_path, stand_ins):  # noqa: F811
    result = _run(tmp_path, stages=["gaps", "ablation"])
    out = tmp_path / "results" / "tiny"
    gaps = pd.read_csv(out / "gaps.csv")
    assert (out / "gaps.png").stat().st_size > 0
    assert set(zip(gaps["model_a"], gaps["model_b"])) == {("A1", "A0"), ("A1", "W-Net")}
    assert set(gaps["set"].astype(str)) == {"A", "B"}
    a1_a0 = gaps[(gaps["model_b"] == "A0") & (gaps["metric"] == "tm") & (gaps["condition"] == "all")]
    assert "verdict" not in gaps and (a1_a0["ci_low"] <= a1_a0["ci_high"]).all()  # exploratory: no verdicts
    assert (a1_a0["family"].isna() | (a1_a0["family"] == "")).all() and a1_a0["p_holm"].isna().all()
    subsets = gaps[gaps["condition"] != "all"]  # each family's Holm p is at least its rows' own p
    assert (subsets["p_holm"].dropna() >= subsets.loc[subsets["p_holm"].notna(), "p_welch"] - 1e-12).all()
    ablation = pd.read_csv(out / "ablation.csv")
    assert set(ablation["mode"]) == {"zero", "swap", "swap_matched"} and set(ablation["set"]) == {"A", "B"}
    assert set(ablation["model"]) == {"A1"}
    tm = ablation[(ablation["metric"] == "tm") & (ablation["subset"] == "all")]
    assert ((tm["ablated"] - tm["intact"] - tm["change"]).abs() < 1e-9).all()
    assert ((tm["ci_low"] <= tm["change"] + 1e-12) & (tm["change"] <= tm["ci_high"] + 1e-12)).all()
    assert set(pd.read_csv(out / "ablation_ci.csv")["seeds"]) == {1}  # A1's one seed here; next test: two
    names = [r.name for r in result.stages]
    assert "gaps" in names and "ablation" in names and "evaluate/A_A1_seed0" in names
    again = _run(tmp_path, stages=["gaps", "ablation"])  # cached the second time
    assert all(r.cached for r in again.stages if r.name in ("gaps", "ablation"))


def test_a_run_trained_here_is_rescored_from_its_committed_weights_as_a_fresh_clone_would(
        tmp_path, stand_ins, monkeypatch):  # noqa: F811
    """Stages after a run's evaluation read its committed float16 weights even where runs/ still holds
    the full best.pt, so that rerunning them here and on a fresh clone scores the same weights."""
    import shutil

    import rgbdvs.checkpoint

    only = dict(models=("A1",), sets=("A",), stages=["ablation"])
    _run(tmp_path, **{**only, "stages": ["evaluate", "ablation"]})  # evaluating the run commits it
    out = tmp_path / "results" / "tiny"
    assert (out / "runs" / "A_A1_seed0" / "best.compact.pt").is_file()
    loaded, load_compact, load_checkpoint = [], rgbdvs.checkpoint.load_compact, rgbdvs.checkpoint.load_checkpoint
    monkeypatch.setattr(rgbdvs.checkpoint, "load_compact", lambda p, **k: (loaded.append(p.name), load_compact(p, **k))[1])
    monkeypatch.setattr(rgbdvs.checkpoint, "load_checkpoint",
                        lambda p, **k: (loaded.append(p.name), load_checkpoint(p, **k))[1])
    here = _run(tmp_path, force=["ablation"], **only)
    assert {r.name: r.source for r in here.stages}["train/A/A1/seed0"] != "committed"  # runs/ has its best.pt
    assert loaded == ["best.compact.pt"]
    on_this_machine = (out / "ablation.csv").read_bytes()
    shutil.rmtree(tmp_path / "runs")  # a fresh clone: the committed float16 weights only
    _run(tmp_path, force=["ablation"], **only)  # set A generated again: the forced ablation reads it
    assert stand_ins == ["A", "A"]
    assert loaded == ["best.compact.pt"] * 2 and (out / "ablation.csv").read_bytes() == on_this_machine


def test_the_ablation_ci_averages_a1s_seeds_and_covers_their_mean(tmp_path, stand_ins):  # noqa: F811
    two = dataclasses.replace(TINY, name="tiny-two", seeds=(0, 1))
    _run(tmp_path, scale=two, models=("A1",), sets=("A",), stages=["ablation"])
    out = tmp_path / "results" / two.name
    ci = pd.read_csv(out / "ablation_ci.csv")
    assert set(ci["mode"]) == {"zero", "swap", "swap_matched"} and set(ci["model_a"]) == {f"A1-{m}" for m in ci["mode"]}
    assert set(ci["metric"]) == {"tm", "mae", "iou"} and set(ci["seeds"]) == {2} and "verdict" not in ci
    assert {"time_of_day", "weather"} <= set(ci["condition"])
    changes = pd.read_csv(out / "ablation.csv")
    tm = changes[(changes["metric"] == "tm") & (changes["subset"] == "all")]
    seed_mean = tm.groupby("mode")["change"].mean()  # the mean over seeds of each seed's change
    overall = ci[(ci["condition"] == "all") & (ci["metric"] == "tm")].set_index("mode")
    for mode, change in seed_mean.items():
        assert overall.loc[mode, "difference"] == pytest.approx(change)
        assert overall.loc[mode, "ci_low"] <= change <= overall.loc[mode, "ci_high"]


def test_claims_stage_decides_the_claims_of_exactly_the_plans_runs(tmp_path, stand_ins):  # noqa: F811
    from rgbdvs.analysis.claims import claim_rows, fit_table, training_ledger
    from rgbdvs.analysis.stats import load_per_sample

    _run(tmp_path, stages=["claims"])
    out = tmp_path / "results" / "tiny"
    eval_dir = out / "eval"
    plan = reproduce.make_plan(TINY, seeds=None, models=None, sets=("A", "B"), device="cpu", out=tmp_path / "results",
                               runs=tmp_path / "runs", data_root=None, progress=False)
    stops = {t: (c.early_stop_patience, c.max_epochs) for t, c in ((t, plan.train_config(t.model, t.seed))
                                                                   for t in plan.run_list())}
    logs = {t: pd.read_csv(out / "logs" / f"{t}.csv") for t in plan.run_list()}
    expected = claim_rows(load_per_sample(eval_dir), n_boot=reproduce.CLAIMS_BOOT, seed=reproduce.CLAIMS_SEED,
                          train_tm=fit_table(training_ledger(logs, stops)))
    # a stale per-sample table of a run outside the plan (another seed) must not enter the verdicts
    stale = pd.read_csv(eval_dir / "A_A0_seed0_per_sample.csv").assign(tm=9.0)
    stale.to_csv(eval_dir / "A_A0_seed7_per_sample.csv", index=False)
    (out / "claims.csv").unlink()
    again = _run(tmp_path, stages=["claims"])
    assert not {r.name: r.cached for r in again.stages}["claims"]
    claims = pd.read_csv(out / "claims.csv")
    comparative = claims[claims["quantity"] != "FPS"].reset_index(drop=True)
    pd.testing.assert_frame_equal(comparative[["claim", "estimate", "ci_low", "ci_high", "verdict"]],
                                  expected[["claim", "estimate", "ci_low", "ci_high", "verdict"]], check_dtype=False)
    speed = claims[claims["quantity"] == "FPS"]
    assert set(speed["set"]) == {"A", "B"} and set(speed["verdict"]) <= {"held", "did not hold"}
    assert claims["basis"].nunique() == 1 and claims["basis"].iloc[0].startswith("A0/A1: ")
    assert "early-stopped" in claims["basis"].iloc[0]
    table = (out / "claims.md").read_text().splitlines()
    assert table[0].startswith("Training: ") and len(table) == 4 + len(claims) + 2
    assert all(line.count(" | ") == 7 for line in table[2:-2])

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
    assert "degradation" not in today and seen == [None]  # no setting: none in the key, none given to the writer
    dark = dataclasses.replace(TINY, degradation={"night_light": 0.1, "lamp_occlusion": True})
    _run(tmp_path, scale=dark, stages=["data"], sets=("A",))
    key = json.loads((tmp_path / "runs" / "tiny" / "data" / "A" / "reproduce_key.json").read_text())
    assert key["degradation"] == {"night_light": 0.1, "lamp_occlusion": True}
    assert (seen[1].night_light, seen[1].lamp_occlusion, seen[1].read_noise) == (0.1, True, 6.0)
    for name in ("ci", "medium", "converged"):  # the committed scales' data keys hold no setting
        assert "degradation" not in data_key(reproduce.get_scale(name), "A")


def test_bad_generator_settings_of_a_scale_are_named():
    with pytest.raises(ValueError, match="night_light"):
        dataclasses.replace(TINY, degradation={"night_light": -1.0})
    with pytest.raises(ValueError, match=r"unknown generator setting\(s\) \['brightness'\].*valid: night_light"):
        dataclasses.replace(TINY, degradation={"brightness": 2.0})
    with pytest.raises(ValueError, match="Scale.dvs_source"):
        dataclasses.replace(TINY, degradation={"dvs_source": "carla"})

"""Scales by name, and the key of a scale's generated data (``committed.data_key``): what the data
verb writes into a set's folder, hands to the generator, and replaces when it changes."""

from __future__ import annotations

import dataclasses
import json
import sys

import pytest
from standins import TINY, install_fake_data

from rgbdvs.committed import data_key, key_hash
from rgbdvs.scales import SCALES, SET_MARKER, get_scale, written_key

CARLA = dataclasses.replace(TINY, dvs_source="carla")
DARK = dataclasses.replace(TINY, degradation={"night_light": 0.1, "lamp_occlusion": True})


def test_scales_registry_and_env_var(monkeypatch):
    assert set(SCALES) == {"ci", "medium", "converged", "paper", "converged_night3", "converged_night10"}
    assert get_scale("paper").image_size == 128 and get_scale("paper").max_epochs is None
    monkeypatch.delenv("RGBDVS_SCALE", raising=False)
    assert get_scale().name == "ci"
    monkeypatch.setenv("RGBDVS_SCALE", "medium")
    assert get_scale().name == "medium"
    with pytest.raises(KeyError, match="unknown scale 'huge'; known scales: ci, medium, converged, paper"):
        get_scale("huge")


def test_a_data_key_names_the_dvs_source_and_generator_settings_only_where_not_the_default():
    plain = data_key(TINY, "A")
    assert plain == {"set": "A", "sizes": TINY.sizes, "seed": TINY.data_seed, "image_size": TINY.image_size}
    assert data_key(CARLA, "A") == {**plain, "dvs_source": "carla"}
    assert data_key(DARK, "A") == {**plain, "degradation": {"night_light": 0.1, "lamp_occlusion": True}}
    assert len({key_hash(data_key(s, "A")) for s in (TINY, CARLA, DARK)}) == 3
    for name in ("ci", "medium"):  # their committed data: linear DVS, today's generator
        assert set(data_key(get_scale(name), "A")) == set(plain)
    assert "degradation" not in data_key(get_scale("converged"), "A")


@pytest.fixture
def writes(monkeypatch):
    """The fake generator's calls: (set, the settings beyond sizes, seed and size)."""
    install_fake_data(monkeypatch)
    fake, seen = sys.modules["rgbdvs.data"], []
    plain = fake.write_dataset

    def write_dataset(root, set_name, **kwargs):
        seen.append((set_name, {k: v for k, v in kwargs.items() if k in ("dvs_source", "degradation")}))
        plain(root, set_name, **kwargs)

    monkeypatch.setattr(fake, "write_dataset", write_dataset)
    return seen


def test_a_generated_set_holds_its_key_and_the_generator_gets_the_settings_it_names(tmp_path, writes):
    for i, scale in enumerate((TINY, CARLA, DARK)):
        root = tmp_path / str(i)
        assert scale.write_set("A", root) == data_key(scale, "A") == written_key(root)
        assert json.loads((root / SET_MARKER).read_text()) == data_key(scale, "A")
    (_, linear), (_, carla), (_, dark) = writes
    assert linear == {} and carla == {"dvs_source": "carla"}
    assert set(dark) == {"degradation"}
    assert (dark["degradation"].night_light, dark["degradation"].lamp_occlusion, dark["degradation"].read_noise) == (
        0.1, True, 6.0)  # the camera's own read noise where the scale does not set it


def test_a_set_of_another_configuration_in_the_folder_is_replaced(tmp_path, writes):
    root = tmp_path / "A"
    TINY.write_set("A", root)
    (root / "extra.png").write_bytes(b"a sample of this configuration")
    TINY.write_set("A", root)  # the same key: resumed in place
    assert (root / "extra.png").exists()
    CARLA.write_set("A", root)
    assert not (root / "extra.png").exists() and written_key(root) == data_key(CARLA, "A")
    assert [s for s, _ in writes] == ["A", "A", "A"]


def test_bad_generator_settings_of_a_scale_are_named():
    with pytest.raises(ValueError, match="night_light"):
        dataclasses.replace(TINY, degradation={"night_light": -1.0})
    with pytest.raises(ValueError, match=r"unknown generator setting\(s\) \['brightness'\].*valid: night_light"):
        dataclasses.replace(TINY, degradation={"brightness": 2.0})
    with pytest.raises(ValueError, match="Scale.dvs_source"):
        dataclasses.replace(TINY, degradation={"dvs_source": "carla"})

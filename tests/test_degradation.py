"""The generator's degradation settings: validation, metadata, defaults byte-identical, effects."""

import dataclasses
import hashlib
import json

import numpy as np
import pytest
from test_synthetic import _street

from rgbdvs.data import write_dataset
from rgbdvs.synthetic.degradation import Degradation, resolve_degradation
from rgbdvs.synthetic import CameraModel, Scene, UniformGround, generate_sample, render_sample

S = 16
ARRAYS = ("rgb", "dvs", "seg_palette", "mask", "depth_gray", "depth_m")


def assert_same_sample(a, b):
    for name in ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.tobytes() == y.tobytes(), name
    assert all(x.tobytes() == y.tobytes() for x, y in zip(a.events, b.events))
    assert json.dumps(a.meta, sort_keys=True) == json.dumps(b.meta, sort_keys=True)


# ---- the dataclass ----------------------------------------------------------------------------
def test_defaults_are_the_cameras_own_and_record_nothing():
    d, cam = Degradation(), CameraModel()
    assert (d.read_noise, d.gain_cap) == (cam.read_noise_e, cam.max_gain)
    assert d.non_default_fields() == {} and not d.changes_camera and not d.noisy_dvs
    assert Degradation(night_light=1, read_noise=6, gain_cap=3) == d  # ints equal the default floats


def test_non_default_fields_only_in_field_order():
    d = Degradation(lamp_occlusion=True, night_light=0.1, dvs_source="carla", refractory_ns=500)
    assert d.non_default_fields() == {"night_light": 0.1, "lamp_occlusion": True, "dvs_source": "carla",
                                      "refractory_ns": 500}
    assert list(d.non_default_fields()) == ["night_light", "lamp_occlusion", "dvs_source", "refractory_ns"]


@pytest.mark.parametrize("d", [Degradation(), Degradation(night_light=1 / 3, sigma_cp=0.03),
                               Degradation(read_noise=24.0, gain_cap=1.5, lamp_occlusion=True,
                                           dvs_source="carla", sigma_cm=0.05, refractory_ns=10)])
def test_from_meta_round_trips_json_and_csv_strings(d):
    meta = {"index": 3, "dvs_source": "linear"} | d.non_default_fields()
    assert Degradation.from_meta(meta) == d
    as_csv = {k: str(v) for k, v in meta.items()} | {"visibility_m": ""}  # csv cells are strings
    assert Degradation.from_meta(as_csv) == d


@pytest.mark.parametrize("field, value", [("night_light", 0.0), ("night_light", -1.0), ("night_light", float("nan")),
                                          ("read_noise", -0.5), ("read_noise", "6"), ("gain_cap", 0.1),
                                          ("gain_cap", float("inf")), ("lamp_occlusion", 1),
                                          ("dvs_source", "esim"), ("sigma_cp", -0.01), ("sigma_cm", True),
                                          ("refractory_ns", -1), ("refractory_ns", 1.5)])
def test_bad_values_raise_naming_field_and_value(field, value):
    with pytest.raises(ValueError, match=f"Degradation.{field}") as info:
        Degradation(**{field: value})
    assert repr(value) in str(info.value)


def test_resolve_folds_in_dvs_source_and_refuses_contradictions():
    assert resolve_degradation(None, None, where="x") == Degradation()
    assert resolve_degradation(None, "carla", where="x") == Degradation(dvs_source="carla")
    d = Degradation(dvs_source="carla", night_light=0.5)
    assert resolve_degradation(d, "carla", where="x") is d
    with pytest.raises(ValueError, match="contradicts"):
        resolve_degradation(d, "linear", where="x")
    with pytest.raises(ValueError, match="contradicts"):
        generate_sample("A", "test", 0, image_size=S, dvs_source="carla", degradation=Degradation())
    with pytest.raises(ValueError, match="camera or by degradation"):
        render_sample(_street("night"), {}, image_size=S, camera=CameraModel(), degradation=Degradation(read_noise=12))


# ---- defaults: the generator without settings, byte for byte -------------------------------------
@pytest.mark.parametrize("source", ["linear", "carla"])
@pytest.mark.parametrize("set_name, split, index", [("A", "test", 1), ("B", "val", 2), ("A", "train", 5)])
def test_default_settings_give_the_samples_of_no_settings(source, set_name, split, index):
    today = generate_sample(set_name, split, index, image_size=S, dvs_source=source)
    assert_same_sample(generate_sample(set_name, split, index, image_size=S, degradation=Degradation(dvs_source=source)),
                       today)
    if source == "linear":
        assert_same_sample(generate_sample(set_name, split, index, image_size=S), today)
    assert set(today.meta) >= {"exposure_gain", "dvs_source"}
    assert not set(today.meta) & (set(Degradation().__dataclass_fields__) - {"dvs_source"})


def _tree_digest(root) -> str:
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.is_file():
            h.update(str(p.relative_to(root)).encode() + p.read_bytes())
    return h.hexdigest()


@pytest.mark.parametrize("source", ["linear", "carla"])
def test_write_dataset_with_default_settings_writes_the_files_of_no_settings(tmp_path, source):
    sizes = {"train": 1, "val": 1, "test": 2}
    kwargs = dict(sizes=sizes, image_size=S, workers=0, progress=False)
    write_dataset(tmp_path / "old", "A", dvs_source=source, **kwargs)
    write_dataset(tmp_path / "new", "A", degradation=Degradation(dvs_source=source), **kwargs)
    assert _tree_digest(tmp_path / "old") == _tree_digest(tmp_path / "new")
    with pytest.raises(ValueError, match="night_light"):  # a root of other settings is not reused
        write_dataset(tmp_path / "old", "A", degradation=Degradation(dvs_source=source, night_light=0.5), **kwargs)


def test_write_dataset_records_non_default_settings(tmp_path):
    d = Degradation(night_light=0.1, lamp_occlusion=True)
    write_dataset(tmp_path, "A", sizes={"train": 0, "val": 0, "test": 1}, splits=("test",), image_size=S,
                  workers=0, progress=False, degradation=d)
    rec = json.loads(next((tmp_path / "TeSet" / "meta").glob("*.json")).read_text())
    assert rec["night_light"] == 0.1 and rec["lamp_occlusion"] is True and "read_noise" not in rec
    header = (tmp_path / "Te2" / "metadata.csv").read_text().splitlines()[0].split(",")
    assert header[-2:] == ["night_light", "lamp_occlusion"]
    assert write_dataset(tmp_path, "A", sizes={"train": 0, "val": 0, "test": 1}, splits=("test",), image_size=S,
                         workers=0, progress=False, degradation=d) == {"test": 0}  # resumes


# ---- each setting does what it says ---------------------------------------------------------------
def _luma(rgb):
    return rgb.astype(float) @ np.array([0.2989, 0.587, 0.114])


def test_night_light_scales_night_radiance_and_leaves_day_alone():
    full = render_sample(_street("night"), {}, image_size=32, noise_seed=1, keep_linear=True)
    dim = render_sample(_street("night"), {}, image_size=32, noise_seed=1, keep_linear=True,
                        degradation=Degradation(night_light=0.1))
    assert full.meta["exposure_gain"] == dim.meta["exposure_gain"] == 3.0  # the capped gain at night
    np.testing.assert_allclose(dim.linear, full.linear * np.float32(0.1), rtol=1e-6)
    assert _luma(dim.rgb).mean() < 0.5 * _luma(full.rgb).mean()
    assert dim.meta["night_light"] == 0.1 and "night_light" not in full.meta
    day = render_sample(_street("noon"), {}, image_size=32, noise_seed=1)
    day_dim = render_sample(_street("noon"), {}, image_size=32, noise_seed=1, degradation=Degradation(night_light=0.1))
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(day_dim, name), getattr(day, name))


def _flat_night_ground():
    return Scene(ground=UniformGround("road", (0.3, 0.3, 0.3)), time_of_day="night", ego_headlights=False)


@pytest.mark.parametrize("low, high", [(6.0, 12.0), (6.0, 24.0), (12.0, 24.0)])
def test_more_read_noise_more_pixel_spread_on_a_flat_region(low, high):
    def spread(read_noise):  # the difference of two noise draws: no scene structure left
        d = Degradation(read_noise=read_noise)
        a, b = (render_sample(_flat_night_ground(), {}, image_size=32, noise_seed=k, degradation=d) for k in (1, 2))
        ground = a.mask[:, 1].astype(bool)  # road pixels
        return (_luma(a.rgb) - _luma(b.rgb))[ground].std()

    assert spread(high) > 1.3 * spread(low)


def test_lower_gain_cap_darkens_the_night_and_is_recorded():
    capped = render_sample(_street("night"), {}, image_size=32, noise_seed=1, degradation=Degradation(gain_cap=1.0))
    today = render_sample(_street("night"), {}, image_size=32, noise_seed=1)
    assert capped.meta["exposure_gain"] == 1.0 and capped.meta["gain_cap"] == 1.0
    assert _luma(capped.rgb).mean() < _luma(today.rgb).mean()


def test_changed_settings_keep_the_scene_labels():
    d = Degradation(night_light=0.1, read_noise=24.0, lamp_occlusion=True, dvs_source="carla", sigma_cp=0.05)
    a = generate_sample("A", "test", 1, image_size=S, degradation=d)
    b = generate_sample("A", "test", 1, image_size=S)
    for name in ("seg_palette", "mask", "depth_gray", "depth_m"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert {k: a.meta[k] for k in d.non_default_fields()} == d.non_default_fields()
    assert dataclasses.replace(d) == Degradation.from_meta(a.meta)

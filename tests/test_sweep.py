"""The sweep test set (levels per sample, stored, readable, apart from the data) and the RGB
signal measures on its x-axis."""

import json

import numpy as np
import pytest

from rgbdvs.data import AuthorsLayoutDataset
from rgbdvs.synthetic.degradation import Degradation
from rgbdvs.synthetic.rgb_signal import MEASURE_NAMES, boundary_mask, boundary_pairs, class_labels, noise_sd_8bit, rgb_signal
from rgbdvs.synthetic.sweep import (DVS_MODELS, SWEEP_LEVELS, SWEEP_STREAM, sweep_degradation, sweep_levels,
                          write_sweep_set)
from rgbdvs.synthetic import sample_scene

S = 16
N = 4


# ---- the RGB signal measures --------------------------------------------------------------------
def test_boundaries_of_a_two_class_image():
    labels = np.array([[[1, 1, 2], [1, 1, 2], [0, 0, 0]]])  # (V=1, 3, 3)
    a, b = boundary_pairs(labels)
    assert (labels[a] != labels[b]).all() and len(a[0]) == 2 + 3  # 2 across the column edge, 3 down to row 2
    np.testing.assert_array_equal(boundary_mask(labels)[0], [[0, 1, 1], [1, 1, 1], [1, 1, 1]])
    mask = np.zeros((1, 6, 2, 2), np.uint8)
    mask[0, 4, 0, 0] = mask[0, 1, 1, 1] = 1
    np.testing.assert_array_equal(class_labels(mask)[0], [[5, 0], [0, 2]])


def test_measures_on_hand_built_arrays():
    rgb = np.full((1, 4, 4, 3), 5, np.uint8)  # dark everywhere
    rgb[0, :, 2:] = 200  # except the right half, a bright class
    mask = np.zeros((1, 6, 4, 4), np.uint8)
    mask[0, 1, :, :2], mask[0, 5, :, 2:] = 1, 1  # road | vehicle along column 2
    dvs = np.zeros((1, 2, 4, 4), np.uint8)
    dvs[0, 0, :, 1] = 255  # events on the dark side of the boundary
    m = rgb_signal(rgb, dvs, mask, read_noise_e=6.0)
    assert set(m) == set(MEASURE_NAMES)
    assert m["mean_luma"] == pytest.approx((5 + 200) / 2 * 0.9999)
    assert m["dark_share"] == 0.5
    assert m["boundary_dark_evented_share"] == 0.5  # column 1 of the boundary columns 1 and 2
    assert m["boundary_cnr"] > 20


def test_noise_sd_grows_with_read_noise_and_level():
    low, high = noise_sd_8bit(np.array([0.0, 5.0, 100.0]), read_noise_e=6.0), noise_sd_8bit(
        np.array([0.0, 5.0, 100.0]), read_noise_e=24.0)
    assert (high > low).all()
    assert high[0] == pytest.approx(4 * low[0], rel=0.01)  # read noise alone at black
    assert low[0] == pytest.approx(255 * 0.03 / 0.14 * 12.92 * 6 / 4000, rel=0.02)  # tone curve's toe slope


# ---- levels --------------------------------------------------------------------------------------
def test_levels_are_drawn_per_sample_and_repeat_for_a_seed():
    draws = [sweep_levels("A", i, seed=0) for i in range(60)]
    assert draws == [sweep_levels("A", i, seed=0) for i in range(60)]
    assert draws != [sweep_levels("A", i, seed=1) for i in range(60)]
    for axis, levels in SWEEP_LEVELS.items():
        assert {d[axis] for d in draws} == set(levels), axis  # every level turns up
    assert len({tuple(d.values()) for d in draws}) > 20


def test_levels_map_to_degradations():
    d = sweep_degradation({"night_light": 0.1, "read_noise": 24.0, "dvs_model": "carla_sigma",
                           "lamp_occlusion": True, "force_night": True})
    assert d == Degradation(night_light=0.1, read_noise=24.0, lamp_occlusion=True, dvs_source="carla",
                            sigma_cp=0.03, sigma_cm=0.03)
    assert sweep_degradation({"night_light": 1.0, "read_noise": 6.0, "dvs_model": "linear",
                              "lamp_occlusion": False, "force_night": False}) == Degradation()
    assert set(DVS_MODELS) == set(SWEEP_LEVELS["dvs_model"])


# ---- the written set -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def sweep_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("sweep")
    assert write_sweep_set(root, "A", N, seed=0, image_size=S, workers=0, progress=False) == N
    return root


def test_written_set_reads_with_its_levels_in_the_meta(sweep_root):
    ds = AuthorsLayoutDataset(sweep_root, ("A", "test"))
    assert len(ds) == N and ds.folder == "Te2"
    for i in range(N):
        item, levels = ds[i], sweep_levels("A", i, seed=0)
        meta = item["meta"]
        assert item["rgb"].shape == (4, 3, S, S)
        assert {k: meta[k] for k in ("night_light", "read_noise", "lamp_occlusion", "dvs_model", "force_night")} \
            == {k: levels[k] for k in ("night_light", "read_noise", "lamp_occlusion", "dvs_model", "force_night")}
        assert Degradation.from_meta(meta) == sweep_degradation(levels)
        assert meta["scene_stream"] == SWEEP_STREAM and set(MEASURE_NAMES) <= set(meta)
        if levels["force_night"]:
            assert meta["time_of_day"] == "night"


def test_written_set_resumes_and_refuses_other_settings(sweep_root):
    assert write_sweep_set(sweep_root, "A", N, seed=0, image_size=S, workers=0, progress=False) == 0
    with pytest.raises(ValueError, match="seed / image size"):
        write_sweep_set(sweep_root, "A", N, seed=1, image_size=S, workers=0, progress=False)
    header = (sweep_root / "Te2" / "metadata.csv").read_text().splitlines()[0].split(",")
    assert {"night_light", "read_noise", "dvs_model", "force_night", "boundary_cnr"} <= set(header)


def test_sweep_scenes_are_not_the_data_sets_scenes(sweep_root):
    ordinary = {sample_scene(s, split, i)[0].texture_seed for s in ("A", "B") for split in ("train", "val", "test")
                for i in range(30)}
    for path in sorted((sweep_root / "TeSet" / "meta").glob("*.json")):
        rec = json.loads(path.read_text())
        scene, _ = sample_scene("A", "test", rec["index"], stream=(SWEEP_STREAM,))
        plain, _ = sample_scene("A", "test", rec["index"])
        assert scene.texture_seed not in ordinary
        assert not np.allclose(scene.ego_xy, plain.ego_xy)
        assert rec["town"] == "town02" and rec["region"] == "east"  # the set's test town and region

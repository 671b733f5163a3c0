"""Tests of rgbdvs.encoding: palette ↔ mask, CARLA log depth, image ↔ tensor."""

import math

import numpy as np
import pytest

from rgbdvs.constants import CLASSES
from rgbdvs.encoding import (
    EXTRA_VEHICLE_COLOURS,
    LOG_DEPTH_SCALE,
    MAX_DEPTH_M,
    PALETTE,
    depth_to_log_gray,
    image_to_tensor,
    mask_to_palette,
    palette_to_mask,
    uint8_to_unit,
)

BUILDING = (70, 70, 70)  # a CityScapes colour of none of our 6 classes


def _image(rows):
    return np.array(rows, dtype=np.uint8)


# ---------------------------------------------------------------- palette


def test_palette_follows_class_order_and_spec_colours():
    assert tuple(PALETTE) == CLASSES
    assert PALETTE["vehicle"] == (0, 0, 142)
    assert PALETTE["road_line"] == (157, 234, 50)
    assert EXTRA_VEHICLE_COLOURS == {"truck": (0, 0, 70), "bus": (0, 60, 100)}


def test_palette_to_mask_known_pixels():
    img = _image(
        [
            [PALETTE["road"], EXTRA_VEHICLE_COLOURS["truck"], EXTRA_VEHICLE_COLOURS["bus"]],
            [BUILDING, PALETTE["pole"], PALETTE["pedestrian"]],
        ]
    )
    mask = palette_to_mask(img)
    assert mask.shape == (6, 2, 3) and mask.dtype == np.uint8
    c = {name: i for i, name in enumerate(CLASSES)}
    expected = np.zeros((6, 2, 3), dtype=np.uint8)
    expected[c["road"], 0, 0] = 1
    expected[c["vehicle"], 0, 1] = 1  # truck counts as vehicle
    expected[c["vehicle"], 0, 2] = 1  # bus counts as vehicle
    expected[c["pole"], 1, 1] = 1
    expected[c["pedestrian"], 1, 2] = 1
    np.testing.assert_array_equal(mask, expected)
    assert mask[:, 1, 0].sum() == 0  # building → no class
    assert mask.sum(axis=0).max() == 1  # at most one class per pixel


def test_palette_round_trip_and_folding():
    colours = [PALETTE[n] for n in CLASSES]
    img = _image([colours[:3], colours[3:]])
    np.testing.assert_array_equal(mask_to_palette(palette_to_mask(img)), img)

    odd = _image([[EXTRA_VEHICLE_COLOURS["truck"], EXTRA_VEHICLE_COLOURS["bus"], BUILDING]])
    back = mask_to_palette(palette_to_mask(odd))
    np.testing.assert_array_equal(back, _image([[PALETTE["vehicle"], PALETTE["vehicle"], (0, 0, 0)]]))


def test_palette_near_miss_colour_is_no_class():
    # One unit off vehicle blue must not match (no tolerance in the lookup).
    assert palette_to_mask(_image([[(0, 0, 141), (0, 0, 143)]])).sum() == 0


@pytest.mark.parametrize("dtype", [np.uint8, bool, np.float32])
def test_mask_to_palette_accepts_dtypes(dtype):
    mask = np.zeros((6, 1, 2), dtype=dtype)
    mask[CLASSES.index("sidewalk"), 0, 0] = 1
    out = mask_to_palette(mask)
    assert out.dtype == np.uint8 and out.shape == (1, 2, 3)
    np.testing.assert_array_equal(out, _image([[PALETTE["sidewalk"], (0, 0, 0)]]))


def test_mask_to_palette_threshold_and_overlap():
    mask = np.zeros((6, 1, 3), dtype=np.float32)
    mask[CLASSES.index("road"), 0, 0] = 0.5  # at 0.5: off (strictly above, as the IoU counts it)
    mask[CLASSES.index("road"), 0, 1] = 0.51
    mask[CLASSES.index("road"), 0, 2] = 1.0
    mask[CLASSES.index("vehicle"), 0, 2] = 1.0  # road and vehicle: vehicle (last) wins
    np.testing.assert_array_equal(
        mask_to_palette(mask), _image([[(0, 0, 0), PALETTE["road"], PALETTE["vehicle"]]])
    )


def test_palette_and_iou_agree_on_the_threshold_pixel():
    import torch

    from rgbdvs.metrics import iou_counts

    mask = np.zeros((6, 1, 2), dtype=np.float32)
    mask[CLASSES.index("road")] = [[0.5, 0.75]]
    shown = (mask_to_palette(mask) == PALETTE["road"]).all(axis=-1)  # (1, 2)
    road = torch.from_numpy(mask[CLASSES.index("road")])[None, None, None]
    inter, _ = iou_counts(road, road, threshold=0.5, dims=(0, 1, 2, 3))  # (2,): per pixel, on in both
    assert shown.tolist() == [[False, True]]
    assert inter.tolist() == [0, 1]


@pytest.mark.parametrize(
    "bad, words",
    [
        (np.zeros((2, 2), np.uint8), "shape (2, 2)"),
        (np.zeros((2, 2, 4), np.uint8), "shape (2, 2, 4)"),
        (np.zeros((2, 2, 3), np.float32), "float32"),
    ],
)
def test_palette_to_mask_errors(bad, words):
    with pytest.raises(ValueError, match=words.replace("(", r"\(").replace(")", r"\)")):
        palette_to_mask(bad)


def test_mask_to_palette_error_names_shape():
    with pytest.raises(ValueError, match=r"\(5, 2, 2\)"):
        mask_to_palette(np.zeros((5, 2, 2)))


# ---------------------------------------------------------------- depth


def test_depth_constants():
    assert MAX_DEPTH_M == 1000.0 and LOG_DEPTH_SCALE == 5.70378


@pytest.mark.parametrize(
    "depth, gray",
    [
        (1000.0, 255),  # 1 + ln(1)/s = 1
        (5000.0, 255),  # clamped at 1
        (math.inf, 255),
        (1.0, 0),  # 1 + ln(0.001)/5.70378 = 1 − 6.9078/5.70378 < 0 → clamped
        (0.0, 0),  # ln(0) = −inf → clamped
        (1000.0 * math.exp(-LOG_DEPTH_SCALE), 0),  # u = 0 exactly, ≈ 3.3358 m
    ],
)
def test_depth_to_log_gray_known(depth, gray):
    assert int(depth_to_log_gray(np.array([depth]))[0]) == gray


def test_depth_half_way_is_about_128():
    # d = 1000·exp(−s/2) → u = 0.5 → 255·0.5 = 127.5 → 128 when it lands exactly on .5
    d = 1000.0 * math.exp(-LOG_DEPTH_SCALE / 2)  # ≈ 57.75 m
    assert int(depth_to_log_gray(np.array(d))) in (127, 128)


def test_depth_to_log_gray_matches_formula():
    rng = np.random.default_rng(0)
    d = np.exp(rng.uniform(np.log(0.5), np.log(2000.0), size=500))
    expected = np.floor(255 * np.clip(1 + np.log(d / 1000) / 5.70378, 0, 1) + 0.5)
    g = depth_to_log_gray(d)
    assert g.dtype == np.uint8 and g.shape == d.shape
    np.testing.assert_array_equal(g, expected.astype(np.uint8))


def test_log_gray_grid_inverts_exactly():
    g = np.arange(256)
    d = 1000.0 * np.exp((g / 255.0 - 1.0) * LOG_DEPTH_SCALE)  # CARLA's decoding of the gray levels
    assert d[0] == pytest.approx(1000 * math.exp(-5.70378))  # ≈ 3.3358 m
    np.testing.assert_array_equal(depth_to_log_gray(d), g.astype(np.uint8))


@pytest.mark.parametrize("fn", [depth_to_log_gray])
@pytest.mark.parametrize("bad, words", [(np.array([1.0, np.nan]), "NaN"), (np.array([[-1.0, 2.0]]), "min is -1.0")])
def test_depth_errors(fn, bad, words):
    with pytest.raises(ValueError, match=words):
        fn(bad)


# ---------------------------------------------------------------- images


def test_image_to_tensor_gray_known_values():
    t = image_to_tensor(_image([[0, 255], [51, 102]]))
    assert t.shape == (1, 2, 2) and t.dtype == np.float32
    np.testing.assert_allclose(t[0], [[0.0, 1.0], [0.2, 0.4]], rtol=1e-6)  # 51/255 = 0.2


def test_image_to_tensor_is_channel_first():
    img = np.zeros((2, 3, 3), dtype=np.uint8)
    img[..., 0], img[..., 1], img[..., 2] = 255, 0, 51  # red channel full, blue 0.2
    t = image_to_tensor(img)
    assert t.shape == (3, 2, 3)
    assert np.all(t[0] == 1.0) and np.all(t[1] == 0.0) and np.allclose(t[2], 0.2)


def test_uint8_to_unit_any_shape_and_refuses_other_dtypes():
    out = uint8_to_unit(np.array([[[0, 255]], [[51, 102]]], np.uint8))  # (2, 1, 2), channel-first
    np.testing.assert_allclose(out, [[[0.0, 1.0]], [[0.2, 0.4]]], rtol=1e-6)
    with pytest.raises(ValueError, match="uint16"):
        uint8_to_unit(np.zeros(3, np.uint16))


@pytest.mark.parametrize(
    "fn, bad, words",
    [
        (image_to_tensor, np.zeros((2, 2), np.float32), "float32"),
        (image_to_tensor, np.zeros((1, 2, 2, 3), np.uint8), r"shape \(1, 2, 2, 3\)"),
    ],
)
def test_image_errors(fn, bad, words):
    with pytest.raises(ValueError, match=words):
        fn(bad)

"""Encodings between files and tensors: palette ↔ 6-class mask, metres ↔ CARLA log depth,
HWC uint8 images → CHW float in [0, 1].

Pure numpy functions. Class order is `constants.CLASSES`; colours are CARLA's CityScapes
palette in RGB order (SPEC "Data").
"""

from __future__ import annotations

import numpy as np

from rgbdvs.constants import CLASSES, SEG_THRESHOLD

PALETTE: dict[str, tuple[int, int, int]] = {
    "pole": (153, 153, 153),
    "road": (128, 64, 128),
    "road_line": (157, 234, 50),
    "sidewalk": (244, 35, 232),
    "pedestrian": (220, 20, 60),
    "vehicle": (0, 0, 142),
}
# CARLA gives trucks and buses their own colours; the paper counts them as vehicles.
EXTRA_VEHICLE_COLOURS: dict[str, tuple[int, int, int]] = {
    "truck": (0, 0, 70),
    "bus": (0, 60, 100),
}

MAX_DEPTH_M = 1000.0
LOG_DEPTH_SCALE = 5.70378  # CARLA: 1 + ln(d / 1000) / 5.70378 maps ~3.33 m .. 1000 m onto [0, 1]

if tuple(PALETTE) != CLASSES:  # pragma: no cover - guards an edit of constants.py
    raise RuntimeError(f"encoding.py: PALETTE keys {tuple(PALETTE)} differ from CLASSES {CLASSES}")


def _pack_rgb(rgb: np.ndarray) -> np.ndarray:
    """(..., 3) integers → (...,) int32 key r·2¹⁶ + g·2⁸ + b, so one comparison matches a colour."""
    rgb = rgb.astype(np.int32)
    return (rgb[..., 0] << 16) | (rgb[..., 1] << 8) | rgb[..., 2]


def _colour_table() -> tuple[np.ndarray, np.ndarray]:
    """Sorted packed colours and the class index of each, for a searchsorted lookup."""
    colours = [(PALETTE[name], i) for i, name in enumerate(CLASSES)]
    vehicle = CLASSES.index("vehicle")
    colours += [(rgb, vehicle) for rgb in EXTRA_VEHICLE_COLOURS.values()]
    keys = _pack_rgb(np.array([c for c, _ in colours], dtype=np.int32))
    classes = np.array([i for _, i in colours], dtype=np.int64)
    order = np.argsort(keys)
    return keys[order], classes[order]


_KEYS, _KEY_CLASS = _colour_table()


def palette_to_mask(image: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 RGB palette image → (6, H, W) uint8 0/1 mask in CLASSES order.

    Colours outside the 6 classes (sky, buildings, ...) belong to no class: that pixel's
    column is all zero. Trucks and buses count as vehicles.
    """
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"palette_to_mask: expected an (H, W, 3) RGB image, got shape {image.shape}")
    if image.dtype != np.uint8:
        raise ValueError(f"palette_to_mask: expected dtype uint8, got {image.dtype} (shape {image.shape})")
    packed = _pack_rgb(image)
    pos = np.clip(np.searchsorted(_KEYS, packed), 0, len(_KEYS) - 1)
    known = _KEYS[pos] == packed
    cls = np.where(known, _KEY_CLASS[pos], -1)  # -1: no class
    return (cls[None] == np.arange(len(CLASSES))[:, None, None]).astype(np.uint8)


def mask_to_palette(mask: np.ndarray) -> np.ndarray:
    """(6, H, W) mask (0/1 uint8, bool, or float probabilities) → (H, W, 3) uint8 RGB.

    A channel counts as on where its value is > SEG_THRESHOLD (0.5), the rule of rgbdvs.metrics'
    IoU, so a figure and the score agree on every pixel. Pixels with no class are black
    (0, 0, 0). Where several classes are on, the last one in CLASSES order wins (painted
    last), so vehicles and pedestrians stay visible over road.
    """
    mask = np.asarray(mask)
    if mask.ndim != 3 or mask.shape[0] != len(CLASSES):
        raise ValueError(f"mask_to_palette: expected a ({len(CLASSES)}, H, W) mask, got shape {mask.shape}")
    if mask.dtype.kind not in "biuf":
        raise ValueError(f"mask_to_palette: expected a bool/int/float mask, got dtype {mask.dtype}")
    out = np.zeros((*mask.shape[1:], 3), dtype=np.uint8)
    for i, name in enumerate(CLASSES):
        out[mask[i] > SEG_THRESHOLD] = PALETTE[name]
    return out


def _check_depth(depth_m: np.ndarray, *, name: str) -> np.ndarray:
    depth_m = np.asarray(depth_m, dtype=np.float64)
    if np.isnan(depth_m).any():
        raise ValueError(f"{name}: depth contains NaN (shape {depth_m.shape})")
    if (depth_m < 0).any():
        raise ValueError(f"{name}: depth must be ≥ 0 m, min is {depth_m.min()} (shape {depth_m.shape})")
    return depth_m


def _log_unit(depth_m: np.ndarray) -> np.ndarray:
    """Unquantised CARLA log depth in [0, 1]; 0 m → 0 and +inf → 1 by the clamp."""
    with np.errstate(divide="ignore"):  # ln(0) = -inf is clamped to 0 below
        u = 1.0 + np.log(depth_m / MAX_DEPTH_M) / LOG_DEPTH_SCALE
    return np.clip(u, 0.0, 1.0)


def depth_to_log_gray(depth_m: np.ndarray) -> np.ndarray:
    """Depth in metres → CARLA 8-bit log gray, g = round(255·clamp(1 + ln(d/1000)/5.70378, 0, 1)).

    Rounds half up (floor(x + 0.5)). Depth ≲ 3.33 m → 0, ≥ 1000 m (and +inf) → 255.
    NaN or negative depth → ValueError.
    """
    depth_m = _check_depth(depth_m, name="depth_to_log_gray")
    return np.floor(255.0 * _log_unit(depth_m) + 0.5).astype(np.uint8)


def uint8_to_unit(array: np.ndarray) -> np.ndarray:
    """uint8 values → float32 in [0, 1] (/255, as the paper does), any shape."""
    array = np.asarray(array)
    if array.dtype != np.uint8:
        raise ValueError(f"uint8_to_unit: expected dtype uint8, got {array.dtype} (shape {array.shape})")
    return array.astype(np.float32) / np.float32(255.0)


def unit_to_uint8(array: np.ndarray) -> np.ndarray:
    """[0, 1] floats → uint8, clipped and rounded half up (the inverse of uint8_to_unit on its grid)."""
    array = np.asarray(array, dtype=np.float64)
    if np.isnan(array).any():
        raise ValueError(f"unit_to_uint8: array contains NaN (shape {array.shape})")
    return np.floor(np.clip(array, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def image_to_tensor(image: np.ndarray) -> np.ndarray:
    """(H, W, C) or (H, W) uint8 image → (C, H, W) float32 in [0, 1] (/255, as the paper does).

    A 2-D gray image becomes (1, H, W). Channel order is kept as given.
    """
    image = np.asarray(image)
    if image.dtype != np.uint8:
        raise ValueError(f"image_to_tensor: expected dtype uint8, got {image.dtype} (shape {image.shape})")
    if image.ndim == 2:
        image = image[:, :, None]
    if image.ndim != 3:
        raise ValueError(f"image_to_tensor: expected an (H, W, C) or (H, W) image, got shape {image.shape}")
    return uint8_to_unit(np.ascontiguousarray(image.transpose(2, 0, 1)))



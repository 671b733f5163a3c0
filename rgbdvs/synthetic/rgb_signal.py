"""How much signal a sample's RGB images hold: the x-axis of the darkness / noise sweep.

Per sample (all views together), from the stored 8-bit RGB, the DVS image and the masks:

* ``mean_luma``: mean Rec.601 luma, 0..255.
* ``dark_share``: share of pixels with luma < DARK_LUMA (10/255).
* ``boundary_dark_evented_share``: share of class-boundary pixels that are dark in RGB and
  carry an event (either polarity): where only the DVS can show the boundary.
* ``boundary_cnr``: mean over 4-neighbour pixel pairs across class boundaries of |luma step|
  divided by the camera noise's sd in 8-bit codes at the pair's level (contrast-to-noise; the
  luma treated as one channel). Pure noise gives about 1.13 (E|X − Y| = 2σ/√π for two
  independent pixels), less where the noise clips at black, so values near 1 mean "no signal".

A class-boundary pixel has a 4-neighbour of another class (the 6 mask classes, plus "none"
for pixels in no mask channel). Pure numpy; only ``noise_sd_8bit`` reads the camera's tone
curve (imported from the renderer when called).
"""

from __future__ import annotations

import numpy as np

from rgbdvs.events import LUMA_WEIGHTS

__all__ = ["DARK_LUMA", "MEASURE_NAMES", "boundary_pairs", "class_labels", "noise_sd_8bit", "rgb_signal"]

DARK_LUMA = 10.0  # 8-bit luma below which a pixel counts as dark
MEASURE_NAMES = ("mean_luma", "dark_share", "boundary_dark_evented_share", "boundary_cnr")


def luma(rgb: np.ndarray) -> np.ndarray:
    """(..., 3) uint8 RGB → (...) float64 Rec.601 luma, 0..255."""
    return np.asarray(rgb, np.float64) @ np.asarray(LUMA_WEIGHTS)


def class_labels(mask: np.ndarray) -> np.ndarray:
    """(..., 6, H, W) 0/1 masks → (..., H, W) int labels: 1 + class channel, 0 for none."""
    mask = np.asarray(mask)
    return np.where(mask.any(-3), mask.argmax(-3) + 1, 0)


def boundary_pairs(labels: np.ndarray) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
    """The 4-neighbour pixel pairs (a, b) of different labels in (..., H, W) ``labels``: two
    tuples of index arrays, ``labels[a] != labels[b]`` elementwise."""
    lead = labels.shape[:-2]
    pairs_a, pairs_b = [], []
    for axis in (-1, -2):  # right neighbour, lower neighbour
        n = labels.shape[axis]
        lo = np.take(labels, np.arange(n - 1), axis=axis)
        hi = np.take(labels, np.arange(1, n), axis=axis)
        idx = np.nonzero(lo != hi)
        other = list(idx)
        other[len(lead) + (1 if axis == -1 else 0)] = idx[len(lead) + (1 if axis == -1 else 0)] + 1
        pairs_a.append(idx)
        pairs_b.append(tuple(other))
    return (tuple(np.concatenate(c) for c in zip(*pairs_a)), tuple(np.concatenate(c) for c in zip(*pairs_b)))


def boundary_mask(labels: np.ndarray, pairs=None) -> np.ndarray:
    """(..., H, W) bool: pixels with a 4-neighbour of another label (``pairs``: the labels'
    ``boundary_pairs`` where the caller has them already)."""
    a, b = boundary_pairs(labels) if pairs is None else pairs
    out = np.zeros(labels.shape, bool)
    out[a], out[b] = True, True
    return out


def noise_sd_8bit(codes: np.ndarray, *, read_noise_e: float, full_well_e: float = 4000.0) -> np.ndarray:
    """Sd (8-bit codes) of the camera's noise at 8-bit values ``codes``: shot + read noise in
    electrons at the exposure that the tone curve maps to the code, times the curve's slope."""
    from rgbdvs.synthetic.camera import aces_filmic, srgb_encode

    x = np.linspace(0.0, 4.0, 200_001)  # exposed value, 1.0 = full well; the capture clips at 4
    curve = srgb_encode(aces_filmic(x)) * 255.0
    x_at = np.interp(np.asarray(codes, np.float64), curve, x)  # the curve is monotonic
    slope = np.interp(x_at, x[:-1], np.diff(curve) / np.diff(x))  # codes per unit exposure
    electrons_sd = np.sqrt(x_at * full_well_e + read_noise_e ** 2)
    return slope * electrons_sd / full_well_e


def rgb_signal(rgb: np.ndarray, dvs: np.ndarray, mask: np.ndarray, *, read_noise_e: float,
               full_well_e: float = 4000.0) -> dict[str, float]:
    """The measures of MEASURE_NAMES for one sample: rgb (V, H, W, 3) uint8, dvs (V, 2, H, W),
    mask (V, 6, H, W); ``read_noise_e`` / ``full_well_e`` of the camera that took it."""
    y = luma(rgb)  # (V, H, W)
    labels = class_labels(mask)
    a, b = boundary_pairs(labels)
    edge = boundary_mask(labels, (a, b))
    dark_evented = (y < DARK_LUMA) & (np.asarray(dvs) > 0).any(1)
    step = np.abs(y[a] - y[b])
    sd = noise_sd_8bit((y[a] + y[b]) / 2, read_noise_e=read_noise_e, full_well_e=full_well_e)
    return {"mean_luma": float(y.mean()), "dark_share": float((y < DARK_LUMA).mean()),
            "boundary_dark_evented_share": float(dark_evented[edge].mean()) if edge.any() else float("nan"),
            "boundary_cnr": float((step / sd).mean()) if len(step) else float("nan")}

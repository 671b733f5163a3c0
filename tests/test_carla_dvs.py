"""CARLA's DVS model on 8-bit frames, on hand-built scenes."""

import math

import numpy as np
import pytest

from rgbdvs.events import EVENT_DTYPE
from rgbdvs.synthetic.camera import aces_filmic, srgb_encode
from rgbdvs.synthetic.carla_dvs import DVS_SOURCES, carla_events, events_for_source, linear_events

C = 0.3  # CARLA's default positive and negative threshold
EPS = 1e-3  # CARLA's log_eps


def gray_frame(values) -> np.ndarray:
    """(H, W, 3) uint8 with R = G = B, so CARLA's gray equals the value."""
    v = np.asarray(values, dtype=np.uint8)
    return np.repeat(v[..., None], 3, axis=-1)


def tone_map(linear: np.ndarray) -> np.ndarray:
    """Exposed linear light → 8-bit with the synthetic camera's tone curve (no noise)."""
    return np.floor(srgb_encode(aces_filmic(linear)) * 255 + 0.5).astype(np.uint8)


def test_static_pair_gives_no_events():
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 256, size=(16, 20, 3), dtype=np.uint8)
    events = carla_events(frame, frame.copy(), 0, 10_000_000)
    assert events.dtype == EVENT_DTYPE
    assert events.size == 0


def test_moving_step_edge_fires_on_edge_column_with_polarity():
    # Bright right half (200) on dark left (20); the edge moves one pixel left, so
    # column 9 goes dark → bright (ON) and nothing else changes.
    h, w = 6, 16
    before = np.full((h, w), 20, np.uint8)
    before[:, 10:] = 200
    after = np.full((h, w), 20, np.uint8)
    after[:, 9:] = 200
    on = carla_events(gray_frame(before), gray_frame(after), 0, 1000)
    assert set(on["x"].tolist()) == {9}
    assert set(on["y"].tolist()) == set(range(h))
    assert on["pol"].all()
    # Moving it back right: the same column goes bright → dark (OFF).
    off = carla_events(gray_frame(after), gray_frame(before), 0, 1000)
    assert set(off["x"].tolist()) == {9}
    assert not off["pol"].any()
    assert on.size == off.size


@pytest.mark.parametrize("g0, g1", [(10, 200), (200, 10), (3, 4), (0, 255), (100, 101), (50, 80)])
def test_crossing_count_matches_hand_formula(g0, g1):
    # Weights sum to 0.9999, so use R = G = B: gray = 0.9999 g (as CARLA computes it).
    gray0, gray1 = 0.9999 * g0 / 255, 0.9999 * g1 / 255
    expected = math.floor(abs(math.log(EPS + gray1) - math.log(EPS + gray0)) / C)
    events = carla_events(gray_frame([[g0]]), gray_frame([[g1]]), 0, 1_000_000)
    assert events.size == expected
    if expected:
        assert events["pol"].all() == (g1 > g0)
        assert np.all(np.diff(events["t"]) >= 0)
        assert events["t"].min() >= 0 and events["t"].max() <= 1_000_000


def test_gray_uses_carla_weights_in_rgb_order():
    # Pure red vs pure blue of the same code: gray 0.2989*255 vs 0.114*255 → log ratio
    # log((eps+0.2989)/(eps+0.114)) = 0.96 → 3 crossings; swapping R and B flips the sign.
    red = np.zeros((1, 1, 3), np.uint8)
    red[..., 0] = 255
    blue = np.zeros((1, 1, 3), np.uint8)
    blue[..., 2] = 255
    expected = math.floor(abs(math.log(EPS + 0.2989) - math.log(EPS + 0.114)) / C)
    ev = carla_events(blue, red, 0, 100)
    assert ev.size == expected == 3
    assert ev["pol"].all()


def _ramp(lo: float, hi: float, rows: int = 4, cols: int = 256) -> np.ndarray:
    return np.repeat(np.geomspace(lo, hi, cols)[None, :, None], 3, axis=2).repeat(rows, axis=0)


def test_quantisation_denser_at_night_sparser_by_day():
    # The same small scene change (all light x1.4, a log step of 0.34 > C) on a ramp of
    # exposed linear light, seen through the camera's tone curve and 8 bits vs linearly.
    gain = 1.4
    counts = {}
    for name, (lo, hi) in {"night": (1e-3, 2e-2), "day": (0.2, 2.0)}.items():
        lin0 = _ramp(lo, hi)
        lin1 = lin0 * gain
        counts[name] = (carla_events(tone_map(lin0), tone_map(lin1), 0, 1000).size,
                        linear_events(lin0, lin1, 0, 1000).size)
    night_carla, night_linear = counts["night"]
    day_carla, day_linear = counts["day"]
    assert night_carla > night_linear  # one 8-bit code at the toe is a big log step
    assert day_carla < day_linear  # the tone curve's gamma and shoulder flatten contrast
    assert day_linear == _ramp(0.2, 2.0).shape[0] * 256  # linear: one crossing per pixel


def test_events_for_source_switches_input():
    rng = np.random.default_rng(3)
    lin = rng.uniform(0.05, 0.8, size=(2, 4, 8, 8, 3))
    eight = tone_map(lin)
    carla = events_for_source("carla", eight, None, timestamps_ns=(0, 500))
    linear = events_for_source("linear", None, lin, timestamps_ns=(0, 500))
    assert len(carla) == len(linear) == 4
    for v in range(4):
        assert np.array_equal(carla[v], carla_events(eight[0, v], eight[1, v], 0, 500))
        assert np.array_equal(linear[v], linear_events(lin[0, v], lin[1, v], 0, 500))
    assert DVS_SOURCES == ("carla", "linear")


def test_events_for_source_errors_name_the_problem():
    with pytest.raises(KeyError, match="valid: carla, linear"):
        events_for_source("esim", None, None)
    with pytest.raises(ValueError, match="needs frames_8bit"):
        events_for_source("carla", None, np.zeros((2, 4, 2, 2, 3)))
    with pytest.raises(ValueError, match=r"\(2, V, H, W, 3\)"):
        events_for_source("linear", None, np.zeros((4, 2, 2, 3)))
    with pytest.raises(ValueError, match="uint8"):
        carla_events(np.zeros((2, 2, 3)), np.zeros((2, 2, 3)), 0, 1)

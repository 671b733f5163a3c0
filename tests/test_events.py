"""Tests for rgbdvs.events: record conversion, Eq. 1 rasterisation, the DVS emulator.

Expected values are worked out by hand in the comments next to them.
"""

import numpy as np
import pytest

from rgbdvs.events import (
    EVENT_DTYPE,
    MIN_THRESHOLD,
    DVSEmulator,
    crossing_counts,
    crossing_times,
    dvs_step,
    emulate_events,
    frame_intensity,
    luminance,
    rasterize,
    to_structured,
)

# ----------------------------------------------------------------- a handful of events
# (t, x, y, p) on a 3 x 4 sensor (H x W); t=10 repeats the t=0 pixel.
EVENTS = [
    (0, 1, 2, +1),
    (5, 3, 0, -1),
    (10, 1, 2, +1),
    (15, 0, 0, -1),
    (20, 3, 0, +1),
]
H, W = 3, 4
TONIC_DTYPE = np.dtype([("x", np.int16), ("y", np.int16), ("t", np.int64), ("p", np.int8)])
TONIC_BOOL_DTYPE = np.dtype([("x", np.int16), ("y", np.int16), ("t", np.int64), ("p", bool)])
UINT_DTYPE = np.dtype([("x", np.uint16), ("y", np.uint16), ("t", np.uint64), ("p", np.uint8)])


def _as(form):
    t, x, y, p = (np.array(c) for c in zip(*EVENTS))
    if form == "txyp_signed":
        return np.stack([t, x, y, p], axis=1)
    if form == "txyp_01":
        return np.stack([t, x, y, (p > 0).astype(int)], axis=1)
    if form == "txyp_float":
        return np.stack([t, x, y, p], axis=1).astype(float)
    if form == "list":
        return [list(e) for e in EVENTS]
    out = np.zeros(len(t), dtype={"carla": EVENT_DTYPE, "tonic": TONIC_DTYPE,
                                  "tonic_bool": TONIC_BOOL_DTYPE, "uint": UINT_DTYPE}[form])
    out["x"], out["y"], out["t"] = x, y, t
    out["pol" if form == "carla" else "p"] = p > 0
    return out


FORMS = ["txyp_signed", "txyp_01", "txyp_float", "list", "carla", "tonic", "tonic_bool", "uint"]


def _image(pos=(), neg=()):
    """Expected (2, H, W) image from lists of (y, x) pixels."""
    img = np.zeros((2, H, W), np.uint8)
    for c, pixels in enumerate((pos, neg)):
        for y, x in pixels:
            img[c, y, x] = 255
    return img


@pytest.mark.parametrize("form", FORMS)
def test_to_structured_forms(form):
    ev = to_structured(_as(form))
    assert ev.dtype == EVENT_DTYPE
    np.testing.assert_array_equal(ev["t"], [0, 5, 10, 15, 20])
    np.testing.assert_array_equal(ev["x"], [1, 3, 1, 0, 3])
    np.testing.assert_array_equal(ev["y"], [2, 0, 2, 0, 0])
    np.testing.assert_array_equal(ev["pol"], [True, False, True, False, True])


def test_to_structured_column_order_carla_to_array():
    # CARLA's DVSEventArray.to_array() gives x, y, t, pol.
    xytp = np.array([[1, 2, 0, 1], [3, 0, 5, 0]])
    ev = to_structured(xytp, columns="xytp")
    np.testing.assert_array_equal(ev["x"], [1, 3])
    np.testing.assert_array_equal(ev["t"], [0, 5])
    np.testing.assert_array_equal(ev["pol"], [True, False])


@pytest.mark.parametrize("form", FORMS)
def test_rasterize_forms(form):
    # pos: (y2, x1) twice, (y0, x3); neg: (y0, x3), (y0, x0).
    expected = _image(pos=[(2, 1), (0, 3)], neg=[(0, 3), (0, 0)])
    img = rasterize(_as(form), height=H, width=W)
    assert img.dtype == np.uint8 and img.shape == (2, H, W)
    np.testing.assert_array_equal(img, expected)


def test_rasterize_duplicates_stay_255():
    ev = np.array([[t, 2, 1, 1] for t in range(7)])
    img = rasterize(ev, height=H, width=W)
    np.testing.assert_array_equal(img, _image(pos=[(1, 2)]))


@pytest.mark.parametrize(
    "t0, t1, pos, neg",
    [
        (None, None, [(2, 1), (0, 3)], [(0, 3), (0, 0)]),
        (5, 20, [(2, 1)], [(0, 3), (0, 0)]),  # t=5 in, t=20 out (half-open)
        (0, 5, [(2, 1)], []),  # only t=0
        (1, 10, [], [(0, 3)]),  # only t=5
        (20, None, [(0, 3)], []),  # t=20 in at the left edge
        (None, 0, [], []),  # [.., 0) holds nothing
        (21, None, [], []),
        (10, 10, [], []),  # empty window
    ],
)
def test_rasterize_time_window(t0, t1, pos, neg):
    img = rasterize(_as("txyp_signed"), height=H, width=W, t0=t0, t1=t1)
    np.testing.assert_array_equal(img, _image(pos, neg))


@pytest.mark.parametrize(
    "empty",
    [np.zeros((0, 4)), np.zeros(0, dtype=EVENT_DTYPE), [], np.zeros(0, dtype=TONIC_DTYPE)],
)
def test_rasterize_empty(empty):
    np.testing.assert_array_equal(rasterize(empty, 5, 6), np.zeros((2, 5, 6), np.uint8))
    assert to_structured(empty).dtype == EVENT_DTYPE


def test_rasterize_default_size():
    assert rasterize(np.array([[0, 127, 127, -1]])).shape == (2, 128, 128)


def _bad(column, value):
    ev = np.array(EVENTS, dtype=float)
    ev[1, "txyp".index(column)] = value
    return ev


@pytest.mark.parametrize(
    "events, match",
    [
        (np.zeros((5, 3)), "4 columns.*got 3"),
        (np.zeros((2, 2, 4)), "ndim 3"),
        (np.zeros(4), "ndim 1"),
        (_bad("t", np.nan), "'t'.*non-finite"),
        (_bad("x", np.inf), "'x'.*non-finite"),
        (_bad("x", 3.5), "'x' must hold integers, got 3.5"),
        (_bad("y", -1), "negative coordinate y=-1"),
        (_bad("x", -2), "negative coordinate x=-2"),
        (_bad("x", 70000), "x=70000.*uint16"),
        (_bad("p", 2), "unknown polarity p=2"),
        (_bad("p", 0.5), "unknown polarity p=0.5"),
        (_bad("p", 0), "mixes"),  # 0 beside -1: which convention?
        (_bad("t", 0.5), "integer nanoseconds, got 0.5"),
        (np.zeros(2, dtype=[("x", int), ("t", int), ("p", int)]), r"lacks field\(s\) \['y'\]"),
        (np.zeros(2, dtype=[("x", int), ("y", int), ("t", int)]), "polarity field"),
        (np.zeros(2, dtype=[("x", int), ("y", int), ("t", int), ("p", int), ("pol", bool)]),
         "both 'pol' and 'p'"),
    ],
)
def test_to_structured_errors(events, match):
    with pytest.raises(ValueError, match=match):
        to_structured(events)
    with pytest.raises(ValueError, match=match):
        rasterize(events, H, W)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"width": 3}, "x=3 outside sensor of width 3"),
        ({"height": 2}, "y=2 outside sensor of height 2"),
        ({"height": 0}, "height must be a positive integer"),
        ({"width": 2.5}, "width must be a positive integer"),
        ({"t0": 10, "t1": 5}, "t1=5 < t0=10"),
        ({"t0": float("nan")}, "t0 must be a finite number of nanoseconds or None, got nan"),
        ({"t1": np.float64("nan")}, "t1 must be .* got np.float64\\(nan\\)|t1 must be .* got nan"),
        ({"t0": float("-inf"), "t1": 5}, "t0 must be a finite .* got -inf"),
        ({"t1": float("inf")}, "t1 must be a finite .* got inf"),
        ({"t0": "0"}, "t0 must be a finite .* got '0'"),
        ({"t1": True}, "t1 must be a finite .* got True"),
    ],
)
def test_rasterize_errors(kwargs, match):
    args = {"height": H, "width": W, **kwargs}
    with pytest.raises(ValueError, match=match):
        rasterize(_as("carla"), **args)


# ----------------------------------------------------------------- intensity


@pytest.mark.parametrize(
    "rgb, expected",
    [
        ([255, 0, 0], 0.2989 * 255),
        ([0, 255, 0], 0.587 * 255),
        ([0, 0, 255], 0.114 * 255),
        ([1.0, 1.0, 1.0], 0.9999),
        ([[10, 20, 30]], [0.2989 * 10 + 0.587 * 20 + 0.114 * 30]),
    ],
)
def test_luminance(rgb, expected):
    np.testing.assert_allclose(luminance(np.array(rgb)), expected, rtol=1e-12)


def test_luminance_error():
    with pytest.raises(ValueError, match="3 channels.*shape \\(2, 4\\)"):
        luminance(np.zeros((2, 4)))


# ----------------------------------------------------------------- emulator

C, EPS = 0.3, 1e-3
I0 = 0.2
I_UP = (I0 + EPS) * np.exp(3.5 * C) - EPS  # log(eps + I_UP) - log(eps + I0) = 3.5 C
T0, DT = 1000, 1_000_000
# Crossings at C, 2C, 3C of a 3.5 C rise: fractions k / 3.5, truncated to ns.
RAMP_OFFSETS = [285_714, 571_428, 857_142]


def _grey(value, shape=(2, 3)):
    return np.full(shape, value, dtype=np.float64)


def _level(i):
    return np.log(EPS + i)


def _one_step(emulator, a, b, t0=T0, dt=DT):
    emulator.reset(_grey(a), t0)
    return emulator.step(_grey(b), t0 + dt)


def _counts(level_now, reference, c_pos=0.3, c_neg=0.3):
    n_pos, n_neg = crossing_counts(*(np.atleast_1d(np.float64(v)) for v in (level_now, reference, c_pos, c_neg)))
    return int(n_pos[0]), int(n_neg[0])


@pytest.mark.parametrize(
    "level_now, reference, c_pos, c_neg, expected",
    [
        (0.95, 0.0, 0.3, 0.3, (3, 0)),  # 0.3, 0.6, 0.9 <= 0.95 < 1.2
        (-0.65, 0.0, 0.3, 0.3, (0, 2)),  # -0.3, -0.6 >= -0.65 > -0.9
        (0.29, 0.0, 0.3, 0.3, (0, 0)),  # inside one threshold: nothing
        (-0.29, 0.0, 0.5, 0.3, (0, 0)),
        (1.0, 0.0, 0.5, 0.2, (2, 0)),  # each direction has its own threshold
        (-1.0, 0.0, 0.5, 0.2, (0, 5)),
        # On the grid line itself: (1.18 - 0.89) / 0.29 rounds to 0.999..., floor 0, yet
        # 0.89 + 1 * 0.29 == 1.18 in float, so the rule "reference + k C <= level" counts 1.
        (0.89 + 0.29, 0.89, 0.29, 0.29, (1, 0)),
        (0.89 - 0.29, 0.89, 0.29, 0.29, (0, 1)),
    ],
)
def test_crossing_counts_single_pixel(level_now, reference, c_pos, c_neg, expected):
    assert _counts(level_now, reference, c_pos, c_neg) == expected


def test_crossing_counts_equal_brute_force_rule():
    rng = np.random.default_rng(3)
    reference = np.round(rng.uniform(-2, 2, 4000), 2)
    c_pos, c_neg = np.round(rng.uniform(0.05, 0.5, (2, 4000)), 2)
    k = rng.integers(-7, 8, 4000)
    # Half the levels sit exactly on a grid line, where float division is least reliable.
    on_grid = np.where(k >= 0, reference + k * c_pos, reference + k * c_neg)
    level_now = np.where(rng.random(4000) < 0.5, on_grid, reference + rng.uniform(-3, 3, 4000))
    n_pos, n_neg = crossing_counts(level_now, reference, c_pos, c_neg)
    ks = np.arange(0, 200)[:, None]
    expected_pos = (reference + ks * c_pos <= level_now).sum(0) - 1  # k = 0 always holds
    expected_neg = (reference - ks * c_neg >= level_now).sum(0) - 1
    np.testing.assert_array_equal(n_pos, np.maximum(expected_pos, 0))
    np.testing.assert_array_equal(n_neg, np.maximum(expected_neg, 0))
    assert not np.any((n_pos > 0) & (n_neg > 0))


@pytest.mark.parametrize(
    "level, level_prev, level_now, expected",
    [
        (0.25, 0.0, 1.0, 1250),  # a quarter of the way: 1000 + 1000 / 4
        (1 / 3, 0.0, 1.0, 1333),  # 333.33 ns truncated, as CARLA's int cast
        (-0.5, 0.0, -2.0, 1250),  # falling levels interpolate the same way
        (1.0, 0.0, 1.0, 2000),  # the crossing at the new level is stamped t_now
        (1.5, 0.0, 1.0, 2000),  # beyond the step: clipped into [t_prev, t_now]
        (-0.1, 0.0, 1.0, 1000),
    ],
)
def test_crossing_times_hand_worked(level, level_prev, level_now, expected):
    t = crossing_times(np.array([level]), np.array([level_prev]), np.array([level_now]), 1000, 2000)
    assert t.dtype == np.int64 and int(t[0]) == expected


def test_dvs_step_one_event_per_counted_crossing():
    rng = np.random.default_rng(11)
    level_prev = rng.normal(0, 1, (7, 9))
    level_now = level_prev + rng.normal(0, 1.5, (7, 9))
    reference = level_prev + rng.uniform(-0.2, 0.2, (7, 9))  # within one threshold, as the emulator keeps it
    never = np.full((7, 9), np.iinfo(np.int64).min, np.int64)
    events, new_reference, last = dvs_step(level_prev, level_now, reference, 0, 1000, 0.25, 0.25, never)
    n_pos, n_neg = crossing_counts(level_now, reference, np.full((7, 9), 0.25), np.full((7, 9), 0.25))
    assert events.size == (n_pos + n_neg).sum() > 0
    on = np.zeros((7, 9), np.int64)
    np.add.at(on, (events["y"][events["pol"]], events["x"][events["pol"]]), 1)
    np.testing.assert_array_equal(on, n_pos)
    np.testing.assert_allclose(new_reference, reference + 0.25 * (n_pos - n_neg))
    moved = (n_pos + n_neg) > 0  # last event time recorded exactly where events happened
    np.testing.assert_array_equal(last != never, moved)


def test_static_scene_no_events():
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 256, (8, 8, 3), dtype=np.uint8)
    em = DVSEmulator()
    em.reset(frame, 0)
    for k in range(1, 4):
        assert em.step(frame, k * 1000).size == 0


@pytest.mark.parametrize("direction", ["up", "down"])
def test_ramp_exact_events(direction):
    a, b = (I0, I_UP) if direction == "up" else (I_UP, I0)
    ev = _one_step(DVSEmulator(), a, b)
    assert ev.dtype == EVENT_DTYPE and ev.size == 3 * 6  # 3 per pixel, 2 x 3 pixels
    assert np.all(ev["pol"] == (direction == "up"))
    # Sorted by t, then y, then x: each crossing time holds the 6 pixels in raster order.
    np.testing.assert_array_equal(ev["t"], np.repeat([T0 + o for o in RAMP_OFFSETS], 6))
    np.testing.assert_array_equal(ev["y"], np.tile([0, 0, 0, 1, 1, 1], 3))
    np.testing.assert_array_equal(ev["x"], np.tile([0, 1, 2], 6))


def test_ramp_reference_moves_to_crossing_grid():
    em = DVSEmulator()
    _one_step(em, I0, I_UP)
    # 3 crossings: the reference sits at L0 + 3 C, 0.5 C below the current level.
    np.testing.assert_allclose(em.reference, _level(I0) + 3 * C)
    assert em.step(_grey(I_UP), T0 + 2 * DT).size == 0


def test_asymmetric_thresholds_and_grid():
    em = DVSEmulator(positive_threshold=0.5, negative_threshold=0.3)
    # Up by 1.05: floor(1.05 / 0.5) = 2 ON at 0.5/1.05 and 1.0/1.05 of the step.
    up = _one_step(em, I0, I_UP)
    assert up.size == 2 * 6 and up["pol"].all()
    np.testing.assert_array_equal(np.unique(up["t"]), [T0 + 476_190, T0 + 952_380])
    # Down by 1.05 from the reference L0 + 1.0: levels L0 + 0.7, 0.4, 0.1 are >= L0,
    # at (1.05 - 0.7)/1.05, 0.65/1.05, 0.95/1.05 of the step.
    down = em.step(_grey(I0), T0 + 2 * DT)
    assert down.size == 3 * 6 and not down["pol"].any()
    np.testing.assert_array_equal(
        np.unique(down["t"]), [T0 + DT + 333_333, T0 + DT + 619_047, T0 + DT + 904_761]
    )


@pytest.mark.parametrize(
    "period, kept",
    [
        (0, RAMP_OFFSETS),
        (285_714, RAMP_OFFSETS),  # gaps of exactly the period are kept (dt >= period)
        (285_715, [285_714, 857_142]),  # 2nd is 285_714 after the 1st: dropped
        (600_000, [285_714]),  # 3rd is 571_428 after the last kept: dropped
    ],
)
def test_refractory_suppression(period, kept):
    ev = _one_step(DVSEmulator(refractory_period_ns=period), I0, I_UP)
    np.testing.assert_array_equal(np.unique(ev["t"]), [T0 + k for k in kept])
    assert ev.size == 6 * len(kept)


def test_refractory_dropped_events_still_move_reference():
    em = DVSEmulator(refractory_period_ns=600_000)
    _one_step(em, I0, I_UP)  # keeps only the 1st of 3 crossings, reference -> L0 + 3 C
    np.testing.assert_allclose(em.reference, _level(I0) + 3 * C)
    # Rise on to L0 + 4.8 C: one new crossing (4 C), at 0.15/0.39 of the step.
    i_next = (I0 + EPS) * np.exp(4.8 * C) - EPS
    ev = em.step(_grey(i_next), T0 + 2 * DT)
    assert ev.size == 6
    np.testing.assert_array_equal(np.unique(ev["t"]), [T0 + DT + 384_615])


def test_reset_clears_refractory_clock():
    em = DVSEmulator(refractory_period_ns=10**12)
    assert _one_step(em, I0, I_UP).size == 6
    # Without the reset the huge period would drop everything.
    assert _one_step(em, I0, I_UP, t0=T0 + 2 * DT).size == 6


def test_two_half_steps_equal_one_step():
    # L linear in time: half-way frame at L0 + 1.75 C. Step 1 crosses C at
    # 0.3/0.525 of 0.5 ms (285_714); step 2 crosses 2C, 3C at 571_428, 857_142.
    # Without the carried reference step 2 would restart from its own first frame.
    i_mid = (I0 + EPS) * np.exp(1.75 * C) - EPS
    em = DVSEmulator()
    em.reset(_grey(I0), T0)
    halves = np.concatenate(
        [em.step(_grey(i_mid), T0 + DT // 2), em.step(_grey(I_UP), T0 + DT)]
    )
    whole = _one_step(DVSEmulator(), I0, I_UP)
    np.testing.assert_array_equal(halves, whole)
    np.testing.assert_array_equal(np.unique(halves["t"]), [T0 + o for o in RAMP_OFFSETS])


def test_threshold_noise_reproducible():
    def run(seed):
        em = DVSEmulator(threshold_sigma=0.05, seed=seed)
        ev = _one_step(em, I0, I_UP)
        return ev, em.thresholds

    (ev_a, th_a), (ev_b, th_b), (ev_c, th_c) = run(0), run(0), run(1)
    np.testing.assert_array_equal(ev_a, ev_b)
    np.testing.assert_array_equal(th_a[0], th_b[0])
    assert not np.array_equal(th_a[0], th_c[0])
    assert not np.array_equal(th_a[0], th_a[1])  # positive and negative drawn apart
    assert not np.array_equal(ev_a, ev_c)


def test_threshold_noise_clipped_positive():
    em = DVSEmulator(threshold_sigma=10.0, seed=3)
    em.reset(_grey(I0, (16, 16)), 0)
    c_pos, c_neg = em.thresholds
    assert c_pos.min() >= MIN_THRESHOLD and c_neg.min() >= MIN_THRESHOLD
    assert np.any(c_pos == MIN_THRESHOLD)


def _carla_loop(levels, times, c_pos, c_neg, period):
    """CARLA's DVSCamera loop written literally, one pixel and one crossing at a time."""
    h, w = levels[0].shape
    ref = levels[0].copy()
    last = np.zeros((h, w), np.int64)  # CARLA: 0 = no event yet
    out = []
    for (lp, tp), (ln, tn) in zip(zip(levels, times), zip(levels[1:], times[1:])):
        for y in range(h):
            for x in range(w):
                it, itdt = lp[y, x], ln[y, x]
                if it == itdt:
                    continue
                pol = 1 if itdt >= it else -1
                c = c_pos[y, x] if pol > 0 else c_neg[y, x]
                cross = ref[y, x]
                while True:
                    cross += pol * c
                    if (pol > 0 and it < cross <= itdt) or (pol < 0 and itdt <= cross < it):
                        t = tp + int((cross - it) * (tn - tp) / (itdt - it))
                        if last[y, x] == 0 or t - last[y, x] >= period:
                            out.append((x, y, t, pol > 0))
                            last[y, x] = t
                        ref[y, x] = cross
                    else:
                        break
    ev = np.array(out, dtype=EVENT_DTYPE)
    return ev[np.lexsort((ev["x"], ev["y"], ev["t"]))]


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"positive_threshold": 0.2, "negative_threshold": 0.45},
        {"threshold_sigma": 0.1, "seed": 7, "refractory_period_ns": 300},
    ],
)
def test_matches_literal_carla_loop(kwargs):
    rng = np.random.default_rng(5)
    frames = rng.integers(0, 256, (4, 5, 6, 3), dtype=np.uint8)
    times = [1, 1000, 1700, 3000]
    em = DVSEmulator(**kwargs)
    em.reset(frames[0], times[0])
    ours = np.concatenate([em.step(f, t) for f, t in zip(frames[1:], times[1:])])
    levels = [np.log(EPS + luminance(f) / 255.0) for f in frames]
    expected = _carla_loop(levels, times, *em.thresholds, em.refractory_period_ns)
    assert ours.size > 50
    np.testing.assert_array_equal(ours, expected)


def test_float_linear_equals_uint8():
    rng = np.random.default_rng(1)
    frames = rng.integers(0, 256, (3, 6, 5, 3), dtype=np.uint8)
    t = [0, 1000, 2000]
    ev_u8 = emulate_events(frames, t)
    assert ev_u8.size > 0
    np.testing.assert_array_equal(emulate_events(frames / 255.0, t), ev_u8)
    grey = [luminance(f) / 255.0 for f in frames]  # single-channel float
    np.testing.assert_array_equal(emulate_events(grey, t), ev_u8)


def test_float_above_one():
    # log(1.001 + 2) - log(1.001) = 1.098 = 3.66 C: 3 ON events per pixel.
    ev = _one_step(DVSEmulator(), 1.0, 3.0)
    assert ev.size == 3 * 6 and ev["pol"].all()
    np.testing.assert_allclose(frame_intensity(_grey(3.0)), 3.0)


def test_linear_mode():
    # use_log=False: 0.2 -> 0.2 + 3.5 C in linear units, same 3 crossings.
    ev = _one_step(DVSEmulator(use_log=False), 0.2, 0.2 + 3.5 * C)
    np.testing.assert_array_equal(np.unique(ev["t"]), [T0 + o for o in RAMP_OFFSETS])


def test_step_before_reset_is_implicit_reset():
    em = DVSEmulator()
    assert em.step(_grey(I0), T0).size == 0
    np.testing.assert_array_equal(em.step(_grey(I_UP), T0 + DT), _one_step(DVSEmulator(), I0, I_UP))


def test_emulated_events_rasterize():
    ev = _one_step(DVSEmulator(), I0, I_UP)
    img = rasterize(ev, height=2, width=3)
    assert (img[0] == 255).all() and (img[1] == 0).all()


@pytest.mark.parametrize(
    "second, t, match",
    [
        (_grey(I0, (3, 3)), 10, r"frame size \(3, 3\) differs from \(2, 3\)"),
        (_grey(-0.1), 10, "negative intensity -0.1 at \\(y=0, x=0\\)"),
        (_grey(np.nan), 10, "non-finite value at \\(y=0, x=0\\)"),
        (_grey(I0), 5, "t_ns=5 must increase \\(previous frame at 5\\)"),
        (_grey(I0), 4, "t_ns=4 must increase"),
        (_grey(I0), 5.5, "integer number of nanoseconds, got 5.5"),
        (np.zeros((2, 3), np.int64), 10, "dtype must be uint8 or float, got int64"),
        (np.zeros((2, 3, 4)), 10, r"\(H, W\) or \(H, W, 3\), got shape \(2, 3, 4\)"),
    ],
)
def test_emulator_frame_errors(second, t, match):
    em = DVSEmulator()
    em.reset(_grey(I0), 5)
    with pytest.raises(ValueError, match=match):
        em.step(second, t)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"positive_threshold": 0.0}, "positive_threshold must be > 0"),
        ({"negative_threshold": -0.1}, "negative_threshold must be > 0"),
        ({"threshold_sigma": -1.0}, "threshold_sigma must be >= 0"),
        ({"refractory_period_ns": -1}, "refractory_period_ns must be >= 0"),
        ({"log_eps": 0.0}, "log_eps must be > 0"),
    ],
)
def test_emulator_parameter_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        DVSEmulator(**kwargs)


def test_emulate_events_sequence_and_errors():
    frames = [_grey(I0), _grey(I_UP), _grey(I0)]
    t = [T0, T0 + DT, T0 + 2 * DT]
    em = DVSEmulator()
    em.reset(frames[0], t[0])
    manual = np.concatenate([em.step(frames[1], t[1]), em.step(frames[2], t[2])])
    np.testing.assert_array_equal(emulate_events(frames, t), manual)
    assert emulate_events(frames[:1], t[:1]).size == 0
    with pytest.raises(ValueError, match="3 frames but 2 timestamps"):
        emulate_events(frames, t[:2])

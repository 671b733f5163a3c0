"""CARLA's DVS threshold noise and refractory period, on hand-built frames and in samples."""

import math

import numpy as np
import pytest
from test_carla_dvs import gray_frame

from rgbdvs.synthetic.degradation import Degradation
from rgbdvs.events import MIN_THRESHOLD
from rgbdvs.synthetic import generate_sample
from rgbdvs.synthetic.carla_dvs import (DVSNoise, _noisy_two_frame_events, carla_events, child_seed,
                                        events_for_source, linear_events, noisy_thresholds)

C, EPS = 0.3, 1e-3
GAP_NS = 50_000_000  # the generator's frame interval


def _ramp_pair(h=6, w=8, seed=0):
    rng = np.random.default_rng(seed)
    a = rng.integers(5, 250, (h, w), dtype=np.uint8)
    b = np.clip(a.astype(int) + rng.integers(-120, 120, (h, w)), 0, 255).astype(np.uint8)
    return gray_frame(a), gray_frame(b)


def test_ideal_noise_is_the_noiseless_emulator():
    f0, f1 = _ramp_pair()
    today = carla_events(f0, f1, 0, GAP_NS)
    assert today.size > 0
    np.testing.assert_array_equal(carla_events(f0, f1, 0, GAP_NS, noise=DVSNoise()), today)
    # The per-pixel path itself, at sigma 0 and no refractory period, fires the same events.
    np.testing.assert_array_equal(_noisy_two_frame_events(f0, f1, 0, GAP_NS, {}, DVSNoise(), seed=1), today)


def test_refractory_period_longer_than_the_gap_keeps_one_event_per_pixel():
    dark, bright = gray_frame([[10, 10]]), gray_frame([[250, 10]])
    crossings = math.floor((math.log(EPS + 0.9999 * 250 / 255) - math.log(EPS + 0.9999 * 10 / 255)) / C)
    assert crossings >= 5
    assert carla_events(dark, bright, 0, GAP_NS).size == crossings
    kept = carla_events(dark, bright, 0, GAP_NS, noise=DVSNoise(refractory_ns=GAP_NS + 1))
    assert kept.size == 1 and kept["x"][0] == 0 and kept["pol"][0]
    assert kept["t"][0] == carla_events(dark, bright, 0, GAP_NS)["t"].min()  # the first crossing is kept


@pytest.mark.parametrize("refractory_ns", [1_000_000, 5_000_000, 20_000_000])
def test_refractory_period_spaces_a_pixels_events(refractory_ns):
    dark, bright = gray_frame([[10]]), gray_frame([[250]])
    events = carla_events(dark, bright, 0, GAP_NS, noise=DVSNoise(refractory_ns=refractory_ns))
    assert events.size >= 1 and (np.diff(events["t"]) >= refractory_ns).all()
    assert events.size <= carla_events(dark, bright, 0, GAP_NS).size


def test_thresholds_vary_per_pixel_clip_and_repeat_for_a_seed():
    noise = DVSNoise(sigma_cp=0.05, sigma_cm=0.0)
    pos, neg = noisy_thresholds((40, 40), C, C, noise, seed=7)
    assert pos.std() > 0.03 and abs(pos.mean() - C) < 0.01 and (neg == C).all()  # sigma_cm 0: OFF stays C
    again, _ = noisy_thresholds((40, 40), C, C, noise, seed=7)
    other, _ = noisy_thresholds((40, 40), C, C, noise, seed=8)
    np.testing.assert_array_equal(again, pos)
    assert not np.array_equal(other, pos)
    wild, _ = noisy_thresholds((40, 40), C, C, DVSNoise(sigma_cp=1.0), seed=7)
    assert wild.min() == MIN_THRESHOLD


def test_threshold_noise_changes_events_deterministically():
    f0, f1 = _ramp_pair(20, 20, seed=3)
    noise = DVSNoise(sigma_cp=0.05, sigma_cm=0.05)
    a = carla_events(f0, f1, 0, GAP_NS, noise=noise, seed=11)
    np.testing.assert_array_equal(carla_events(f0, f1, 0, GAP_NS, noise=noise, seed=11), a)
    assert not np.array_equal(a, carla_events(f0, f1, 0, GAP_NS))
    lin0, lin1 = (f.astype(np.float32) / 255 for f in (f0, f1))
    assert linear_events(lin0, lin1, 0, GAP_NS, noise=noise, seed=11).size > 0  # either source takes it


def test_events_for_source_gives_each_view_its_own_draw():
    f0, f1 = _ramp_pair(10, 10, seed=5)
    frames = np.stack([np.stack([f0, f0]), np.stack([f1, f1])])  # two identical views
    noise = DVSNoise(sigma_cp=0.08, sigma_cm=0.08)
    views = events_for_source("carla", frames, None, timestamps_ns=(0, GAP_NS), noise=noise, seed=4)
    assert not np.array_equal(views[0], views[1])
    np.testing.assert_array_equal(views[1], carla_events(f0, f1, 0, GAP_NS, noise=noise, seed=child_seed(4, 1)))
    ideal = events_for_source("carla", frames, None, timestamps_ns=(0, GAP_NS))
    np.testing.assert_array_equal(ideal[0], ideal[1])


def test_child_seed_is_stable_and_distinct():
    base = np.random.SeedSequence([1, 2, 3])
    assert child_seed(base, 2).generate_state(2).tolist() == child_seed(base, 2).generate_state(2).tolist()
    assert child_seed(base, 2).generate_state(2).tolist() != child_seed(base, 3).generate_state(2).tolist()
    assert child_seed(base, 2).generate_state(2).tolist() != base.generate_state(2).tolist()


def test_in_a_sample_noise_touches_events_only_and_repeats():
    kwargs = dict(image_size=24)
    ideal = generate_sample("A", "test", 1, degradation=Degradation(dvs_source="carla"), **kwargs)
    d = Degradation(dvs_source="carla", sigma_cp=0.05, sigma_cm=0.05)
    noisy, again = (generate_sample("A", "test", 1, degradation=d, **kwargs) for _ in range(2))
    np.testing.assert_array_equal(noisy.rgb, ideal.rgb)  # the camera's noise draw is apart from it
    assert not np.array_equal(noisy.dvs, ideal.dvs)
    for x, y in zip(noisy.events, again.events):
        np.testing.assert_array_equal(x, y)
    assert noisy.meta["sigma_cp"] == noisy.meta["sigma_cm"] == 0.05


def test_in_a_sample_refractory_thins_events_but_keeps_the_dvs_image():
    ideal = generate_sample("A", "test", 1, image_size=24, dvs_source="carla")
    refr = generate_sample("A", "test", 1, image_size=24,
                           degradation=Degradation(dvs_source="carla", refractory_ns=GAP_NS))
    np.testing.assert_array_equal(refr.dvs, ideal.dvs)  # two frames: each pixel fires once either way
    assert sum(map(len, refr.events)) < sum(map(len, ideal.events))
    assert refr.meta["refractory_ns"] == GAP_NS

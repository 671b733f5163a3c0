"""rgbdvs.welch: Student's t quantiles against printed tables, Welch's interval by hand, coverage, and
the planning half-width and seed count."""

import math

import numpy as np
import pytest

from rgbdvs.welch import seeds_to_resolve, t_cdf, t_quantile, welch_half_width, welch_interval


@pytest.mark.parametrize("df, expected", [(1, 12.7062), (2, 4.3027), (4, 2.7764), (10, 2.2281), (30, 2.0423),
                                          (1e6, 1.9600)])
def test_t_quantile_matches_the_printed_table(df, expected):
    assert t_quantile(0.975, df) == pytest.approx(expected, abs=2e-4)
    assert t_quantile(0.025, df) == pytest.approx(-expected, abs=2e-4)


def test_t_cdf_known_values():
    assert t_cdf(0.0, 3) == 0.5
    assert t_cdf(1.0, 1) == pytest.approx(0.75, abs=1e-9)  # Cauchy: 1/2 + atan(1)/π
    assert t_cdf(-1.0, 1) == pytest.approx(0.25, abs=1e-9)
    with pytest.raises(ValueError, match="degrees of freedom"):
        t_cdf(1.0, 0)


def test_welch_interval_by_hand():
    # a = 1, 2, 3: mean 2, s² = 1; b = 2, 4: mean 3, s² = 2. se² = 1/3 + 2/2 = 4/3;
    # df = (4/3)² / ((1/3)²/2 + 1²/1) = (16/9) / (19/18) = 32/19.
    out = welch_interval([1, 2, 3], [2, 4])
    assert out["difference"] == -1.0 and out["se"] == pytest.approx(math.sqrt(4 / 3))
    assert out["df"] == pytest.approx(32 / 19)
    half = t_quantile(0.975, 32 / 19) * math.sqrt(4 / 3)
    assert 4.30 < t_quantile(0.975, 32 / 19) < 12.71  # between df 2 and df 1
    assert (out["ci_low"], out["ci_high"]) == pytest.approx((-1 - half, -1 + half))


def test_one_seed_gives_no_interval_and_empty_input_is_refused():
    out = welch_interval([0.2], [0.1, 0.3])
    assert out["difference"] == pytest.approx(0.0) and np.isnan(out["ci_low"]) and np.isnan(out["ci_high"])
    with pytest.raises(ValueError, match="need values for both"):
        welch_interval([], [0.1])


def test_coverage_on_null_seed_means_is_nominal_at_three_seeds():
    rng = np.random.default_rng(0)
    covered = [(lambda o: o["ci_low"] <= 0 <= o["ci_high"])(welch_interval(rng.normal(0, 1, 3), rng.normal(0, 1, 3)))
               for _ in range(400)]
    assert 0.92 <= np.mean(covered) <= 0.98  # exact for normal seed means (the bootstrap: ~85 % at 3 seeds)


def test_planning_half_width_by_hand():
    # equal SDs s at k seeds: se = s·√(2/k), df = 2(k − 1); s = 0.01, k = 5: 2.3060 · 0.01 · √0.4
    assert welch_half_width(0.01, 0.01, 5) == pytest.approx(2.3060 * 0.01 * math.sqrt(0.4), rel=1e-4)
    assert welch_half_width(0.0, 0.0, 3) == 0.0
    with pytest.raises(ValueError, match="at least 2 seeds"):
        welch_half_width(0.01, 0.01, 1)


@pytest.mark.parametrize("a, b", [([0.10, 0.12, 0.17], [0.20, 0.21, 0.25]), ([1.0, 2.0, 4.0, 8.0], [3.0, 3.5, 2.0, 1.0])])
def test_planning_half_width_equals_welch_interval_on_samples_with_those_sds(a, b):
    out = welch_interval(a, b)
    half = (out["ci_high"] - out["ci_low"]) / 2
    assert welch_half_width(np.std(a, ddof=1), np.std(b, ddof=1), len(a)) == pytest.approx(half, rel=1e-9)


@pytest.mark.parametrize("sd_a, sd_b, effect", [(0.011, 0.033, 0.008), (0.0106, 0.0113, 0.007), (0.02, 0.0, 0.05)])
def test_seeds_to_resolve_is_the_first_count_whose_interval_is_narrow_enough(sd_a, sd_b, effect):
    k = seeds_to_resolve(sd_a, sd_b, effect)
    assert welch_half_width(sd_a, sd_b, k) < effect
    assert k == 2 or welch_half_width(sd_a, sd_b, k - 1) >= effect


def test_seeds_to_resolve_edge_cases():
    assert seeds_to_resolve(0.0, 0.0, 0.01) == 2  # no spread: the fewest seeds that give an interval
    assert seeds_to_resolve(0.01, 0.01, 0.0) is None  # no effect is ever resolved
    assert seeds_to_resolve(1.0, 1.0, 1e-4, max_seeds=100) is None
    # 2 seeds: df = 1, t = 12.706, se = 0.01/√2: half-width 0.090 < 0.2
    assert seeds_to_resolve(0.01, 0.0, 0.2) == 2

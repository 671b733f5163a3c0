"""rgbdvs.analysis.welch: Student's t quantiles against printed tables, Welch's interval by hand, coverage, the
permutation p, Holm, TOST and pooling by hand, and the noncentral-t power against simulation."""

import math

import numpy as np
import pytest

from rgbdvs.analysis.welch import (noncentral_t_sf, permutation_p, pooled_welch, seeds_for_power, t_cdf, t_quantile,
                          tost_margin, upper_bound, welch_half_width, welch_interval, welch_power)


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


def test_permutation_p_by_hand_and_against_random_relabelling():
    # 1, 2, 3 against 4, 5, 6: only the observed split and its mirror reach |difference| 3: 2 of C(6, 3) = 20
    assert permutation_p([1, 2, 3], [4, 5, 6]) == pytest.approx(2 / 20)
    assert permutation_p([1.0, 1.0], [1.0, 1.0]) == 1.0  # every split ties the observed 0
    rng = np.random.default_rng(3)
    a, b = rng.normal(0.0, 1.0, 5), rng.normal(0.8, 1.0, 5)
    pooled, observed = np.concatenate([a, b]), abs(a.mean() - b.mean())
    shuffled = np.array([rng.permutation(pooled) for _ in range(20000)])
    relabelled = np.abs(shuffled[:, :5].mean(axis=1) - shuffled[:, 5:].mean(axis=1))
    assert permutation_p(a, b) == pytest.approx(np.mean(relabelled >= observed - 1e-12), abs=0.01)
    with pytest.raises(ValueError, match="finite values"):
        permutation_p([0.1, np.nan], [0.2])


def test_welch_p_and_one_sided_bound_by_hand():
    out = welch_interval([1, 2, 3], [2, 4])  # difference −1, se √(4/3), df 32/19 (above)
    t = -1 / math.sqrt(4 / 3)
    assert out["p"] == pytest.approx(2 * t_cdf(t, 32 / 19))
    # the upper 95 % bound of b − a (sign −1): 1 + t_0.95 · se; TOST's margin is the larger end of the 90 % CI
    bound = 1 + t_quantile(0.95, 32 / 19) * math.sqrt(4 / 3)
    assert upper_bound(out, sign=-1.0) == pytest.approx(bound)
    assert tost_margin(out) == pytest.approx(bound)  # |−1 − h| > |−1 + h|
    assert np.isnan(upper_bound(welch_interval([0.2], [0.1, 0.3]), sign=1.0))


def test_pooling_two_identical_parts_halves_the_variance_and_doubles_the_df():
    part = welch_interval([0.10, 0.12, 0.17, 0.11], [0.20, 0.21, 0.25, 0.19])
    both = pooled_welch([part, part])
    assert both["difference"] == pytest.approx(part["difference"])
    assert both["se"] == pytest.approx(part["se"] / math.sqrt(2)) and both["df"] == pytest.approx(2 * part["df"])
    with pytest.raises(ValueError, match="positive se"):
        pooled_welch([part, welch_interval([0.2], [0.1, 0.3])])


def test_pooled_interval_covers_the_common_difference_at_its_level():
    rng = np.random.default_rng(11)
    covered = []
    for _ in range(300):  # two sets of 5 + 5 seeds, different spreads, the same true difference 0.01
        parts = [welch_interval(rng.normal(0.01, sd, 5), rng.normal(0.0, sd, 5)) for sd in (0.02, 0.006)]
        out = pooled_welch(parts)
        covered.append(out["ci_low"] <= 0.01 <= out["ci_high"])
    assert 0.91 <= np.mean(covered) <= 0.99


@pytest.mark.parametrize("df, delta", [(4, 0.0), (6.85, 0.53), (8, 2.0), (40, 1.0)])
def test_noncentral_t_tail_against_simulation(df, delta):
    rng = np.random.default_rng(int(df * 10 + delta * 100))
    draws = (rng.standard_normal(200_000) + delta) / np.sqrt(rng.chisquare(df, 200_000) / df)
    x = t_quantile(0.975, df)
    assert noncentral_t_sf(x, df, delta) == pytest.approx(np.mean(draws > x), abs=0.004)
    if delta == 0:
        assert noncentral_t_sf(x, df, 0.0) == pytest.approx(0.025, abs=1e-6)


@pytest.mark.parametrize("k, sd, effect", [(5, 0.01, 0.008), (5, 0.02, 0.008), (10, 0.01, 0.01)])
def test_welch_power_against_simulated_trials(k, sd, effect):
    # equal SDs and seeds: Welch's df is 2(k − 1), the pooled t-test's, so the power is exact there
    rng = np.random.default_rng(k)
    a, b = rng.normal(-effect, sd, (40_000, k)), rng.normal(0.0, sd, (40_000, k))
    se = np.sqrt(a.var(axis=1, ddof=1) / k + b.var(axis=1, ddof=1) / k)
    upper = a.mean(axis=1) - b.mean(axis=1) + t_quantile(0.975, 2 * (k - 1)) * se
    assert welch_power(sd, sd, k, k, -effect) == pytest.approx(np.mean(upper < 0), abs=0.01)


@pytest.mark.parametrize("sd_a, sd_b, effect", [(0.0282, 0.0183, 0.008), (0.0125, 0.0085, 0.007), (0.02, 0.0, 0.05)])
def test_seeds_for_power_is_the_first_count_that_reaches_it(sd_a, sd_b, effect):
    k = seeds_for_power(sd_a, sd_b, effect)
    assert welch_power(sd_a, sd_b, k, k, effect) >= 0.8
    assert k == 2 or welch_power(sd_a, sd_b, k - 1, k - 1, effect) < 0.8
    # the normal approximation (z-quantiles for t) needs a little fewer: the t-test's own df cost a few seeds
    normal = math.ceil((1.959964 + 0.841621) ** 2 * (sd_a ** 2 + sd_b ** 2) / effect ** 2)
    assert normal <= k <= normal + 3 or k == 2


def test_power_and_seed_count_edge_cases():
    assert seeds_for_power(0.01, 0.01, 0.0) is None  # no effect is ever detected
    assert seeds_for_power(1.0, 1.0, 1e-4, max_seeds=100) is None
    assert welch_power(0.0, 0.0, 3, 3, 0.01) == 1.0
    with pytest.raises(ValueError, match="at least 2 seeds"):
        welch_power(0.01, 0.01, 1, 5, 0.01)

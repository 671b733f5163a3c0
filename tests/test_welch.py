"""rgbdvs.welch: Student's t quantiles against printed tables, Welch's interval by hand, coverage."""

import math

import numpy as np
import pytest

from rgbdvs.welch import t_cdf, t_quantile, welch_interval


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

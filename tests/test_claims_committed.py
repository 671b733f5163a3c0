"""The converged scale's claims, recomputed here a second way from the committed files.

The package computes Welch's interval from the per-sample tables (``stats.per_seed_values``), its
t quantiles by integrating the density (``welch.t_cdf``), the permutation p by vectorised
enumeration and the power by integrating the noncentral t. This file reads the per-seed test
means from ``test_results.csv`` instead, takes t quantiles from the regularised incomplete beta
function (a continued fraction: another algorithm), enumerates the seed splits one by one and
simulates the power, and checks that the committed ``claims.csv`` and a fresh ``claim_rows``
agree with it.
"""

import itertools
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rgbdvs.analysis.claims import claim_rows, paper_tm_gaps
from rgbdvs.analysis.stats import DAY, load_per_sample

BASE = Path(__file__).resolve().parents[1] / "results" / "converged"


def _betacf(a: float, b: float, x: float) -> float:
    """The continued fraction of the incomplete beta function (modified Lentz)."""
    tiny, c, d = 1e-300, 1.0, 1.0 - (a + b) * x / (a + 1)
    d = 1 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 300):
        for numerator in (m * (b - m) * x / ((a + 2 * m - 1) * (a + 2 * m)),
                          -(a + m) * (a + b + m) * x / ((a + 2 * m) * (a + 2 * m + 1))):
            d = 1 + numerator * d
            d = 1 / (d if abs(d) > tiny else tiny)
            c = 1 + numerator / c
            c = c if abs(c) > tiny else tiny
            h *= d * c
    return h


def _incomplete_beta(a: float, b: float, x: float) -> float:
    front = math.exp(math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x))
    if x < (a + 1) / (a + b + 2):
        return front * _betacf(a, b, x) / a
    return 1 - front * _betacf(b, a, 1 - x) / b


def _t_cdf(t: float, df: float) -> float:
    if t == 0:
        return 0.5
    tail = 0.5 * _incomplete_beta(df / 2, 0.5, df / (df + t * t))
    return 1 - tail if t > 0 else tail


def _t_quantile(p: float, df: float) -> float:
    low, high = -50.0, 50.0
    for _ in range(100):
        mid = (low + high) / 2
        low, high = (mid, high) if _t_cdf(mid, df) < p else (low, mid)
    return (low + high) / 2


def _welch(a, b):
    va, vb = np.var(a, ddof=1) / len(a), np.var(b, ddof=1) / len(b)
    return np.mean(a) - np.mean(b), math.sqrt(va + vb), (va + vb) ** 2 / (va ** 2 / (len(a) - 1) + vb ** 2 / (len(b) - 1)), va, vb


def _split_p(a, b):
    pooled, observed, hits, total = list(a) + list(b), abs(np.mean(a) - np.mean(b)), 0, 0
    for chosen in itertools.combinations(range(len(pooled)), len(a)):
        rest = [pooled[i] for i in range(len(pooled)) if i not in chosen]
        hits += abs(np.mean([pooled[i] for i in chosen]) - np.mean(rest)) >= observed - 1e-12
        total += 1
    return hits / total, total


@pytest.fixture(scope="module")
def committed():
    if not (BASE / "claims.csv").is_file():
        pytest.skip("no committed converged claims")
    results = pd.read_csv(BASE / "test_results.csv")
    fresh = claim_rows(load_per_sample(BASE / "eval"), n_boot=50, seed=0)
    return results, pd.read_csv(BASE / "claims.csv"), fresh


def _tm(results, set_name, model):
    return results[(results["dataset"] == f"test_{set_name}") & (results["model"] == model)].sort_values("seed")["tm"].to_numpy()


@pytest.mark.parametrize("set_name", ["A", "B"])
def test_tm_claim_matches_a_second_computation(committed, set_name):
    results, claims, fresh = committed
    a1, a0 = _tm(results, set_name, "A1"), _tm(results, set_name, "A0")
    d, se, df, _, _ = _welch(a1, a0)
    effect = -paper_tm_gaps()[set_name]
    expect = {"estimate": d, "ci_low": d - _t_quantile(0.975, df) * se, "ci_high": d + _t_quantile(0.975, df) * se,
              "bound": -d + _t_quantile(0.95, df) * se, "p_vs_claim": _t_cdf((-d - effect) / se, df)}
    p_perm, splits = _split_p(a1, a0)
    assert splits == math.comb(len(a1) + len(a0), len(a1))
    # the power to see the paper's effect: simulated trials with the measured seed SDs
    rng = np.random.default_rng(0)
    sim1 = rng.normal(-effect, np.std(a1, ddof=1), (100_000, len(a1)))
    sim0 = rng.normal(0.0, np.std(a0, ddof=1), (100_000, len(a0)))
    sim_se = np.sqrt(sim1.var(axis=1, ddof=1) / len(a1) + sim0.var(axis=1, ddof=1) / len(a0))
    power = np.mean(sim1.mean(axis=1) - sim0.mean(axis=1) + _t_quantile(0.975, df) * sim_se < 0)
    for frame in (claims, fresh):
        row = frame[frame["claim"] == f"A1 has a lower TM than A0 (test_{set_name})"].iloc[0]
        for key, value in expect.items():
            assert row[key] == pytest.approx(value, abs=2e-6), key
        assert row["p_perm"] == pytest.approx(p_perm)
        assert row["power"] == pytest.approx(power, abs=0.01)  # simulation: Welch's df vary by trial


def test_tost_margin_and_pooled_row_match_a_second_computation(committed):
    results, claims, _ = committed
    parts = [_welch(_tm(results, s, "A1"), _tm(results, s, "A0")) for s in "AB"]
    weights = np.array([1 / p[1] ** 2 for p in parts])
    share = weights / weights.sum()
    d, var = float(share @ [p[0] for p in parts]), 1 / weights.sum()
    df = var ** 2 / sum((c ** 2 * p[3]) ** 2 / 4 + (c ** 2 * p[4]) ** 2 / 4 for c, p in zip(share, parts))
    row = claims[claims["claim"] == "A1 has a lower TM than A0 (both sets)"].iloc[0]
    half = _t_quantile(0.975, df) * math.sqrt(var)
    assert (row["estimate"], row["ci_low"], row["ci_high"]) == pytest.approx((d, d - half, d + half), abs=2e-6)
    assert row["bound"] == pytest.approx(-d + _t_quantile(0.95, df) * math.sqrt(var), abs=2e-6)
    for s, (d_s, se, df_s, _, _) in zip("AB", parts):  # TOST's smallest margin: the larger end of the 90 % CI
        margin = abs(d_s) + _t_quantile(0.95, df_s) * se
        claim = claims[claims["claim"] == f"A1 has a lower TM than A0 (test_{s})"].iloc[0]
        assert (claim["verdict"] == "equivalent (±0.035 TM)") == (margin < 0.035)


@pytest.mark.parametrize("set_name", ["A", "B"])
def test_night_contrast_matches_a_second_computation(committed, set_name):
    _, claims, _ = committed
    per_seed = {}
    for model in ("A1", "A0"):
        values = []
        for seed in range(5):
            frame = pd.read_csv(BASE / "eval" / f"{set_name}_{model}_seed{seed}_per_sample.csv")
            values.append(frame.loc[frame["time_of_day"] == "night", "tm"].mean()
                          - frame.loc[frame["time_of_day"].isin(DAY), "tm"].mean())
        per_seed[model] = values
    d, se, df, _, _ = _welch(per_seed["A1"], per_seed["A0"])
    row = claims[claims["claim"] == f"A1's advantage over A0 is larger at night (test_{set_name})"].iloc[0]
    assert row["estimate"] == pytest.approx(d, abs=1e-9)
    assert row["p_vs_claim"] == pytest.approx(_t_cdf(-d / se, df), abs=2e-6)  # one-sided, against the paper
    assert row["p_perm"] == pytest.approx(_split_p(per_seed["A1"], per_seed["A0"])[0])

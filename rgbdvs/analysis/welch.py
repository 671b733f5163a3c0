"""Seed-level inference: Welch's t interval over the per-seed test values, its tests, and power.

Why the seeds are the unit. The A1 − A0 gap of one scale varies because training runs differ
(initialisation, batch order) and because the test set is a sample of scenes. Measured on the
converged scale's committed per-sample files, the test samples carry 1–2 % of the variance of
the gap (set A: 1.5e-6 of 2.3e-4; set B: 1.1e-6 of 4.6e-5), and a mixed model (model, seed within
model, sample, model × sample) gives the same standard error as Welch's to the third digit. So
each training run's test mean is one observation, and Welch's interval over them — Student's t
with Welch–Satterthwaite degrees of freedom — is the headline interval: it counts the seed spread
with the right small-sample quantile. The hierarchical bootstrap of ``rgbdvs.analysis.stats`` draws the
seed level from only k values (variance × (k − 1)/k) and reads a normal-like percentile: on
seeded null tables its 95 % CI covered zero in 85–89 % of repeats at 3–5 seeds; it stays beside
Welch's as a secondary column. Beside the interval: the exact permutation p over the seed labels
(``permutation_p``: every split of the pooled seeds, C(k_a + k_b, k_a) of them), which assumes
no distribution at all.

Planning: ``welch_power`` is the chance that Welch's two-sided interval excludes zero on the side
of a true effect, from the noncentral t with the measured seed SDs taken for the true ones;
``seeds_for_power`` the fewest seeds per model that reach a power. Every function is pure numpy
and ``math`` (no scipy), so tests check them against brute force and simulation.
"""

from __future__ import annotations

import itertools
import math
from typing import Sequence

import numpy as np

__all__ = ["holm", "noncentral_t_sf", "permutation_p", "pooled_welch", "seeds_for_power", "t_cdf", "t_quantile",
           "tost_margin", "upper_bound", "welch_half_width", "welch_interval", "welch_power"]

MAX_SPLITS = 1_000_000  # permutation_p enumerates every split; beyond this it would take minutes


def t_cdf(t: float, df: float) -> float:
    """Student's t distribution function, by integrating the density (Simpson, 4000 panels)."""
    if df <= 0:
        raise ValueError(f"t_cdf: degrees of freedom must be > 0, got {df}")
    x = np.linspace(0.0, abs(t), 8001)
    log_norm = math.lgamma((df + 1) / 2) - math.lgamma(df / 2) - 0.5 * math.log(df * math.pi)
    density = np.exp(log_norm - (df + 1) / 2 * np.log1p(x * x / df))
    h = x[1] - x[0]
    area = h / 3 * (density[0] + density[-1] + 4 * density[1:-1:2].sum() + 2 * density[2:-1:2].sum())
    return 0.5 + math.copysign(area, t)


def t_quantile(p: float, df: float) -> float:
    """The p-quantile of Student's t with ``df`` degrees of freedom (bisection on ``t_cdf``)."""
    if not 0 < p < 1:
        raise ValueError(f"t_quantile: p must be in (0, 1), got {p}")
    if p < 0.5:
        return -t_quantile(1 - p, df)
    low, high = 0.0, 1.0
    while t_cdf(high, df) < p:  # the upper tail of df = 1 reaches far
        low, high = high, high * 2
    for _ in range(60):
        mid = (low + high) / 2
        low, high = (mid, high) if t_cdf(mid, df) < p else (low, mid)
    return (low + high) / 2


def welch_interval(values_a: Sequence[float], values_b: Sequence[float], *, confidence: float = 0.95) -> dict:
    """mean(a) − mean(b) with Welch's t interval and its two-sided p against 0; NaN where a model
    has fewer than 2 values (one seed gives no seed-to-seed spread to measure).

    Keys: difference, ci_low, ci_high, se, df, p, k_a, k_b, var_a, var_b (each mean's variance,
    s²/k, which ``pooled_welch`` combines)."""
    a, b = np.asarray(values_a, np.float64), np.asarray(values_b, np.float64)
    a, b = a[~np.isnan(a)], b[~np.isnan(b)]
    if a.size == 0 or b.size == 0:
        raise ValueError(f"welch_interval: need values for both models, got {a.size} and {b.size}")
    difference = float(a.mean() - b.mean())
    out = {"difference": difference, "ci_low": np.nan, "ci_high": np.nan, "se": np.nan, "df": np.nan, "p": np.nan,
           "k_a": int(a.size), "k_b": int(b.size), "var_a": np.nan, "var_b": np.nan}
    if min(a.size, b.size) < 2:
        return out
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    out.update(var_a=float(va), var_b=float(vb))
    if va + vb == 0:
        return {**out, "ci_low": difference, "ci_high": difference, "se": 0.0, "p": float(difference == 0)}
    se, df, half = _welch(va, vb, a.size, b.size, confidence)
    return {**out, "ci_low": difference - half, "ci_high": difference + half, "se": se, "df": df,
            "p": 2 * t_cdf(-abs(difference) / se, df)}


def _welch(va: float, vb: float, k_a: int, k_b: int, confidence: float) -> tuple[float, float, float]:
    """Welch's standard error, Welch–Satterthwaite degrees of freedom and half-width, from each
    mean's variance (``var / k``) and its count; the variances must not both be 0."""
    df = (va + vb) ** 2 / (va ** 2 / (k_a - 1) + vb ** 2 / (k_b - 1))
    se = math.sqrt(va + vb)
    return se, df, t_quantile(0.5 + confidence / 2, df) * se


def upper_bound(interval: dict, *, sign: float, confidence: float = 0.95) -> float:
    """The one-sided ``confidence`` upper bound of sign·(a − b) from a Welch result (``welch_interval``
    or ``pooled_welch``): with sign −1 and a lower-is-better metric, the largest advantage of a
    over b that the data leave standing. NaN without an interval."""
    if not np.isfinite(interval["se"]):
        return np.nan
    if interval["se"] == 0:
        return sign * interval["difference"]
    return sign * interval["difference"] + t_quantile(confidence, interval["df"]) * interval["se"]


def tost_margin(interval: dict, *, confidence: float = 0.95) -> float:
    """The smallest margin m at which the two one-sided tests (TOST, each at 1 − ``confidence``)
    declare a − b equivalent to 0 within ±m: the larger end, in size, of the 1 − 2(1 − confidence)
    interval (90 % for 95 %). NaN without an interval."""
    return max(upper_bound(interval, sign=1.0, confidence=confidence),
               upper_bound(interval, sign=-1.0, confidence=confidence))


def pooled_welch(parts: Sequence[dict], *, confidence: float = 0.95) -> dict:
    """Inverse-variance mean of several Welch results (e.g. one per test set), with its interval:
    the variance 1 / Σ 1/se², and Welch–Satterthwaite degrees of freedom over every model's seed
    variance (each weighted by its part's share of the mean)."""
    if not parts or any(not np.isfinite(p["se"]) or p["se"] <= 0 for p in parts):
        raise ValueError(f"pooled_welch: need parts with a positive se, got {[p.get('se') for p in parts]}")
    weights = np.array([1 / p["se"] ** 2 for p in parts])
    share = weights / weights.sum()
    difference = float(share @ [p["difference"] for p in parts])
    variance = 1 / weights.sum()
    terms = sum((c ** 2 * p["var_a"]) ** 2 / (p["k_a"] - 1) + (c ** 2 * p["var_b"]) ** 2 / (p["k_b"] - 1)
                for c, p in zip(share, parts))
    se, df = math.sqrt(variance), variance ** 2 / terms
    half = t_quantile(0.5 + confidence / 2, df) * se
    return {"difference": difference, "ci_low": difference - half, "ci_high": difference + half, "se": se,
            "df": df, "p": 2 * t_cdf(-abs(difference) / se, df), "share": share.tolist()}


def permutation_p(values_a: Sequence[float], values_b: Sequence[float]) -> float:
    """Exact two-sided permutation p of mean(a) − mean(b) over the seed labels: the share of all
    C(k_a + k_b, k_a) ways to split the pooled values into groups of k_a and k_b whose |difference|
    is at least the observed one (the observed split included)."""
    a, b = np.asarray(values_a, np.float64), np.asarray(values_b, np.float64)
    if a.size == 0 or b.size == 0 or np.isnan(a).any() or np.isnan(b).any():
        raise ValueError(f"permutation_p: need finite values for both models, got {a.tolist()} and {b.tolist()}")
    pooled, k = np.concatenate([a, b]), a.size
    if math.comb(pooled.size, k) > MAX_SPLITS:
        raise ValueError(f"permutation_p: {math.comb(pooled.size, k)} splits of {k} + {b.size} values exceed {MAX_SPLITS}")
    splits = np.array(list(itertools.combinations(range(pooled.size), k)))
    in_a = np.zeros((len(splits), pooled.size), bool)
    in_a[np.arange(len(splits))[:, None], splits] = True
    total = pooled.sum()
    sum_a = in_a @ pooled
    diffs = np.abs(sum_a / k - (total - sum_a) / b.size)
    observed = abs(a.mean() - b.mean())
    return float(np.mean(diffs >= observed - 1e-12 * max(1.0, observed)))  # ties within rounding count


def holm(p: Sequence[float]) -> np.ndarray:
    """Holm's step-down adjusted p-values (family-wise error); NaN entries stay NaN, out of the family."""
    p = np.asarray(p, np.float64)
    out = np.full(p.shape, np.nan)
    valid = np.flatnonzero(~np.isnan(p))
    order = valid[np.argsort(p[valid], kind="stable")]
    m = order.size
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[i]))
        out[i] = running
    return out


def _normal_sf(x: np.ndarray) -> np.ndarray:
    return 0.5 * np.vectorize(math.erfc)(np.asarray(x, np.float64) / math.sqrt(2))


def noncentral_t_sf(x: float, df: float, delta: float) -> float:
    """P(T > x) for T = (Z + delta) / √(V / df), Z standard normal, V chi-squared with df degrees:
    the normal tail averaged over the density of S = √(V / df) (Simpson on a grid that covers S's
    mass; log-density for large df)."""
    if df <= 0:
        raise ValueError(f"noncentral_t_sf: degrees of freedom must be > 0, got {df}")
    spread = 1 / math.sqrt(2 * df)  # S's standard deviation for large df
    high = 1 + 14 * spread + (8 if df < 3 else 0)  # df 1-2: S's upper tail reaches far
    s = np.linspace(max(0.0, 1 - 14 * spread), high, 8001)
    with np.errstate(divide="ignore"):
        log_density = (math.log(2) + (df / 2) * math.log(df / 2) - math.lgamma(df / 2)
                       + (df - 1) * np.log(np.maximum(s, 1e-300)) - df * s * s / 2)
    density = np.exp(log_density)
    values = density * _normal_sf(x * s - delta)
    h = s[1] - s[0]
    return float(h / 3 * (values[0] + values[-1] + 4 * values[1:-1:2].sum() + 2 * values[2:-1:2].sum()))


def welch_power(sd_a: float, sd_b: float, k_a: int, k_b: int, effect: float, *, confidence: float = 0.95) -> float:
    """The chance that Welch's two-sided ``confidence`` interval of a − b excludes zero on the side of a
    true difference ``effect``, with ``k_a`` and ``k_b`` seeds whose SDs are ``sd_a`` and ``sd_b``
    (taken for the true ones; Welch–Satterthwaite df at those SDs, noncentral t)."""
    if min(k_a, k_b) < 2:
        raise ValueError(f"welch_power: need at least 2 seeds per model, got {k_a} and {k_b}")
    va, vb = sd_a ** 2 / k_a, sd_b ** 2 / k_b
    if va + vb == 0:
        return 1.0 if effect != 0 else 0.0
    se, df, _ = _welch(va, vb, k_a, k_b, confidence)
    return noncentral_t_sf(t_quantile(0.5 + confidence / 2, df), df, abs(effect) / se)


def seeds_for_power(sd_a: float, sd_b: float, effect: float, *, power: float = 0.8, confidence: float = 0.95,
                    max_seeds: int = 100_000) -> int | None:
    """The fewest seeds per model (the same for both) at which ``welch_power`` reaches ``power``; None
    when no effect or more than ``max_seeds`` would be needed."""
    if effect == 0 or not 0 < power < 1:
        return None
    reaches = lambda k: welch_power(sd_a, sd_b, k, k, effect, confidence=confidence) >= power  # noqa: E731
    if not reaches(max_seeds):
        return None
    low, high = 1, 2  # reaches(high) will hold, reaches(low) does not (one seed has no interval)
    while not reaches(high):
        low, high = high, min(2 * high, max_seeds)
    while high - low > 1:  # power grows with the seeds
        mid = (low + high) // 2
        low, high = (low, mid) if reaches(mid) else (mid, high)
    return high


def welch_half_width(sd_a: float, sd_b: float, seeds: int, *, confidence: float = 0.95) -> float:
    """The half-width of Welch's interval with ``seeds`` seeds per model whose seed-to-seed standard
    deviations are ``sd_a`` and ``sd_b``: a planning figure, which takes measured SDs for true ones."""
    if seeds < 2:
        raise ValueError(f"welch_half_width: need at least 2 seeds per model, got {seeds}")
    va, vb = sd_a ** 2 / seeds, sd_b ** 2 / seeds
    return 0.0 if va + vb == 0 else _welch(va, vb, seeds, seeds, confidence)[2]

"""The pre-registered thin-object analysis: its test, its multiplicity correction and its verdicts."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from rgbdvs.analysis import thin_objects as thin
from rgbdvs.analysis.welch import t_cdf, t_quantile


def _runs(values: dict[tuple[str, str], list[float]]) -> pd.DataFrame:
    """One row a run from {(set, model): [IoU per seed]}."""
    rows = [{"set": s, "model": m, "run_seed": i, "value": v}
            for (s, m), vs in values.items() for i, v in enumerate(vs)]
    return pd.DataFrame(rows)


def _per_sample(values: dict[tuple[str, str], list[float]], *, samples: int = 4) -> pd.DataFrame:
    """Per-sample rows whose summed counts give each run the IoU asked, in every thin class
    (union 1000 per sample)."""
    rows = []
    for (s, m), vs in values.items():
        for seed, v in enumerate(vs):
            for i in range(samples):
                counts = {}
                for cls in ("pole", "pedestrian", "vehicle"):
                    counts.update({f"inter_{cls}": round(v * 1000), f"union_{cls}": 1000})
                rows.append({"set": s, "model": m, "run_seed": seed,
                             "time_of_day": "night" if i % 2 else "noon", **counts})
    return pd.DataFrame(rows)


def test_one_set_equals_students_pooled_two_sample_t():
    fused, rgb = [0.30, 0.25, 0.33, 0.28], [0.20, 0.24, 0.18]
    fit = thin.pooled_gap(_runs({("A", thin.ARMS[0]): fused, ("A", thin.ARMS[1]): rgb}))
    a, b = np.array(fused), np.array(rgb)
    pooled = ((a.size - 1) * a.var(ddof=1) + (b.size - 1) * b.var(ddof=1)) / (a.size + b.size - 2)
    se = math.sqrt(pooled * (1 / a.size + 1 / b.size))
    t = (a.mean() - b.mean()) / se
    assert fit["estimate"] == pytest.approx(a.mean() - b.mean())
    assert fit["se"] == pytest.approx(se)
    assert fit["df"] == a.size + b.size - 2
    assert fit["p"] == pytest.approx(2 * (1 - t_cdf(abs(t), fit["df"])))
    assert fit["lower_bound"] == pytest.approx(a.mean() - b.mean() - t_quantile(0.95, fit["df"]) * se)


def test_a_set_offset_does_not_move_the_pooled_gap():
    base = {("A", thin.ARMS[0]): [0.30, 0.26], ("A", thin.ARMS[1]): [0.20, 0.22],
            ("B", thin.ARMS[0]): [0.31, 0.27], ("B", thin.ARMS[1]): [0.19, 0.23]}
    shifted = {k: [v + (0.5 if k[0] == "B" else 0.0) for v in vs] for k, vs in base.items()}
    a, b = thin.pooled_gap(_runs(base)), thin.pooled_gap(_runs(shifted))
    # balanced design: the arm coefficient is the mean of the two sets' gaps
    assert a["estimate"] == pytest.approx(((0.28 - 0.21) + (0.29 - 0.21)) / 2)
    assert b["estimate"] == pytest.approx(a["estimate"]) and b["se"] == pytest.approx(a["se"])


def test_holm_by_hand():
    assert thin.holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    out = thin.holm([0.2, np.nan, 0.01])
    assert out[0] == pytest.approx(0.2) and np.isnan(out[1]) and out[2] == pytest.approx(0.02)


def _seeded(effect: float, sd: float, seeds: int, seed: int) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    values = {}
    for s, offset in (("A", 0.25), ("B", 0.35)):
        values[(s, thin.ARMS[0])] = list(offset + effect + sd * rng.standard_normal(seeds))
        values[(s, thin.ARMS[1])] = list(offset + sd * rng.standard_normal(seeds))
    return _per_sample({k: [min(max(v, 0.0), 1.0) for v in vs] for k, vs in values.items()})


@pytest.mark.parametrize("effect, expected", [(0.10, "held"), (-0.10, "refuted")])
def test_a_clear_effect_is_decided_in_its_direction(effect, expected):
    frame = thin.analyse(_seeded(effect, 0.01, thin.DESIGN_SEEDS, seed=1)).set_index("endpoint")
    assert frame.loc["pole IoU", "verdict"] == expected
    assert (frame.loc["pole IoU", "lower_bound"] > 0) == (effect > 0)


@pytest.mark.parametrize("seeds, expected", [(2, "held (interim: 2 of 4 seeds)"), (3, "held (interim: 3 of 4 seeds)"),
                                             (4, "held"), (5, "held")])
def test_a_verdict_before_the_designs_runs_reads_as_an_interim_look(seeds, expected):
    frame = thin.analyse(_seeded(0.10, 0.01, seeds, seed=1)).set_index("endpoint")
    assert frame.loc["pole IoU", "verdict"] == expected


def test_one_short_cell_makes_the_look_interim():
    values = _seeded(0.10, 0.01, thin.DESIGN_SEEDS, seed=1)
    short = values[~((values["set"] == "B") & (values["model"] == thin.ARMS[1]) & (values["run_seed"] == 3))]
    frame = thin.analyse(short).set_index("endpoint")
    assert frame.loc["pole IoU", "min_seeds"] == 3
    assert frame.loc["pole IoU", "verdict"] == "held (interim: 3 of 4 seeds)"
    assert thin.interim("undecided", 3) == "undecided"
    from rgbdvs.analysis.claims import is_verdict

    assert is_verdict(thin.interim("held", 3)) and is_verdict(thin.interim("refuted", 2))
    assert not is_verdict("held (interim)")


def test_one_seed_of_an_arm_is_undecided_however_large_the_gap():
    frame = thin.analyse(_seeded(0.30, 0.001, 1, seed=2))
    assert set(frame["verdict"]) == {"undecided (one seed)"}


def test_null_tables_reject_at_about_alpha():
    rng = np.random.default_rng(4)
    rejected = 0
    for _ in range(300):
        values = {(s, m): list(offset + 0.03 * rng.standard_normal(3))
                  for s, offset in (("A", 0.2), ("B", 0.4)) for m in thin.ARMS}
        rejected += thin.pooled_gap(_runs(values))["p"] < thin.ALPHA
    assert 0.012 < rejected / 300 < 0.088  # α = 0.05, three binomial SDs (0.0126) either side


def test_secondary_endpoints_are_holm_adjusted_and_the_primary_is_not():
    frame = thin.analyse(_seeded(0.02, 0.02, 3, seed=3))
    secondary = frame[~frame["primary"]]
    assert frame.loc[frame["primary"], "p_adjusted"].item() == frame.loc[frame["primary"], "p"].item()
    assert secondary["p_adjusted"].tolist() == pytest.approx(thin.holm(secondary["p"].tolist()))


def test_run_values_sum_counts_and_filter_the_time_of_day():
    table = _per_sample({("A", thin.ARMS[0]): [0.25], ("A", thin.ARMS[1]): [0.5]}, samples=2)
    table.loc[table["time_of_day"] == "night", "inter_pole"] = 0  # the night sample segments nothing
    night = thin.run_values(table, thin.Endpoint("n", "pole", time_of_day="night"))
    whole = thin.run_values(table, thin.Endpoint("w", "pole"))
    assert night["value"].tolist() == [0.0, 0.0]
    assert sorted(whole["value"].tolist()) == pytest.approx([0.125, 0.25])  # (250 + 0) / 2000, (500 + 0) / 2000


def _noncentral_t_power(effect: float, sd: float, seeds_per_cell: int) -> float:
    """The same power by integrating over the residual chi-square: P(|Z + λ| > c·sqrt(V/df))."""
    n = 4 * seeds_per_cell
    df, lam = n - 3, effect / (sd * math.sqrt(1 / seeds_per_cell))  # SE = sd·sqrt(2 / (2k))
    c = t_quantile(0.975, df)
    v = np.linspace(1e-9, df + 60 * math.sqrt(2 * df), 200_001)
    density = np.exp((df / 2 - 1) * np.log(v) - v / 2 - (df / 2) * math.log(2) - math.lgamma(df / 2))
    phi = np.vectorize(lambda x: 0.5 * math.erfc(-x / math.sqrt(2)))
    s = c * np.sqrt(v / df)
    return float(np.trapezoid((1 - phi(s - lam) + phi(-s - lam)) * density, v))


@pytest.mark.parametrize("effect, sd, seeds", [(0.0, 0.05, 3), (0.10, 0.05, 3), (0.10, 0.07, 4), (0.10, 0.05, 2)])
def test_simulated_power_equals_the_noncentral_t(effect, sd, seeds):
    assert thin.power(effect=effect, sd=sd, seeds_per_cell=seeds) == pytest.approx(
        _noncentral_t_power(effect, sd, seeds), abs=0.01)


def test_missing_columns_are_named():
    with pytest.raises(KeyError, match="union_pole"):
        thin.run_values(pd.DataFrame({"set": [], "model": [], "run_seed": [], "inter_pole": []}),
                        thin.ENDPOINTS[0])

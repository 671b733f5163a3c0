"""The thin-object comparison, fixed in code before the runs it decides were trained.

The paper says fusing DVS helps on small objects (poles, pedestrians, vehicles; its Fig. 4). With
the paper's joint Dice neither A0 nor A1 learns these classes here, so the comparison is between
the two arms trained with the class-mean Dice, which do: ``A1-classmean`` against ``A0-classmean``.

Pre-registered analysis (``ENDPOINTS``, ``ALPHA``, ``MIN_SEEDS``; nothing here is chosen after
seeing the runs it decides):

- unit: one training run; its value is the class's IoU over the whole test split (ratio of the
  summed per-sample intersections and unions, as ``per_class.csv`` reports it), so the seeds carry
  the spread and the 200 shared test samples are one measurement per run;
- primary endpoint: the pole IoU gap A1-classmean − A0-classmean, both sets pooled by ordinary least
  squares with the set as a fixed effect (``iou ~ set + arm``, one residual variance), two-sided
  t at α = 0.05 on n − 3 degrees of freedom, reported with its one-sided 95 % lower bound;
- secondary endpoints: the pedestrian and vehicle gaps and the pole gap over night test samples
  only, each by the same model, their p-values Holm-adjusted as one family of three;
- a verdict needs at least ``MIN_SEEDS`` runs of each arm on each set; with fewer the row reads
  "undecided (one seed)" whatever its p-value, as every other comparison of the package;
- the design is ``DESIGN_SEEDS`` runs of each arm on each set (seeds 0-3), the size its power was
  planned for. The test is run again as each seed lands, and every such look is another chance of a
  false verdict, so one reached with fewer runs reads as an interim look ("held (interim: 3 of 4
  seeds)"); only the design's runs decide at α.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from rgbdvs.analysis.welch import holm, t_cdf, t_quantile  # noqa: F401 (holm: part of this module's API)

__all__ = ["ARMS", "ALPHA", "DESIGN_SEEDS", "ENDPOINTS", "MIN_SEEDS", "Endpoint", "analyse", "holm", "interim",
           "is_interim", "pooled_gap", "power", "read_committed_arms", "run_values"]

ARMS = ("A1-classmean", "A0-classmean")  # (fused, RGB only): the gap is fused − RGB only
ALPHA = 0.05
MIN_SEEDS = 2
DESIGN_SEEDS = 4


@dataclass(frozen=True)
class Endpoint:
    """One class's IoU gap, over all test samples or over one time of day's."""

    name: str
    cls: str
    time_of_day: str | None = None
    primary: bool = False


ENDPOINTS = (
    Endpoint("pole IoU", "pole", primary=True),
    Endpoint("pedestrian IoU", "pedestrian"),
    Endpoint("vehicle IoU", "vehicle"),
    Endpoint("pole IoU at night", "pole", time_of_day="night"),
)


def run_values(table: pd.DataFrame, endpoint: Endpoint) -> pd.DataFrame:
    """One row per training run of either arm: set, model, run_seed and the endpoint's IoU.

    ``table`` holds per-sample test rows with ``set``, ``model``, ``run_seed``, ``time_of_day`` and
    ``inter_<class>`` / ``union_<class>`` pixel counts (the committed ``per_sample.csv`` columns).
    """
    need = {"set", "model", "run_seed", f"inter_{endpoint.cls}", f"union_{endpoint.cls}"}
    if endpoint.time_of_day is not None:
        need.add("time_of_day")
    missing = sorted(need - set(table.columns))
    if missing:
        raise KeyError(f"thin_objects.run_values: the per-sample table lacks columns {missing}")
    rows = table[table["model"].isin(ARMS)]
    if endpoint.time_of_day is not None:
        rows = rows[rows["time_of_day"].astype(str) == endpoint.time_of_day]
    sums = rows.groupby(["set", "model", "run_seed"], as_index=False)[
        [f"inter_{endpoint.cls}", f"union_{endpoint.cls}"]].sum()
    union = sums[f"union_{endpoint.cls}"].to_numpy(np.float64)
    sums["value"] = np.where(union > 0, sums[f"inter_{endpoint.cls}"] / np.where(union > 0, union, 1.0), np.nan)
    return sums[["set", "model", "run_seed", "value"]].astype({"set": str})


def pooled_gap(values: pd.DataFrame) -> dict:
    """OLS of ``value ~ set + arm`` over the runs in ``values`` (one row a run): the arm coefficient
    (fused − RGB only) with its standard error, t, two-sided p, 95 % interval and one-sided 95 %
    lower bound. Fewer than 4 runs, or no residual degree of freedom, give NaN statistics."""
    values = values.dropna(subset=["value"])
    sets = sorted(values["set"].unique())
    y = values["value"].to_numpy(np.float64)
    fused = (values["model"] == ARMS[0]).to_numpy(np.float64)
    design = np.column_stack([np.ones_like(y), fused] + [(values["set"] == s).to_numpy(np.float64) for s in sets[1:]])
    out = {"estimate": np.nan, "se": np.nan, "df": 0, "t": np.nan, "p": np.nan, "ci_low": np.nan,
           "ci_high": np.nan, "lower_bound": np.nan, "n_runs": int(y.size)}
    if y.size == 0 or np.linalg.matrix_rank(design) < design.shape[1]:
        return out
    coef, *_ = np.linalg.lstsq(design, y, rcond=None)
    df = int(y.size - design.shape[1])
    out.update(estimate=float(coef[1]), df=df)
    if df < 1:
        return out
    residual = y - design @ coef
    sigma2 = float(residual @ residual) / df
    se = math.sqrt(sigma2 * np.linalg.inv(design.T @ design)[1, 1])
    if se == 0:
        return out
    t = coef[1] / se
    half = t_quantile(1 - ALPHA / 2, df) * se
    out.update(se=se, t=float(t), p=float(2 * (1 - t_cdf(abs(t), df))), ci_low=float(coef[1] - half),
               ci_high=float(coef[1] + half), lower_bound=float(coef[1] - t_quantile(1 - ALPHA, df) * se))
    return out


def _seeds_per_cell(values: pd.DataFrame) -> int:
    """The fewest runs of one arm on one set (0 where an arm is missing from a set)."""
    counts = values.dropna(subset=["value"]).groupby(["set", "model"]).size()
    cells = pd.MultiIndex.from_product([sorted(values["set"].unique()), ARMS])
    return int(counts.reindex(cells, fill_value=0).min()) if len(values) else 0


def analyse(table: pd.DataFrame) -> pd.DataFrame:
    """Every endpoint of ``ENDPOINTS``: estimate, interval, p (Holm-adjusted among the secondary
    ones), the one-sided bound, the runs it rests on and its verdict."""
    rows = []
    for endpoint in ENDPOINTS:
        values = run_values(table, endpoint)
        fit = pooled_gap(values)
        rows.append({"endpoint": endpoint.name, "primary": endpoint.primary, **fit,
                     "min_seeds": _seeds_per_cell(values)})
    frame = pd.DataFrame(rows)
    secondary = ~frame["primary"]
    frame["p_adjusted"] = frame["p"]
    frame.loc[secondary, "p_adjusted"] = holm(frame.loc[secondary, "p"].tolist())
    frame["verdict"] = [_verdict(r) for r in frame.itertuples()]
    frame["bound"] = [f"{ARMS[0]}'s {r.endpoint} advantage > {r.lower_bound:+.3f}, 95 %"
                      if np.isfinite(r.lower_bound) else "" for r in frame.itertuples()]
    return frame


INTERIM = re.compile(r"(held|refuted) \(interim: \d+ of \d+ seeds\)")  # what ``interim`` writes


def interim(verdict: str, min_seeds: int) -> str:
    """``verdict`` as it reads where the fewest runs of an arm on a set, ``min_seeds``, are fewer
    than the design's: a held or refuted claim is then an interim look."""
    if verdict in ("held", "refuted") and min_seeds < DESIGN_SEEDS:
        return f"{verdict} (interim: {min_seeds} of {DESIGN_SEEDS} seeds)"
    return verdict


def is_interim(text: str) -> bool:
    """Whether ``text`` is a verdict ``interim`` marked as an interim look."""
    return INTERIM.fullmatch(text) is not None


def _verdict(row) -> str:
    if row.min_seeds < MIN_SEEDS:
        return "undecided (one seed)"
    if not np.isfinite(row.p_adjusted):
        return "undecided"
    if row.p_adjusted >= ALPHA:
        return "undecided"
    return interim("held" if row.estimate > 0 else "refuted", row.min_seeds)


def power(*, effect: float, sd: float, seeds_per_cell: int, n_sets: int = 2, n_sim: int = 20_000,
          seed: int = 0) -> float:
    """The primary test's power: the share of ``n_sim`` simulated experiments (``seeds_per_cell``
    runs of each arm on each of ``n_sets`` sets, normal run-to-run spread ``sd``, set effects of
    any size) whose two-sided α-level test rejects, with the fused arm ahead by ``effect``."""
    rng = np.random.default_rng(seed)
    sets = np.repeat(np.arange(n_sets), 2 * seeds_per_cell)
    fused = np.tile(np.repeat([1.0, 0.0], seeds_per_cell), n_sets)
    design = np.column_stack([np.ones_like(fused), fused] + [(sets == s).astype(float) for s in range(1, n_sets)])
    df = design.shape[0] - design.shape[1]
    if df < 1:
        raise ValueError(f"thin_objects.power: {design.shape[0]} runs leave no residual degree of freedom")
    y = effect * fused + sd * rng.standard_normal((n_sim, fused.size))
    pinv = np.linalg.pinv(design)
    coef = y @ pinv.T
    residual = y - coef @ design.T
    se = np.sqrt((residual ** 2).sum(axis=1) / df * np.linalg.inv(design.T @ design)[1, 1])
    return float(np.mean(np.abs(coef[:, 1] / se) > t_quantile(1 - ALPHA / 2, df)))


def read_committed_arms(runs_dir: Path | str) -> pd.DataFrame:
    """The per-sample test rows of every committed run of either arm under ``runs_dir``
    (``results/<scale>/runs/<set>_<model>_seed<n>/eval/per_sample.csv``), tagged with the run's
    model and seed; a run folder without its per-sample file is an error that names it."""
    from rgbdvs.runs import RunTag

    frames = []
    for folder in sorted(Path(runs_dir).iterdir()):
        try:
            tag = RunTag.parse(folder.name)
        except ValueError:
            continue
        if tag.model not in ARMS:
            continue
        path = folder / "eval" / "per_sample.csv"
        if not path.is_file():
            raise FileNotFoundError(f"thin_objects: committed run {folder} has no {path.name} under eval/")
        frames.append(pd.read_csv(path).assign(set=tag.set, model=tag.model, run_seed=tag.seed))
    if not frames:
        raise FileNotFoundError(f"thin_objects: no committed run of {ARMS} under {runs_dir}")
    return pd.concat(frames, ignore_index=True)

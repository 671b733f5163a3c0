"""Paired model differences with hierarchical-bootstrap confidence intervals.

Input: the per-sample tables ``rgbdvs.evaluate`` writes (``<set>_<model>_seed<k>_per_sample.csv``,
one row per test sample: meta, ``mae``, ``iou``, ``tm``, ``iou_<class>`` and, where evaluate
wrote them, ``inter_<class>``/``union_<class>`` pixel counts). :func:`load_per_sample` stacks
them into one long table with ``model`` and ``run_seed`` (the training seed, from the file
name; the ``seed`` column evaluate writes is the data seed and becomes ``data_seed``) and
``ego`` ("moving" where ``ego_speed`` > 0, else "still").

The statistic for models A and B on one test set is

    mean over A's seeds of (mean over test samples of A's metric)
  − mean over B's seeds of (mean over test samples of B's metric),

and its 95 % CI comes from a hierarchical bootstrap (:func:`paired_bootstrap`):

* **Seeds** are resampled with replacement, **independently per model**: seed k of A1 and
  seed k of A0 are unrelated training runs (different initialisations, different batch
  orders), so there is no pairing between them to keep.
* **Test samples** are resampled with replacement once per replicate and that same draw is
  used for every seed of both models. This is the pairing: a hard sample is hard for every
  run, and drawing it for A and B together cancels its difficulty from the difference. The
  test set is the same for every seed (samples are crossed with seeds, not nested in them),
  so one draw shared by the seeds is the resampling "within" them that matches how the
  estimate was made; a fresh draw per seed would shrink the test-sample part of the
  variance by the number of seeds.

Subsets (time of day, ego moving or still, weather) keep their samples fixed by value and
resample within them. Per-class IoU is, per seed, a ratio of sums over the (resampled)
samples when counts are present — recomputed in every replicate, never an average of
ratios — and otherwise the mean of the per-sample IoUs where the class is present; the
``estimator`` column says which. The class-mean IoU is the mean over classes of those
per-seed class IoUs; ``iou`` is the paper's joint IoU (Eq. 8, per sample, then the mean).

Caveat: with few seeds the seed level has few distinct resamples and the bootstrap
underestimates the seed-to-seed variance by a factor (k − 1)/k, so the CIs are too narrow,
not too wide. Measured on null tables where seeds dominate (seed sd 0.01, noise sd 0.02,
50 samples, 150 repeats): a nominal 95 % CI covers 0 in 85 % of repeats with 3 seeds per
model, 89 % with 5 and 94 % with 8. So the bootstrap is a secondary interval: the claims'
verdicts (``rgbdvs.analysis.claims``) come from Welch's interval over the per-seed values
(``per_seed_values``, ``rgbdvs.analysis.welch``), and ``exploratory_gaps`` puts that interval, its p and
the exact permutation p beside every bootstrap row of ``gaps.csv``, Holm-adjusted within each
family of subset rows, with no verdict.
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from rgbdvs.constants import CLASSES
from rgbdvs.fileio import read_table

__all__ = ["CONDITIONS", "DIRECTIONS", "VERDICTS", "Draws", "compare_pairs", "draw", "exploratory_gaps",
           "load_per_sample", "night_day_contrast", "paired_bootstrap", "per_seed_values", "run_rows",
           "seed_level_tests", "verdict", "with_ego", "write_csv"]

CONDITIONS = ("time_of_day", "ego", "weather")
DIRECTIONS = ("negative", "positive")  # the sign of A − B that the paper claims
VERDICTS = ("held", "refuted", "undecided")
LOWER_IS_BETTER = {"tm": True, "mae": True}  # every IoU: higher is better
SAMPLE_KEY = "index"
PER_SAMPLE_COLUMNS = (SAMPLE_KEY, "tm")  # what every per-sample table holds (evaluate writes more)
_FILE = re.compile(r"^(?P<set>[^_]+)_(?P<model>.+)_seed(?P<run_seed>\d+)_per_sample$")


# --- loading -------------------------------------------------------------------------------


def load_per_sample(directory: str | Path) -> pd.DataFrame:
    """Stack every ``<set>_<model>_seed<k>_per_sample.csv`` under ``directory`` into one table."""
    directory = Path(directory)
    frames = []
    for path in sorted(directory.glob("*_per_sample.csv")):
        match = _FILE.match(path.stem)
        if match is None:
            raise ValueError(f"load_per_sample: {path} is not named <set>_<model>_seed<k>_per_sample.csv")
        frame = read_table(path, PER_SAMPLE_COLUMNS)
        if "set" in frame and not (frame["set"].astype(str) == match["set"]).all():
            raise ValueError(f"load_per_sample: {path} holds rows of set(s) "
                             f"{sorted(frame['set'].astype(str).unique())}, its name says {match['set']!r}")
        frames.append(run_rows(frame, set_name=match["set"], model=match["model"], run_seed=int(match["run_seed"])))
    if not frames:
        raise FileNotFoundError(f"load_per_sample: no *_per_sample.csv under {directory}")
    return with_ego(pd.concat(frames, ignore_index=True))


def run_rows(frame: pd.DataFrame, *, set_name: str, model: str, run_seed: int) -> pd.DataFrame:
    """One run's per-sample table (``evaluate``'s) as ``load_per_sample`` stacks it: the data's
    ``seed`` column renamed ``data_seed``, the run's set, model and training seed added."""
    frame = frame.rename(columns={"seed": "data_seed"})
    frame["set"], frame["model"], frame["run_seed"] = set_name, model, int(run_seed)
    return frame


def with_ego(table: pd.DataFrame) -> pd.DataFrame:
    """``table`` with an ``ego`` column, "moving" or "still" from ``ego_speed`` (where it has one)."""
    if "ego_speed" in table:
        table["ego"] = np.where(table["ego_speed"] > 0, "moving", "still")
    return table


# --- verdicts ------------------------------------------------------------------------------


def verdict(ci_low: float, ci_high: float, direction: str) -> str:
    """"held" where the CI excludes 0 on the paper's side, "refuted" where it excludes 0 on
    the other side, "undecided" where it contains 0 (a bound exactly at 0 does not exclude it).

    ``direction``: "negative" (the paper claims A − B < 0, e.g. A1's TM below A0's) or "positive".
    """
    if direction not in DIRECTIONS:
        raise KeyError(f"verdict: unknown direction {direction!r}; valid: {', '.join(DIRECTIONS)}")
    if not (np.isfinite(ci_low) and np.isfinite(ci_high)):
        raise ValueError(f"verdict: CI bounds must be finite, got [{ci_low}, {ci_high}]")
    if ci_low > ci_high:
        raise ValueError(f"verdict: reversed CI, ci_low={ci_low} > ci_high={ci_high}")
    if ci_high < 0:
        return "held" if direction == "negative" else "refuted"
    if ci_low > 0:
        return "held" if direction == "positive" else "refuted"
    return "undecided"


def better_direction(metric: str) -> str:
    """The sign of A − B when A is the better model on ``metric``."""
    return "negative" if LOWER_IS_BETTER.get(metric, False) else "positive"


# --- resampling ----------------------------------------------------------------------------


@dataclass(frozen=True)
class Draws:
    """Bootstrap draws as multiplicities: row r of each array is replicate r."""

    seeds_a: np.ndarray  # (R, k_a) how often each of A's seeds was drawn
    seeds_b: np.ndarray  # (R, k_b)
    samples: np.ndarray  # (R, n) how often each test sample was drawn (shared by A and B)


def draw(k_a: int, k_b: int, n: int, *, n_boot: int, rng: np.random.Generator) -> Draws:
    """Seeds of A and of B resampled independently, test samples once per replicate."""
    if min(k_a, k_b, n) < 1:
        raise ValueError(f"draw: need ≥ 1 seed per model and ≥ 1 sample, got k_a={k_a}, k_b={k_b}, n={n}")

    def counts(size: int) -> np.ndarray:
        return rng.multinomial(size, np.full(size, 1.0 / size), size=n_boot).astype(np.float64)

    return Draws(seeds_a=counts(k_a), seeds_b=counts(k_b), samples=counts(n))


def identity_draws(k_a: int, k_b: int, n: int) -> Draws:
    """The original data as one "replicate": every seed and sample once (the point estimate)."""
    return Draws(seeds_a=np.ones((1, k_a)), seeds_b=np.ones((1, k_b)), samples=np.ones((1, n)))


def _per_seed_ratio(num: np.ndarray, den: np.ndarray, samples: np.ndarray) -> np.ndarray:
    """(k, n) numerators/denominators, (R, n) sample weights → (k, R) weighted ratio of sums;
    NaN where the weighted denominator is 0."""
    top, bottom = num @ samples.T, den @ samples.T
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(bottom > 0, top / np.where(bottom > 0, bottom, 1.0), np.nan)


def _seed_mean(per_seed: np.ndarray, seeds: np.ndarray) -> np.ndarray:
    """(k, R) per-seed values, (R, k) seed multiplicities → (R,) mean over the drawn seeds,
    skipping seeds whose value is NaN (a class absent from all their drawn samples)."""
    values = per_seed.T
    present = ~np.isnan(values)
    weight = (seeds * present).sum(axis=1)
    total = (seeds * np.where(present, values, 0.0)).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(weight > 0, total / np.where(weight > 0, weight, 1.0), np.nan)


# --- quantities ----------------------------------------------------------------------------


def _class_parts(runs: list[pd.DataFrame], cls: str) -> tuple[np.ndarray, np.ndarray, str]:
    """(k, n) numerator and denominator of one class's IoU, and the estimator's name."""
    if all(f"inter_{cls}" in r and f"union_{cls}" in r for r in runs):
        num = np.stack([r[f"inter_{cls}"].to_numpy(np.float64) for r in runs])
        den = np.stack([r[f"union_{cls}"].to_numpy(np.float64) for r in runs])
        return num, den, "ratio_of_sums"
    values = np.stack([r[f"iou_{cls}"].to_numpy(np.float64) for r in runs])
    present = ~np.isnan(values)
    return np.where(present, values, 0.0), present.astype(np.float64), "sample_mean"


def _per_seed_replicates(runs: list[pd.DataFrame], samples: np.ndarray,
                         classes: Sequence[str]) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """Every quantity of one model as (k, R) values, seed by seed under each row of sample
    weights ``samples`` (R, n), and each quantity's estimator."""
    out: dict[str, np.ndarray] = {}
    estimator: dict[str, str] = {}
    ones = np.ones((len(runs), len(runs[0])))
    for metric in ("tm", "mae", "iou"):
        values = np.stack([r[metric].to_numpy(np.float64) for r in runs])
        out[metric] = _per_seed_ratio(values, ones, samples)
        estimator[metric] = "sample_mean"
    per_class = []
    for cls in classes:
        num, den, name = _class_parts(runs, cls)
        out[f"iou_{cls}"] = _per_seed_ratio(num, den, samples)  # (k, R)
        per_class.append(out[f"iou_{cls}"])
        estimator[f"iou_{cls}"] = name
    if per_class:
        with warnings.catch_warnings():  # an all-NaN column stays NaN, as wanted
            warnings.simplefilter("ignore", RuntimeWarning)
            out["iou_class_mean"] = np.nanmean(np.stack(per_class), axis=0)  # (k, R)
        estimator["iou_class_mean"] = "mean_over_classes:" + "/".join(sorted(set(estimator[f"iou_{c}"] for c in classes)))
    return out, estimator


def _model_replicates(runs: list[pd.DataFrame], seeds: np.ndarray, samples: np.ndarray,
                      classes: Sequence[str]) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """Every quantity of one model as (R,) replicate values (the mean over the drawn seeds), and
    each quantity's estimator."""
    per_seed, estimator = _per_seed_replicates(runs, samples, classes)
    return {metric: _seed_mean(values, seeds) for metric, values in per_seed.items()}, estimator


def per_seed_values(table: pd.DataFrame, *, set_name: str, model: str, mask: np.ndarray | None = None,
                    classes: Sequence[str] = CLASSES) -> dict[str, np.ndarray]:
    """Each quantity of ``paired_bootstrap`` for every training seed of ``model`` on ``set_name`` (seed
    order), on the test samples ``mask`` selects (sorted by sample key; default all): the values
    Welch's interval and the permutation test treat as one observation each (``rgbdvs.analysis.welch``)."""
    runs, _ = _runs(table, set_name, model)
    weights = np.ones((1, len(runs[0]))) if mask is None else np.asarray(mask, np.float64)[None, :]
    classes = [c for c in classes if f"iou_{c}" in runs[0] or f"inter_{c}" in runs[0]]
    values, _ = _per_seed_replicates(runs, weights, classes)
    return {metric: v[:, 0] for metric, v in values.items()}


# --- the comparison ------------------------------------------------------------------------


def _runs(table: pd.DataFrame, set_name: str, model: str) -> tuple[list[pd.DataFrame], list[int]]:
    rows = table[(table["set"].astype(str) == str(set_name)) & (table["model"] == model)]
    if rows.empty:
        have = sorted(set(zip(table["set"].astype(str), table["model"])))
        raise KeyError(f"paired_bootstrap: no rows for set {set_name!r}, model {model!r}; have {have}")
    seeds = sorted(rows["run_seed"].unique().tolist())
    runs = [rows[rows["run_seed"] == s].sort_values(SAMPLE_KEY).reset_index(drop=True) for s in seeds]
    return runs, seeds


def _check_paired(runs_a, seeds_a, runs_b, seeds_b, model_a, model_b) -> np.ndarray:
    keys = runs_a[0][SAMPLE_KEY].to_numpy()
    if len(np.unique(keys)) != len(keys):
        raise ValueError(f"paired_bootstrap: {model_a} seed {seeds_a[0]} has duplicate sample {SAMPLE_KEY}s")
    for model, runs, seeds in ((model_a, runs_a, seeds_a), (model_b, runs_b, seeds_b)):
        for run, s in zip(runs, seeds):
            other = run[SAMPLE_KEY].to_numpy()
            if len(other) != len(keys) or not np.array_equal(other, keys):
                raise ValueError(f"paired_bootstrap: {model} seed {s} has {len(other)} test samples that are not "
                                 f"the {len(keys)} of {model_a} seed {seeds_a[0]}; pairing needs the same test set")
    return keys


def _subsets(first_run: pd.DataFrame, conditions: Sequence[str]) -> list[tuple[str, str, np.ndarray]]:
    """("all", "all", every sample), then one entry per value of each condition column present."""
    out = [("all", "all", np.ones(len(first_run), dtype=bool))]
    for cond in conditions:
        if cond in first_run:
            for value in sorted(first_run[cond].dropna().astype(str).unique()):
                out.append((cond, value, (first_run[cond].astype(str) == value).to_numpy()))
    return out


def _subset_rows(runs_a, runs_b, mask, draws_fn, classes) -> list[dict]:
    sub_a = [r[mask].reset_index(drop=True) for r in runs_a]
    sub_b = [r[mask].reset_index(drop=True) for r in runs_b]
    k_a, k_b, n = len(sub_a), len(sub_b), int(mask.sum())
    point = identity_draws(k_a, k_b, n)
    boot = draws_fn(k_a, k_b, n)
    est_a, names = _model_replicates(sub_a, point.seeds_a, point.samples, classes)
    est_b, _ = _model_replicates(sub_b, point.seeds_b, point.samples, classes)
    rep_a, _ = _model_replicates(sub_a, boot.seeds_a, boot.samples, classes)
    rep_b, _ = _model_replicates(sub_b, boot.seeds_b, boot.samples, classes)
    rows = []
    for metric in est_a:
        diff = rep_a[metric] - rep_b[metric]
        rows.append({"metric": metric, "estimator": names[metric], "n_samples": n,
                     "mean_a": float(est_a[metric][0]), "mean_b": float(est_b[metric][0]),
                     "difference": float(est_a[metric][0] - est_b[metric][0]), "replicates": diff})
    return rows


def paired_bootstrap(table: pd.DataFrame, *, set_name: str, model_a: str, model_b: str, n_boot: int = 2000,
                     seed: int = 0, confidence: float = 0.95, conditions: Sequence[str] = CONDITIONS,
                     classes: Sequence[str] = CLASSES, claim_a_better: bool = True) -> pd.DataFrame:
    """A − B on one test set: point estimate and percentile CI for every metric and subset.

    One row per (subset, metric); metrics ``tm``, ``mae``, ``iou`` (joint), ``iou_<class>`` and
    ``iou_class_mean``. With ``claim_a_better`` (the paper says A beats B, as A1 over A0) each
    row gets the direction that claim implies and its :func:`verdict`; without it (A1 vs W-Net,
    claimed "comparable") both stay empty. Seeded: the same arguments give the same table.
    """
    if not 0 < confidence < 1:
        raise ValueError(f"paired_bootstrap: confidence must be in (0, 1), got {confidence}")
    if n_boot < 1:
        raise ValueError(f"paired_bootstrap: n_boot must be ≥ 1, got {n_boot}")
    runs_a, seeds_a = _runs(table, set_name, model_a)
    runs_b, seeds_b = _runs(table, set_name, model_b)
    _check_paired(runs_a, seeds_a, runs_b, seeds_b, model_a, model_b)
    classes = [c for c in classes if all(f"iou_{c}" in r or f"inter_{c}" in r for r in (runs_a[0], runs_b[0]))]
    tail = 100 * (1 - confidence) / 2
    rows = []
    for position, (cond, value, mask) in enumerate(_subsets(runs_a[0], conditions)):
        rng = np.random.default_rng(np.random.SeedSequence([seed, position]))
        draws_fn = lambda k_a, k_b, n, rng=rng: draw(k_a, k_b, n, n_boot=n_boot, rng=rng)  # noqa: E731
        for row in _subset_rows(runs_a, runs_b, mask, draws_fn, classes):
            rep = row.pop("replicates")
            rep = rep[~np.isnan(rep)]
            low, high = (np.percentile(rep, [tail, 100 - tail]) if rep.size else (np.nan, np.nan))
            direction = better_direction(row["metric"]) if claim_a_better else ""
            decided = claim_a_better and np.isfinite(low) and np.isfinite(high)
            rows.append({"set": set_name, "model_a": model_a, "model_b": model_b, "condition": cond, "value": value,
                         **row, "ci_low": float(low), "ci_high": float(high),
                         "boot_sd": float(rep.std(ddof=1)) if rep.size > 1 else np.nan,
                         "valid_replicates": int(rep.size), "seeds_a": len(seeds_a), "seeds_b": len(seeds_b),
                         "n_boot": n_boot, "boot_seed": seed, "confidence": confidence, "direction": direction,
                         "verdict": verdict(low, high, direction) if decided else ""})
    return pd.DataFrame(rows)


def compare_pairs(table: pd.DataFrame, pairs: Sequence[tuple[str, str]] = (("A1", "A0"), ("A1", "W-Net")),
                  *, sets: Sequence[str] | None = None, claims_a_better: Sequence[bool] = (True, False),
                  **kwargs) -> pd.DataFrame:
    """:func:`paired_bootstrap` for each pair and set whose models are both in ``table``."""
    sets = sorted(table["set"].astype(str).unique()) if sets is None else list(sets)
    frames = []
    for (model_a, model_b), claim in zip(pairs, claims_a_better):
        for set_name in sets:
            have = set(table.loc[table["set"].astype(str) == set_name, "model"])
            if {model_a, model_b} <= have:
                frames.append(paired_bootstrap(table, set_name=set_name, model_a=model_a, model_b=model_b,
                                               claim_a_better=claim, **kwargs))
    if not frames:
        raise KeyError(f"compare_pairs: none of the pairs {list(pairs)} is in the table for sets {sets}")
    return pd.concat(frames, ignore_index=True)


GAP_KEYS = ("set", "model_a", "model_b", "condition", "value", "metric")


def seed_level_tests(table: pd.DataFrame, *, set_name: str, model_a: str, model_b: str,
                     conditions: Sequence[str] = CONDITIONS, classes: Sequence[str] = CLASSES) -> pd.DataFrame:
    """For each (subset, metric) of ``paired_bootstrap``: Welch's 95 % interval of A − B over the
    per-seed values (``per_seed_values``), its two-sided p, and the exact permutation p over the
    seed labels; NaN where a model has one seed (no seed spread to measure)."""
    from rgbdvs.analysis.welch import permutation_p, welch_interval

    runs_a, _ = _runs(table, set_name, model_a)
    rows = []
    for cond, value, mask in _subsets(runs_a[0], conditions):
        per_a, per_b = (per_seed_values(table, set_name=set_name, model=m, mask=mask, classes=classes)
                        for m in (model_a, model_b))
        for metric in per_a.keys() & per_b.keys():
            a, b = per_a[metric][~np.isnan(per_a[metric])], per_b[metric][~np.isnan(per_b[metric])]
            tested = min(a.size, b.size) >= 2
            interval = welch_interval(a, b) if a.size and b.size else {"ci_low": np.nan, "ci_high": np.nan,
                                                                         "df": np.nan, "p": np.nan}
            rows.append({"set": set_name, "model_a": model_a, "model_b": model_b, "condition": cond, "value": value,
                         "metric": metric, "welch_low": interval["ci_low"], "welch_high": interval["ci_high"],
                         "welch_df": interval["df"], "p_welch": interval["p"],
                         "p_perm": permutation_p(a, b) if tested else np.nan})
    return pd.DataFrame(rows)


def exploratory_gaps(table: pd.DataFrame, pairs: Sequence[tuple[str, str]], *, claims_a_better: Sequence[bool],
                     **kwargs) -> pd.DataFrame:
    """``compare_pairs`` with each row's seed-level tests (``seed_level_tests``) and no verdict.

    The subset rows (time of day, ego, weather) are exploratory looks, not the paper's claims
    (``rgbdvs.analysis.claims`` decides those): each belongs to a family, one comparison's one metric on
    one set over all its subsets, and ``p_holm`` is Holm's adjustment of ``p_welch`` within it, so
    that a family's many looks do not read as findings one by one. Whole-set rows carry no family."""
    from rgbdvs.analysis.welch import holm

    gaps = compare_pairs(table, pairs, claims_a_better=claims_a_better, **kwargs)
    tests = pd.concat([seed_level_tests(table, set_name=s, model_a=a, model_b=b,
                                        conditions=kwargs.get("conditions", CONDITIONS),
                                        classes=kwargs.get("classes", CLASSES))
                       for s, a, b in gaps[["set", "model_a", "model_b"]].drop_duplicates().itertuples(index=False)],
                      ignore_index=True)
    out = gaps.drop(columns=["direction", "verdict"]).merge(tests, on=list(GAP_KEYS), how="left", validate="1:1")
    subset = out["condition"] != "all"
    out["family"] = np.where(subset, out["set"].astype(str) + "/" + out["model_a"] + "−" + out["model_b"] + "/"
                             + out["metric"], "")
    out["p_holm"] = np.nan
    for _, rows in out[subset].groupby("family"):
        out.loc[rows.index, "p_holm"] = holm(rows["p_welch"].to_numpy())
    return out


DAY = ("morning", "noon", "evening")


def night_day_contrast(table: pd.DataFrame, *, set_name: str, model_a: str, model_b: str, metric: str = "tm",
                       n_boot: int = 2000, seed: int = 0, confidence: float = 0.95,
                       night: Sequence[str] = ("night",), day: Sequence[str] = DAY) -> dict:
    """(A − B at night) − (A − B by day) on one test set, with ONE percentile CI.

    Night and day gaps come from the same bootstrap replicates (one draw of each model's seeds
    and of the test samples, split by ``time_of_day`` afterwards), so their correlation — a
    seed that is good by day is good at night — cancels from the contrast, as it must.
    Negative contrast with a lower-is-better metric: A's advantage over B is larger at night.
    """
    runs_a, seeds_a = _runs(table, set_name, model_a)
    runs_b, seeds_b = _runs(table, set_name, model_b)
    _check_paired(runs_a, seeds_a, runs_b, seeds_b, model_a, model_b)
    tod = runs_a[0]["time_of_day"].astype(str)
    masks = {"night": tod.isin(night).to_numpy(np.float64), "day": tod.isin(day).to_numpy(np.float64)}
    for name, mask in masks.items():
        if not mask.any():
            raise ValueError(f"night_day_contrast: set {set_name} has no {name} test samples "
                             f"(time_of_day values {sorted(tod.unique())})")
    k_a, k_b, n = len(runs_a), len(runs_b), len(runs_a[0])
    boot = draw(k_a, k_b, n, n_boot=n_boot, rng=np.random.default_rng(np.random.SeedSequence([seed, 7919])))
    point = identity_draws(k_a, k_b, n)

    def gap(draws: Draws, mask: np.ndarray) -> np.ndarray:  # (R,) A − B on the masked samples
        weights = draws.samples * mask[None, :]
        rep_a, _ = _model_replicates(runs_a, draws.seeds_a, weights, ())
        rep_b, _ = _model_replicates(runs_b, draws.seeds_b, weights, ())
        return rep_a[metric] - rep_b[metric]

    contrast = gap(boot, masks["night"]) - gap(boot, masks["day"])
    contrast = contrast[~np.isnan(contrast)]  # replicates that drew no night (or day) sample
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(contrast, [tail, 100 - tail])
    night_gap, day_gap = float(gap(point, masks["night"])[0]), float(gap(point, masks["day"])[0])
    return {"set": set_name, "model_a": model_a, "model_b": model_b, "metric": metric,
            "night_gap": night_gap, "day_gap": day_gap, "contrast": night_gap - day_gap,
            "ci_low": float(low), "ci_high": float(high), "valid_replicates": int(contrast.size),
            "n_night": int(masks["night"].sum()), "n_day": int(masks["day"].sum()),
            "seeds_a": k_a, "seeds_b": k_b, "n_boot": n_boot, "confidence": confidence}


def write_csv(frame: pd.DataFrame, path: str | Path) -> Path:
    """Write a comparison table (float columns at full precision); return the path."""
    from rgbdvs.fileio import write_text

    return write_text(Path(path), frame.to_csv(index=False))  # atomic, as every result file


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m rgbdvs.analysis.stats <eval dir> [out.csv] [--n-boot N] [--seed S]``: print the TM rows."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m rgbdvs.analysis.stats", description=main.__doc__)
    parser.add_argument("eval_dir")
    parser.add_argument("out", nargs="?")
    parser.add_argument("--n-boot", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    result = compare_pairs(load_per_sample(args.eval_dir), n_boot=args.n_boot, seed=args.seed)
    if args.out:
        write_csv(result, args.out)
    keep = result["metric"].isin(["tm", "iou", "iou_class_mean"]) | (result["condition"] == "all")
    columns = ["set", "model_a", "model_b", "condition", "value", "metric", "n_samples", "seeds_a", "seeds_b",
               "difference", "ci_low", "ci_high", "verdict"]
    with pd.option_context("display.width", 200, "display.max_rows", 500):
        print(result.loc[keep, columns].round(4).to_string(index=False))


if __name__ == "__main__":
    main()

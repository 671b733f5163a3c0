"""The paper's claims (SPEC), each checked against one scale's results.

`decide_claims(results)` gives each comparative claim a verdict from a 95 % CI of the
hierarchical paired bootstrap (rgbdvs.stats): "held" where the CI excludes 0 on the paper's
side, "refuted" where it excludes 0 on the other side, "undecided" otherwise; "A1 and W-Net
are comparable" is an equivalence claim and is judged against the margin ±COMPARABLE_TM
instead of 0 (held: the CI lies inside it; refuted: outside it; undecided: across a bound).
With ≥ 2 seeds per model the A1-versus-A0 claims must also pass Welch's t interval over the
per-seed test values (rgbdvs.welch), which corrects the bootstrap's narrowness at few seeds:
a verdict other than "undecided" needs both intervals to agree; with one seed of a model they
stay "undecided" (their CI holds no seed level). Where a scale trains the class-mean Dice arms,
the thin-object claims are also decided between A1-classmean and A0-classmean, the two models
that segment thin classes at all. The speed claims keep their point verdicts. Scales whose runs
stopped before converging are labelled from their logs (training_basis: medium is the
"under-trained baseline").

`check_claims(results)` (the descriptive first version, kept for notebook 05) turns what `reproduce` wrote (Table 1 rows, per-class IoU, the
breakdown by condition) into one row per claim: the paper's evidence, ours, and a verdict.
A verdict is "held" or "did not hold" from the numbers alone; where seeds give a spread, a
gap smaller than that spread is called "held, within seed spread" so that a one-seed
ordering is never sold as a finding.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from rgbdvs import stats
from rgbdvs.welch import seeds_to_resolve, welch_half_width, welch_interval
from rgbdvs.runs import Results
from rgbdvs.splits import SETS, dataset_label
from rgbdvs.tables import most_timing_machine

# The paper's largest A1-vs-W-Net TM gap (test B: 0.220 vs 0.186); "comparable" means no larger.
COMPARABLE_TM = 0.035
THIN_CLASSES = ("pole", "vehicle")
# Below this IoU a model does not segment a class at all, and comparing two such models says nothing.
MIN_CLASS_IOU = 0.01
DAY = stats.DAY  # the times of day that count as "by day"


def _verdict(held: bool, gap: float, spread: float | None) -> str:
    if not held:
        return "did not hold"
    if spread is not None and spread > 0 and abs(gap) < spread:
        return "held, within seed spread"
    return "held"


def _row(table: pd.DataFrame, dataset: str, model: str) -> pd.Series:
    rows = table[(table["dataset"] == dataset) & (table["model"] == model)]
    if rows.empty:
        raise KeyError(f"Table 1 has no row for {dataset} / {model}")
    return rows.iloc[0]


def _per_seed(results: Results, set_name: str, model: str, kind: str) -> list[pd.DataFrame]:
    return list(results.eval_tables(kind, set_name=set_name, model=model).values())


def night_gap(results: Results, set_name: str) -> dict[str, float]:
    """A0 TM − A1 TM at night and by day (means over seeds); positive = A1 better."""
    out = {}
    for label, values in (("night", ("night",)), ("day", DAY)):
        tm = {}
        for model in ("A0", "A1"):
            frames = _per_seed(results, set_name, model, "per_sample")
            tm[model] = sum(f.loc[f["time_of_day"].isin(values), "tm"].mean() for f in frames) / len(frames)
        out[label] = float(tm["A0"] - tm["A1"])
    return out


def class_iou(results: Results, set_name: str, model: str) -> pd.Series:
    """Pooled per-class test IoU, mean over seeds."""
    frames = _per_seed(results, set_name, model, "per_class")
    return pd.concat([f.set_index("class")["iou_pooled"] for f in frames], axis=1).mean(axis=1)


def check_claims(results: Results) -> pd.DataFrame:
    """One row per claim of the paper: claim, paper, ours, verdict."""
    table = results.table1
    rows = []
    for set_name in SETS:
        dataset = dataset_label(set_name)
        a0, a1, wnet = (_row(table, dataset, m) for m in ("A0", "A1", "W-Net"))
        paper = table[table["dataset"] == dataset].set_index("model")["paper_tm"]
        spread = max(float(a0["tm_seed_std"] or 0), float(a1["tm_seed_std"] or 0)) if a1["n_seeds"] > 1 else None
        gap = float(a0["tm"] - a1["tm"])
        rows.append(dict(
            claim=f"A1 has a lower TM than A0 ({dataset})",
            paper=f"A0 {paper['A0']:.3f}, A1 {paper['A1']:.3f}",
            ours=f"A0 {a0['tm']:.3f}, A1 {a1['tm']:.3f} (gap {gap:+.3f}"
                 + (f", seed sd ≤ {spread:.3f})" if spread is not None else ", one seed)"),
            verdict=_verdict(gap > 0, gap, spread)))

        gaps = night_gap(results, set_name)
        rows.append(dict(
            claim=f"A1's advantage over A0 is larger at night ({dataset})",
            paper="qualitative (Fig. 4, night sample of test B)",
            ours=f"A0 − A1 TM: night {gaps['night']:+.3f}, day {gaps['day']:+.3f}",
            verdict="held" if gaps["night"] > max(gaps["day"], 0) else "did not hold"))

        iou0, iou1 = class_iou(results, set_name, "A0"), class_iou(results, set_name, "A1")
        better = [c for c in THIN_CLASSES if iou1[c] > iou0[c]]
        untestable = all(max(iou0[c], iou1[c]) < MIN_CLASS_IOU for c in THIN_CLASSES)
        rows.append(dict(
            claim=f"A1 segments poles and vehicles better than A0 ({dataset})",
            paper="qualitative (Fig. 4)",
            ours=", ".join(f"{c} IoU A0 {iou0[c]:.3f} / A1 {iou1[c]:.3f}" for c in THIN_CLASSES),
            verdict="not testable: neither model segments these classes" if untestable else
                    "held" if len(better) == len(THIN_CLASSES) else
                    ("partly held" if better else "did not hold")))

        rows.append(dict(
            claim=f"A0 is faster than A1 ({dataset})",
            paper="100 vs 83 FPS (A), 104 vs 84 (B)",
            ours=f"A0 {a0['fps']:.1f}, A1 {a1['fps']:.1f} FPS",
            verdict="held" if a0["fps"] > a1["fps"] else "did not hold"))
        rows.append(dict(
            claim=f"one A1 is faster than four W-Nets ({dataset})",
            paper="83 vs 58 FPS (A), 84 vs 57 (B)",
            ours=f"A1 {a1['fps']:.1f}, W-Net {wnet['fps']:.1f} FPS",
            verdict="held" if a1["fps"] > wnet["fps"] else "did not hold"))
        diff = float(a1["tm"] - wnet["tm"])
        rows.append(dict(
            claim=f"A1 and W-Net are comparable in TM ({dataset})",
            paper=f"A1 {paper['A1']:.3f}, W-Net {paper['W-Net']:.3f}",
            ours=f"A1 {a1['tm']:.3f}, W-Net {wnet['tm']:.3f} (|Δ| ≤ {COMPARABLE_TM} counts as comparable)",
            verdict="held" if abs(diff) <= COMPARABLE_TM else "did not hold"))
    return pd.DataFrame(rows)


# --- verdicts from confidence intervals -----------------------------------------------------

LATE_BEST_SHARE = 0.2  # issue 9's rule: a run whose best epoch lies in its last 20 % had not converged


def _best_epochs(runs: list) -> list[tuple[int, int, bool]]:
    """(1-based epoch of the lowest validation TM, epochs, best in the last LATE_BEST_SHARE) of each log."""
    out = []
    for log in runs:
        epoch = int(np.argmin(log["val_tm"].to_numpy())) + 1
        out.append((epoch, len(log), epoch > (1 - LATE_BEST_SHARE) * len(log)))
    return out


def training_basis(logs: dict) -> str:
    """How far a scale's A0/A1 runs trained, from their logs: "converged" only when no run's best
    epoch (lowest validation TM) falls in the last LATE_BEST_SHARE of its epochs."""
    runs = [(tag, log) for tag, log in logs.items() if tag.model in ("A0", "A1") and len(log)]
    if not runs:
        return "no training logs"
    best = _best_epochs([log for _, log in runs])
    late = sum(is_late for _, _, is_late in best)
    at_last = sum(epoch == n for epoch, n, _ in best)
    epochs = sorted({len(log) for _, log in runs})
    span = f"{epochs[0]}" if len(epochs) == 1 else f"{epochs[0]}–{epochs[-1]}"
    label = "converged" if late == 0 else "under-trained baseline"
    return (f"{label} ({span} epochs; best epoch in the last {LATE_BEST_SHARE:.0%} in {late} of {len(runs)} runs, "
            f"the last one in {at_last})")


def wnet_basis(logs: dict, set_name: str) -> str:
    """The same test for the set's W-Net runs, which ``training_basis`` leaves out (W-Net is capped
    at some scales): "" without a W-Net log, else e.g. "W-Net under-trained: best epoch 29 of 30"."""
    runs = [log for tag, log in logs.items() if tag.model == "W-Net" and tag.set == set_name and len(log)]
    if not runs:
        return ""
    best = _best_epochs(runs)
    late = any(is_late for _, _, is_late in best)
    return (f"W-Net {'under-trained' if late else 'converged'}: best epoch "
            + ", ".join(f"{epoch} of {n}" for epoch, n, _ in best))


CI_VERDICTS = stats.VERDICTS


def equivalence_verdict(ci_low: float, ci_high: float, margin: float) -> str:
    """"held" where the CI lies inside (−margin, margin), "refuted" where it lies wholly outside
    it (beyond either bound), "undecided" where it crosses a bound."""
    if margin <= 0:
        raise ValueError(f"equivalence_verdict: margin must be > 0, got {margin}")
    if ci_low > ci_high:
        raise ValueError(f"equivalence_verdict: reversed CI, ci_low={ci_low} > ci_high={ci_high}")
    if -margin < ci_low and ci_high < margin:
        return "held"
    if ci_low > margin or ci_high < -margin:
        return "refuted"
    return "undecided"


def _ci_row(claim: str, set_name: str, quantity: str, estimate: float, low: float, high: float,
            verdict: str, note: str = "", welch: dict | None = None, direction: str = "") -> dict:
    """One claim row; with ``welch`` (per-seed interval) the verdict is the bootstrap's only where
    Welch's interval, when it exists, gives the same one."""
    row = {"claim": f"{claim} ({dataset_label(set_name)})", "set": set_name, "quantity": quantity,
           "estimate": estimate, "ci_low": low, "ci_high": high, "verdict": verdict, "note": note,
           "bootstrap_verdict": verdict, "t_low": np.nan, "t_high": np.nan}
    if welch is not None and np.isfinite(welch["ci_low"]):
        t_verdict = stats.verdict(welch["ci_low"], welch["ci_high"], direction)
        row.update(t_low=welch["ci_low"], t_high=welch["ci_high"],
                   verdict=verdict if t_verdict == verdict else "undecided")
    elif welch is not None and min(welch["k_a"], welch["k_b"]) < 2:
        # one training run of a model: its CI holds no seed-to-seed spread, so it cannot decide
        row.update(verdict="undecided", note=f"{note}; one seed of a model: no seed level, undecided")
    return row


def _seed_values(table: pd.DataFrame, set_name: str, model: str, value) -> list[float]:
    """``value(run)`` for each training seed's per-sample table of ``model`` on ``set_name``."""
    runs, _ = stats._runs(table, set_name, model)
    return [float(value(run)) for run in runs]


def _class_iou_of(run: pd.DataFrame, cls: str) -> float:
    """A run's IoU of one class, by the bootstrap's estimator (stats._class_parts: ratio of
    summed counts, else the mean where present); NaN where the class never occurs."""
    num, den, _ = stats._class_parts([run], cls)
    return float(num.sum() / den.sum()) if den.sum() > 0 else np.nan


def _welch(table: pd.DataFrame, set_name: str, value, model_a: str = "A1", model_b: str = "A0") -> dict:
    return welch_interval(_seed_values(table, set_name, model_a, value), _seed_values(table, set_name, model_b, value))


def _night_minus_day(run: pd.DataFrame) -> float:
    tod = run["time_of_day"].astype(str)
    return run.loc[tod == "night", "tm"].mean() - run.loc[tod.isin(DAY), "tm"].mean()


def _signed(x: float) -> str:
    """A signed number to 4 decimals with a true minus sign, as the report prints it."""
    return f"{x:+.4f}".replace("-", "−")


def _night_row(table: pd.DataFrame, set_name: str, n_boot: int, seed: int) -> dict:
    claim, quantity = "A1's advantage over A0 is larger at night", "(TM A1 − A0 at night) − (by day)"
    tod = set(table.loc[table["set"].astype(str) == set_name, "time_of_day"].astype(str))
    if "night" not in tod or not tod & set(DAY):  # e.g. a handful of test samples: no contrast to draw
        return _ci_row(claim, set_name, quantity, np.nan, np.nan, np.nan, "undecided",
                       f"no night or no day test samples (times of day {sorted(tod)})")
    night = stats.night_day_contrast(table, set_name=set_name, model_a="A1", model_b="A0", n_boot=n_boot, seed=seed)
    return _ci_row(claim, set_name, quantity, night["contrast"], night["ci_low"], night["ci_high"],
                   stats.verdict(night["ci_low"], night["ci_high"], "negative"),
                   f"night gap {_signed(night['night_gap'])} ({night['n_night']} samples), "
                   f"day gap {_signed(night['day_gap'])} ({night['n_day']})",
                   _welch(table, set_name, _night_minus_day), "negative")


def _a1_a0_rows(table: pd.DataFrame, set_name: str, n_boot: int, seed: int) -> list[dict]:
    comparison = stats.paired_bootstrap(table, set_name=set_name, model_a="A1", model_b="A0", n_boot=n_boot,
                                        seed=seed, conditions=())
    by_metric = comparison.set_index("metric")
    tm = by_metric.loc["tm"]
    rows = [_ci_row("A1 has a lower TM than A0", set_name, "TM A1 − A0", tm["difference"], tm["ci_low"],
                    tm["ci_high"], tm["verdict"], f"{tm['seeds_a']} / {tm['seeds_b']} seeds, {tm['n_samples']} samples",
                    _welch(table, set_name, lambda run: run["tm"].mean()), "negative")]
    rows.append(_night_row(table, set_name, n_boot, seed))
    return rows + _thin_class_rows(table, set_name, by_metric, "A1", "A0")


def _thin_class_rows(table: pd.DataFrame, set_name: str, by_metric: pd.DataFrame, model_a: str, model_b: str,
                     *, trained: str = "") -> list[dict]:
    """"``model_a`` segments <class>es better than ``model_b``" for each of THIN_CLASSES, from
    ``by_metric`` (their paired bootstrap, indexed by metric); ``trained`` says how both trained."""
    rows = []
    for cls in THIN_CLASSES:
        row = by_metric.loc[f"iou_{cls}"]
        untested = max(row["mean_a"], row["mean_b"]) < MIN_CLASS_IOU
        rows.append(_ci_row(f"A1 segments {cls}s better than A0{trained}", set_name, f"IoU {cls} {model_a} − {model_b}",
                            row["difference"], row["ci_low"], row["ci_high"], row["verdict"],
                            f"IoU {model_b} {row['mean_b']:.3f}, {model_a} {row['mean_a']:.3f}"
                            + ("; neither model segments this class" if untested else ""),
                            _welch(table, set_name, lambda run, cls=cls: _class_iou_of(run, cls), model_a, model_b),
                            "positive"))
    return rows


def _classmean_rows(table: pd.DataFrame, set_name: str, n_boot: int, seed: int) -> list[dict]:
    """The paper's Fig. 4 thin-object claim on the class-mean Dice arms: with the paper's joint
    Dice neither A0 nor A1 segments thin classes here, so the claim can only show between two
    models that do (issue 9)."""
    arms = ("A1-classmean", "A0-classmean")
    comparison = stats.paired_bootstrap(table, set_name=set_name, model_a=arms[0], model_b=arms[1],
                                        n_boot=n_boot, seed=seed, conditions=())
    return _thin_class_rows(table, set_name, comparison.set_index("metric"), *arms,
                            trained=", both with the class-mean Dice")


def _a1_wnet_rows(table: pd.DataFrame, set_name: str, n_boot: int, seed: int) -> list[dict]:
    comparison = stats.paired_bootstrap(table, set_name=set_name, model_a="A1", model_b="W-Net", n_boot=n_boot,
                                        seed=seed, conditions=(), claim_a_better=False)
    tm = comparison.set_index("metric").loc["tm"]
    return [_ci_row("A1 and W-Net are comparable in TM", set_name, "TM A1 − W-Net", tm["difference"], tm["ci_low"],
                    tm["ci_high"], equivalence_verdict(tm["ci_low"], tm["ci_high"], COMPARABLE_TM),
                    f"equivalence margin ±{COMPARABLE_TM}; {tm['seeds_a']} / {tm['seeds_b']} seeds")]


# The model pairs the comparative claims compare, each with the function that writes its rows.
CLAIM_PAIRS = {("A1", "A0"): _a1_a0_rows, ("A1", "W-Net"): _a1_wnet_rows,
               ("A1-classmean", "A0-classmean"): _classmean_rows}


def has_comparative_claims(models) -> bool:
    """Whether ``claim_rows`` has a claim to decide for runs of these models (one pair of CLAIM_PAIRS)."""
    return any(set(pair) <= set(models) for pair in CLAIM_PAIRS)


def claim_rows(table: pd.DataFrame, *, n_boot: int = 2000, seed: int = 0) -> pd.DataFrame:
    """The comparative claims on a per-sample table (``stats.load_per_sample``): one row per
    claim and set with the estimate, its 95 % CI and the CI's verdict. Claims whose models
    are missing from the table are left out."""
    rows = []
    for set_name in sorted(table["set"].astype(str).unique()):
        have = set(table.loc[table["set"].astype(str) == set_name, "model"])
        for pair, rows_of in CLAIM_PAIRS.items():
            if set(pair) <= have:
                rows += rows_of(table, set_name, n_boot, seed)
    if not rows:
        pairs = ", ".join(" with ".join(pair) for pair in CLAIM_PAIRS)
        raise KeyError(f"claim_rows: the table has none of the model pairs {pairs}; "
                       f"models {sorted(set(table['model']))}")
    return pd.DataFrame(rows)


def paper_tm_gaps() -> dict[str, float]:
    """The paper's A1 − A0 test TM per set, from its Table 1 (set A −0.008, set B −0.007)."""
    from rgbdvs.tables import paper_table1

    tm = paper_table1().set_index(["dataset", "model"])["tm"]
    return {name: round(float(tm[(dataset_label(name), "A1")] - tm[(dataset_label(name), "A0")]), 3) for name in SETS}


def seed_plan(table: pd.DataFrame, *, planned_seeds: int = 5, paper_gaps: dict[str, float] | None = None) -> pd.DataFrame:
    """How many seeds Welch's check needs, for each set's A1-vs-A0 TM gap and night contrast.

    From the per-seed values the claims use (``_welch``): each model's seed-to-seed SD, Welch's
    half-width with the seeds there are and with ``planned_seeds`` per model, and the seeds per
    model at which an interval centred on the paper's gap (TM only; ``paper_tm_gaps``) or on the
    measured estimate would exclude zero (``welch.seeds_to_resolve``). A planning figure: it takes
    SDs measured on two or three seeds for the true ones."""
    paper_gaps = paper_tm_gaps() if paper_gaps is None else paper_gaps
    quantities = (("TM A1 − A0", lambda run: run["tm"].mean(), True),
                  ("(TM A1 − A0 at night) − (by day)", _night_minus_day, False))
    rows = []
    for set_name in sorted(table["set"].astype(str).unique()):
        for quantity, value, has_paper in quantities:
            a1, a0 = _seed_values(table, set_name, "A1", value), _seed_values(table, set_name, "A0", value)
            if min(len(a1), len(a0)) < 2:
                continue
            now = welch_interval(a1, a0)
            sd_a1, sd_a0 = float(np.std(a1, ddof=1)), float(np.std(a0, ddof=1))
            paper = paper_gaps.get(set_name, np.nan) if has_paper else np.nan
            rows.append({"set": set_name, "quantity": quantity, "estimate": now["difference"],
                         "seeds_a1": len(a1), "seeds_a0": len(a0), "sd_a1": sd_a1, "sd_a0": sd_a0,
                         "half_width_now": (now["ci_high"] - now["ci_low"]) / 2,
                         "half_width_planned": welch_half_width(sd_a1, sd_a0, planned_seeds),
                         "planned_seeds": planned_seeds, "paper_gap": paper,
                         "seeds_for_paper_gap": seeds_to_resolve(sd_a1, sd_a0, paper) if np.isfinite(paper) else None,
                         "seeds_for_estimate": seeds_to_resolve(sd_a1, sd_a0, now["difference"])})
    frame = pd.DataFrame(rows)
    for column in ("seeds_for_paper_gap", "seeds_for_estimate"):  # None: beyond welch.seeds_to_resolve's cap
        if column in frame:
            frame[column] = frame[column].astype("Int64")
    return frame


SPEED_CLAIMS = (("A0", "A1", "A0 is faster than A1"), ("A1", "W-Net", "one A1 is faster than four W-Nets"))


def _speed_rows(fps: pd.DataFrame) -> list[dict]:
    """The speed claims (point verdicts on FPS), for the sets whose rows exist. ``fps`` has a row per
    run (test_results.csv) or per model (table1.csv): dataset, model, fps and, where known,
    fps_device (in tables from before a row's cell kept to one machine, "a; b" for a row of
    runs timed on several). FPS timed on different
    machines do not compare, so a claim is decided on one machine that timed runs of both models
    (of those, the one that timed the most), from the mean FPS of the runs timed there."""
    rows = []
    for set_name in SETS:
        dataset = dataset_label(set_name)
        here = fps[fps["dataset"] == dataset]
        devices = here["fps_device"].astype(str) if "fps_device" in here else pd.Series("", index=here.index)
        for fast, slow, claim in SPEED_CLAIMS:
            of = {m: here["model"] == m for m in (fast, slow)}
            if not (of[fast].any() and of[slow].any()):
                continue
            mean = {m: float(here.loc[of[m], "fps"].mean()) for m in (fast, slow)}
            timed_on = {m: sorted(set(devices[of[m]])) for m in (fast, slow)}
            shared = [d for d in timed_on[fast] if d in timed_on[slow] and ";" not in d]
            note = f"{fast} {mean[fast]:.1f}, {slow} {mean[slow]:.1f} FPS"
            if not shared:
                verdict = "not comparable: measured on different machines"
                note += f" ({fast} on {'; '.join(timed_on[fast])}; {slow} on {'; '.join(timed_on[slow])})"
            else:
                device = most_timing_machine(devices[(of[fast] | of[slow]) & devices.isin(shared)].value_counts())
                on = {m: of[m] & (devices == device) for m in (fast, slow)}
                mean_on = {m: float(here.loc[on[m], "fps"].mean()) for m in (fast, slow)}
                verdict = "held" if mean_on[fast] > mean_on[slow] else "did not hold"
                if any(on[m].sum() < of[m].sum() for m in (fast, slow)):  # some runs were timed elsewhere
                    note = (f"{fast} {mean_on[fast]:.1f}, {slow} {mean_on[slow]:.1f} FPS on {device} "
                            f"({fast} {on[fast].sum()} of {of[fast].sum()} runs, {slow} {on[slow].sum()} of "
                            f"{of[slow].sum()}: the rest were timed on other machines)")
            rows.append({"claim": f"{claim} ({dataset})", "set": set_name, "quantity": "FPS", "estimate": np.nan,
                         "ci_low": np.nan, "ci_high": np.nan, "verdict": verdict, "note": note})
    return rows


def claims_table(table: pd.DataFrame, *, fps: pd.DataFrame | None, logs: dict,
                 n_boot: int = 2000, seed: int = 0) -> pd.DataFrame:
    """Every claim on a per-sample table (``claim_rows``), the speed claims from ``fps`` (if given:
    test_results.csv's rows, one per run, or Table 1's) and, first, the ``basis`` column: from the
    runs' ``logs``, whether they had converged."""
    frame = claim_rows(table, n_boot=n_boot, seed=seed)
    for set_name in SETS:  # an A1-vs-W-Net verdict says how far W-Net trained
        wnet = frame["quantity"].str.contains("W-Net") & (frame["set"] == set_name)
        if wnet.any() and (basis := wnet_basis(logs, set_name)):
            frame.loc[wnet, "note"] = frame.loc[wnet, "note"] + f"; {basis}"
    if fps is not None:
        frame = pd.concat([frame, pd.DataFrame(_speed_rows(fps))], ignore_index=True)
    frame.insert(0, "basis", training_basis(logs))
    return frame


def claims_markdown(frame: pd.DataFrame) -> str:
    """``claims_table``'s rows as a Markdown table (estimates and CIs to 4 decimals), its basis above."""
    lines = [f"Training basis: {frame['basis'].iloc[0]}.", "",
             "| claim | quantity | estimate [95 % CI] | verdict | note |", "| --- | --- | --- | --- | --- |"]
    for row in frame.itertuples():
        value = "—" if not np.isfinite(row.estimate) else (
            f"{_signed(row.estimate)} [{_signed(row.ci_low)}, {_signed(row.ci_high)}]")
        lines.append(f"| {row.claim} | {row.quantity} | {value} | {row.verdict} | {row.note} |")
    return "\n".join(lines) + "\n"


def decide_claims(results: Results, *, n_boot: int = 2000, seed: int = 0,
                  eval_dir: str | Path | None = None) -> pd.DataFrame:
    """Every claim of the paper on one scale's results, comparative ones decided by CIs.

    Reads the per-sample tables under ``eval_dir`` (default ``results.path / "eval"``); the
    ``basis`` column says, from the logs, whether the runs had converged (training_basis).
    """
    table = stats.load_per_sample(Path(eval_dir) if eval_dir is not None else Path(results.path) / "eval")
    fps = results.test_results if results.test_results is not None else results.table1
    return claims_table(table, fps=fps, logs=results.logs, n_boot=n_boot, seed=seed)

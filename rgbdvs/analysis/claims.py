"""The paper's claims (SPEC), each checked against one scale's results.

`claims_table` decides every comparative claim from the per-seed test values (one training
run = one observation; ``rgbdvs.analysis.welch`` says why the seeds are the unit), by one set of rules:

* the headline interval is Welch's 95 % t interval of A − B over the seeds, with the exact
  permutation p over the seed labels beside it; the hierarchical bootstrap (``rgbdvs.analysis.stats``),
  too narrow at few seeds, stays as a secondary column;
* **held** / **refuted**: Welch's interval excludes 0 on the paper's side / the other side;
* **smaller than claimed**: the one-sided 95 % upper bound of the claimed advantage lies below
  the paper's own effect (Table 1's gap; a claim the paper makes only in words counts any
  positive advantage, so the bound must lie below 0);
* **equivalent**: TOST at 5 % puts A − B within the margin declared for its unit
  (``EQUIVALENCE_MARGINS``, fixed here before any result is read);
* **undecided** otherwise, with the power at the seeds run and the seeds per model for 80 %
  power at the paper's effect, from the measured seed spread (``welch.welch_power``);
* before any of these: a baseline that does not fit its own training set (training TM at its
  best epoch more than ``FIT_TOLERANCE`` above the compared model's) gives "not tested:
  baseline does not fit"; a class neither model segments gives "not tested"; a model with one
  seed gives "undecided (one seed)" (no seed spread to measure).

Every row prints its bound ("A1's advantage < 0.0074 TM, 95 %"). "A1 and W-Net are
comparable" is itself an equivalence claim: held where TOST puts the gap within ±COMPARABLE_TM,
refuted where Welch's interval lies wholly outside it. The speed claims keep point verdicts on
FPS measured on one machine. The ``basis`` line says how every run's training ended (early
stop or the epoch cap), counted per model group (``training_ledger``, ``basis_line``).

`check_claims(results)` (descriptive, used by notebook 05) turns a scale's results (Table 1 rows, per-class IoU, the
breakdown by condition) into one row per claim: the paper's evidence, ours, and a verdict.
A verdict is "held" or "did not hold" from the numbers alone; where seeds give a spread, a
gap smaller than that spread is called "held, within seed spread" so that a one-seed
ordering is never sold as a finding.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
import pandas as pd

from rgbdvs.analysis import stats, thin_objects
from rgbdvs.constants import CLASSMEAN_ARMS, WNET_SGD_ARM, WNET_ZEROHEAD_ARM
from rgbdvs.analysis.welch import (permutation_p, pooled_welch, seeds_for_power, t_cdf, tost_margin, upper_bound,
                          welch_half_width, welch_interval, welch_power)
from rgbdvs.runs import Results, RunTag
from rgbdvs.splits import SETS, dataset_label
from rgbdvs.analysis.tables import most_timing_machine, one_machine_fps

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


# --- verdicts over seeds ----------------------------------------------------------------------

CONFIDENCE = 0.95  # Welch's interval; its one-sided bounds and TOST at 1 − CONFIDENCE per side
POWER = 0.8  # the power the seed counts are sized for
# Declared before any result is read: a difference inside these counts as "equivalent". TM: the
# paper's own "comparable" (COMPARABLE_TM). Class IoUs and the night contrast have none.
EQUIVALENCE_MARGINS = {"TM": COMPARABLE_TM}
# A baseline whose training TM at its best epoch exceeds the compared model's by more than this has
# not fitted its own training set: beating it says nothing about the architecture.
FIT_TOLERANCE = 0.05
NOT_TESTED = "not tested"
VERDICTS = ("held", "refuted", "smaller than claimed",
            *(f"equivalent (±{margin} {unit})" for unit, margin in EQUIVALENCE_MARGINS.items()),
            "undecided", "undecided (one seed)")
CI_VERDICTS = VERDICTS  # "not tested: <why>" besides these (``is_verdict``)


def is_verdict(text: str) -> bool:
    """Whether ``text`` is one of the comparative claims' verdicts (VERDICTS, "not tested: <why>", or a
    pre-registered comparison's interim look, ``thin_objects.interim``)."""
    return text in VERDICTS or text.startswith(f"{NOT_TESTED}: ") or thin_objects.is_interim(text)


@dataclass(frozen=True)
class Claim:
    """One comparative claim of ``model_a`` over ``model_b`` on one quantity."""

    text: str  # "A1 has a lower TM than A0"
    model_a: str
    model_b: str
    quantity: str  # "TM A1 − A0"
    unit: str  # "TM" or "IoU": the key of EQUIVALENCE_MARGINS and the bound's unit
    direction: str  # the sign of A − B the paper claims ("negative", "positive"), or "equivalent"
    advantage: str = "A1's advantage"  # what the bound bounds
    paper_effect: float | None = None  # the paper's advantage (> 0); None where it states none


def _number(x: float) -> str:
    """A number to 4 decimals with a true minus sign and no plus: how a bound prints."""
    return f"{x:.4f}".replace("-", "−")


def seed_verdict(interval: dict, claim: Claim) -> dict:
    """``claim``'s verdict from Welch's result ``interval`` (``welch_interval`` or ``pooled_welch``,
    with an interval), its bound and the bound's text; the rules of the module docstring."""
    low, high = interval["ci_low"], interval["ci_high"]
    margin = EQUIVALENCE_MARGINS.get(claim.unit)
    tost = tost_margin(interval, confidence=CONFIDENCE)
    if claim.direction == "equivalent":
        verdict = ("held" if tost < margin else "refuted" if low > margin or high < -margin else "undecided")
        return {"verdict": verdict, "bound": tost, "p_vs_claim": _tost_p(interval, margin),
                "bound_text": f"|{claim.quantity}| < {_number(tost)} {claim.unit}, 95 % (margin ±{margin})"}
    if claim.direction not in stats.DIRECTIONS:
        raise KeyError(f"seed_verdict: unknown direction {claim.direction!r} of {claim.text!r}")
    sign = -1.0 if claim.direction == "negative" else 1.0
    bound = upper_bound(interval, sign=sign, confidence=CONFIDENCE)
    if high < 0 or low > 0:
        verdict = "held" if sign * (high if high < 0 else low) > 0 else "refuted"
    elif bound < (claim.paper_effect or 0.0):
        verdict = "smaller than claimed"
    elif margin is not None and tost < margin:
        verdict = f"equivalent (±{margin} {claim.unit})"
    else:
        verdict = "undecided"
    return {"verdict": verdict, "bound": bound, "p_vs_claim": _one_sided_p(interval, sign, claim.paper_effect or 0.0),
            "bound_text": f"{claim.advantage} < {_number(bound)} {claim.unit}, 95 %"}


def _one_sided_p(interval: dict, sign: float, effect: float) -> float:
    """The one-sided p of "the advantage sign·(A − B) is at least ``effect``" (small: smaller than claimed)."""
    if interval["se"] == 0:
        return float(sign * interval["difference"] >= effect)
    return t_cdf((sign * interval["difference"] - effect) / interval["se"], interval["df"])


def _tost_p(interval: dict, margin: float) -> float:
    """TOST's p for "|A − B| < margin": the larger of the two one-sided p (small: equivalent)."""
    return max(_one_sided_p(interval, 1.0, -margin), _one_sided_p(interval, -1.0, -margin))


def _power_fields(a: np.ndarray, b: np.ndarray, claim: Claim) -> dict:
    """The power at the seeds run to detect the paper's effect, and the seeds per model for POWER."""
    if not claim.paper_effect:
        return {"power": np.nan, "seeds_for_power": None,
                "power_note": "no power: the paper gives no size for this effect"}
    sd_a, sd_b = float(np.std(a, ddof=1)), float(np.std(b, ddof=1))
    power = welch_power(sd_a, sd_b, a.size, b.size, claim.paper_effect, confidence=CONFIDENCE)
    seeds = seeds_for_power(sd_a, sd_b, claim.paper_effect, power=POWER, confidence=CONFIDENCE)
    need = "more than 100 000" if seeds is None else f"{seeds}"
    return {"power": power, "seeds_for_power": seeds,
            "power_note": f"power {100 * power:.0f} % at {a.size} + {b.size} seeds; {need} seeds per model for "
                          f"{100 * POWER:.0f} % at the paper's {claim.paper_effect:.3f}"}


def decide(claim: Claim, values_a, values_b, *, blocked: str = "") -> dict:
    """One claim's row from the per-seed values of its two models: Welch's estimate and interval,
    p, exact permutation p, verdict and bound (and power where the paper gives an effect). A
    non-empty ``blocked`` (a "not tested: …" reason) is the verdict without any test."""
    a, b = (np.asarray(v, np.float64) for v in (values_a, values_b))
    a, b = a[~np.isnan(a)], b[~np.isnan(b)]
    row = {"claim": claim.text, "quantity": claim.quantity,
           "estimate": float(a.mean() - b.mean()) if a.size and b.size else np.nan, "ci_low": np.nan,
           "ci_high": np.nan, "df": np.nan, "p": np.nan, "p_perm": np.nan, "p_vs_claim": np.nan, "bound": np.nan,
           "bound_text": "—",
           "power": np.nan, "seeds_for_power": None, "seeds_a": int(a.size), "seeds_b": int(b.size)}
    if blocked:
        return {**row, "verdict": blocked, "power_note": ""}
    if min(a.size, b.size) < 2:
        one = ", ".join(m for m, v in ((claim.model_a, a), (claim.model_b, b)) if v.size < 2)
        return {**row, "verdict": "undecided (one seed)", "bound_text": f"no bound: one seed of {one}", "power_note": ""}
    interval = welch_interval(a, b, confidence=CONFIDENCE)
    row.update(ci_low=interval["ci_low"], ci_high=interval["ci_high"], df=interval["df"], p=interval["p"],
               p_perm=permutation_p(a, b), **seed_verdict(interval, claim))
    decided = row["verdict"] in ("held", "refuted")
    return {**row, **(_power_fields(a, b, claim) if not decided else {"power_note": ""})}


def _misfit(train_tm: dict | None, set_name: str, claim: Claim) -> str:
    """"not tested: baseline does not fit (…)" where ``model_b``'s training TM at its best epoch (mean
    over its seeds) exceeds ``model_a``'s by more than FIT_TOLERANCE, else ""."""
    if not train_tm or (set_name, claim.model_a) not in train_tm or (set_name, claim.model_b) not in train_tm:
        return ""
    base, model = train_tm[(set_name, claim.model_b)], train_tm[(set_name, claim.model_a)]
    if base > model + FIT_TOLERANCE:
        return (f"{NOT_TESTED}: baseline does not fit (training TM {base:.3f} against {model:.3f})")
    return ""


@dataclass(frozen=True)
class _Inputs:
    table: pd.DataFrame
    n_boot: int
    seed: int
    train_tm: dict | None  # (set, model) → training TM at the best epoch, mean over seeds


def _values(inputs: _Inputs, set_name: str, model: str, metric: str, mask: np.ndarray | None = None) -> np.ndarray:
    return stats.per_seed_values(inputs.table, set_name=set_name, model=model, mask=mask)[metric]


def _time_mask(inputs: _Inputs, set_name: str, model: str, times: tuple[str, ...]) -> np.ndarray:
    """Which test samples (in ``per_seed_values``' order) were taken at one of ``times``."""
    runs, _ = stats._runs(inputs.table, set_name, model)
    return runs[0]["time_of_day"].astype(str).isin(times).to_numpy()


def _claim_row(inputs: _Inputs, set_name: str, claim: Claim, a, b, *, boot: tuple[float, float] = (np.nan, np.nan),
         note: str = "", blocked: str = "") -> dict:
    """``decide`` with the fit rule first, the set's label and the bootstrap's interval beside it."""
    row = decide(claim, a, b, blocked=_misfit(inputs.train_tm, set_name, claim) or blocked)
    notes = [n for n in (note, _p_note(row, claim), row.pop("power_note")) if n]
    return {**row, "claim": f"{claim.text} ({dataset_label(set_name)})", "set": set_name,
            "boot_low": boot[0], "boot_high": boot[1], "note": "; ".join(notes)}


def _p_note(row: dict, claim: Claim) -> str:
    """The one-sided p against the claim's size (or TOST's p), in words; "" without a test."""
    if not np.isfinite(row.get("p_vs_claim", np.nan)):
        return ""
    if claim.direction == "equivalent":
        return f"TOST p = {row['p_vs_claim']:.3f} at ±{EQUIVALENCE_MARGINS[claim.unit]}"
    against = f"the paper's {claim.paper_effect:.3f}" if claim.paper_effect else "0 (the paper's direction)"
    return f"one-sided p = {row['p_vs_claim']:.3f} (null: the advantage ≥ {against})"


def _bootstrap(inputs: _Inputs, set_name: str, model_a: str, model_b: str) -> pd.DataFrame:
    """The pair's hierarchical bootstrap on the whole test set, indexed by metric (secondary CIs)."""
    return stats.paired_bootstrap(inputs.table, set_name=set_name, model_a=model_a, model_b=model_b,
                                  n_boot=inputs.n_boot, seed=inputs.seed, conditions=()).set_index("metric")


def _tm_claim(set_name: str, paper_gaps: dict[str, float]) -> Claim:
    gap = paper_gaps.get(set_name)
    return Claim("A1 has a lower TM than A0", "A1", "A0", "TM A1 − A0", "TM", "negative",
                 paper_effect=None if gap is None else -gap)


NIGHT_CLAIM = Claim("A1's advantage over A0 is larger at night", "A1", "A0", "(TM A1 − A0 at night) − (by day)",
                    "TM", "negative", advantage="A1's extra advantage at night")


def _night_row(inputs: _Inputs, set_name: str) -> dict:
    table = inputs.table
    tod = set(table.loc[table["set"].astype(str) == set_name, "time_of_day"].astype(str))
    if "night" not in tod or not tod & set(DAY):  # e.g. a handful of test samples: no contrast to draw
        return _claim_row(inputs, set_name, NIGHT_CLAIM, [], [], blocked=f"{NOT_TESTED}: no night or no day test samples "
                                                                   f"(times of day {sorted(tod)})")
    night, day = (_time_mask(inputs, set_name, "A1", t) for t in (("night",), DAY))
    a, b = ([x - y for x, y in zip(_values(inputs, set_name, m, "tm", night), _values(inputs, set_name, m, "tm", day))]
            for m in ("A1", "A0"))
    boot = stats.night_day_contrast(table, set_name=set_name, model_a="A1", model_b="A0", n_boot=inputs.n_boot,
                                    seed=inputs.seed)
    return _claim_row(inputs, set_name, NIGHT_CLAIM, a, b, boot=(boot["ci_low"], boot["ci_high"]),
                note=f"night gap {_signed(boot['night_gap'])} ({boot['n_night']} samples), "
                     f"day gap {_signed(boot['day_gap'])} ({boot['n_day']})")


def _class_rows(inputs: _Inputs, set_name: str, model_a: str, model_b: str, *, trained: str = "",
                classes: tuple[str, ...] = THIN_CLASSES) -> list[dict]:
    """"A1 segments <class>es better than A0" for each class, between ``model_a`` and ``model_b``;
    a class neither model segments (pooled IoU below MIN_CLASS_IOU) is not tested."""
    boot, rows = _bootstrap(inputs, set_name, model_a, model_b), []
    for cls in classes:
        b = boot.loc[f"iou_{cls}"]
        claim = Claim(f"A1 segments {cls}s better than A0{trained}", model_a, model_b, f"IoU {cls} {model_a} − {model_b}",
                      "IoU", "positive", advantage=f"{model_a}'s advantage")
        untested = max(b["mean_a"], b["mean_b"]) < MIN_CLASS_IOU
        rows.append(_claim_row(inputs, set_name, claim, _values(inputs, set_name, model_a, f"iou_{cls}"),
                         _values(inputs, set_name, model_b, f"iou_{cls}"), boot=(b["ci_low"], b["ci_high"]),
                         note=f"IoU {model_b} {b['mean_b']:.3f}, {model_a} {b['mean_a']:.3f}",
                         blocked=f"{NOT_TESTED}: neither model segments {cls}s (IoU < {MIN_CLASS_IOU})" if untested else ""))
    return rows


def _a1_a0_rows(inputs: _Inputs, set_name: str) -> list[dict]:
    tm = _bootstrap(inputs, set_name, "A1", "A0").loc["tm"]
    rows = [_claim_row(inputs, set_name, _tm_claim(set_name, paper_tm_gaps()), _values(inputs, set_name, "A1", "tm"),
                 _values(inputs, set_name, "A0", "tm"), boot=(tm["ci_low"], tm["ci_high"]),
                 note=f"{tm['n_samples']} test samples")]
    return rows + [_night_row(inputs, set_name)] + _class_rows(inputs, set_name, "A1", "A0")


def _classmean_rows(inputs: _Inputs, set_name: str) -> list[dict]:
    """The paper's Fig. 4 thin-object claim on the class-mean Dice arms: with the paper's joint
    Dice neither A0 nor A1 segments thin classes here, so the claim can only show between two
    models that do."""
    return _class_rows(inputs, set_name, "A1-classmean", "A0-classmean", trained=", both with the class-mean Dice")


# The paper's W-Net claim, once per W-Net arm: trained by the W-Net paper's recipe ("W-Net"), by
# A0/A1's (WNET_SGD_ARM), and by A0/A1's with its depth heads starting at zero (WNET_ZEROHEAD_ARM).
# Each is tested only where that arm fits its training set.
WNET_CLAIMS = {
    "W-Net": Claim("A1 and W-Net are comparable in TM", "A1", "W-Net", "TM A1 − W-Net", "TM", "equivalent"),
    WNET_SGD_ARM: Claim("A1 and W-Net (A0/A1's recipe) are comparable in TM", "A1", WNET_SGD_ARM,
                        f"TM A1 − {WNET_SGD_ARM}", "TM", "equivalent"),
    WNET_ZEROHEAD_ARM: Claim("A1 and W-Net (A0/A1's recipe, zero-initialised depth head) are comparable in TM",
                             "A1", WNET_ZEROHEAD_ARM, f"TM A1 − {WNET_ZEROHEAD_ARM}", "TM", "equivalent"),
}


def _a1_wnet_rows(inputs: _Inputs, set_name: str, wnet: str = "W-Net") -> list[dict]:
    tm = stats.paired_bootstrap(inputs.table, set_name=set_name, model_a="A1", model_b=wnet, n_boot=inputs.n_boot,
                                seed=inputs.seed, conditions=(), claim_a_better=False).set_index("metric").loc["tm"]
    return [_claim_row(inputs, set_name, WNET_CLAIMS[wnet], _values(inputs, set_name, "A1", "tm"),
                 _values(inputs, set_name, wnet, "tm"), boot=(tm["ci_low"], tm["ci_high"]),
                 note=f"equivalence margin ±{COMPARABLE_TM}")]


def _pooled_tm_row(inputs: _Inputs, sets: list[str]) -> list[dict]:
    """The TM claim over both sets: the inverse-variance mean of the sets' Welch results (the set a
    fixed effect), judged against the paper's gaps averaged with the same weights."""
    parts, gaps = [], paper_tm_gaps()
    for set_name in sets:
        claim = _tm_claim(set_name, gaps)
        a, b = _values(inputs, set_name, "A1", "tm"), _values(inputs, set_name, "A0", "tm")
        if _misfit(inputs.train_tm, set_name, claim) or min(a.size, b.size) < 2 or claim.paper_effect is None:
            return []
        parts.append((welch_interval(a, b, confidence=CONFIDENCE), claim.paper_effect))
    if len(parts) < 2 or any(p["se"] <= 0 for p, _ in parts):
        return []
    pooled = pooled_welch([p for p, _ in parts], confidence=CONFIDENCE)
    effect = float(np.dot(pooled["share"], [e for _, e in parts]))
    claim = Claim("A1 has a lower TM than A0", "A1", "A0", "TM A1 − A0", "TM", "negative", paper_effect=effect)
    weights = " / ".join(f"{s} {w:.2f}" for s, w in zip(sets, pooled["share"]))
    row = {"claim": "A1 has a lower TM than A0 (both sets)", "set": "+".join(sets), "quantity": claim.quantity,
           "estimate": pooled["difference"], "ci_low": pooled["ci_low"], "ci_high": pooled["ci_high"],
           "df": pooled["df"], "p": pooled["p"], "p_perm": np.nan, "seeds_a": np.nan, "seeds_b": np.nan,
           **seed_verdict(pooled, claim), "power": np.nan, "seeds_for_power": None, "boot_low": np.nan,
           "boot_high": np.nan}
    notes = (f"inverse-variance mean over the sets (weights {weights}); the paper's gaps so weighted: "
             f"A1 better by {effect:.4f}", _p_note(row, claim))
    return [{**row, "note": "; ".join(notes)}]


def _thin_object_rows(inputs: _Inputs, sets: list[str]) -> list[dict]:
    """The pre-registered thin-object endpoints (``rgbdvs.analysis.thin_objects``: both sets pooled with the set
    a fixed effect) under this module's rules: one run of an arm on a set gives "undecided (one
    seed)"; otherwise the verdict is ``thin_objects.analyse``'s (two-sided, a secondary by its
    Holm-adjusted p; with fewer runs than the design's it reads as an interim look)."""
    fused, plain = thin_objects.ARMS
    if not sets or any(_misfit(inputs.train_tm, s, Claim("", fused, plain, "", "IoU", "positive")) for s in sets):
        return []
    rows, endpoints = [], {e.name: e for e in thin_objects.ENDPOINTS}
    for end in thin_objects.analyse(inputs.table[inputs.table["set"].astype(str).isin(sets)]).itertuples():
        spec = endpoints[end.endpoint]
        when = f" at {spec.time_of_day}" if spec.time_of_day else ""
        claim = Claim(f"A1 segments {spec.cls}s better than A0{when}, both with the class-mean Dice", fused, plain,
                      f"IoU {spec.cls}{when} {fused} − {plain}", "IoU", "positive", advantage=f"{fused}'s advantage")
        enough = end.min_seeds >= thin_objects.MIN_SEEDS
        kind = "primary" if end.primary else "secondary" + (f", Holm-adjusted p = {end.p_adjusted:.3f}" if enough else "")
        row = {"claim": f"{claim.text} (both sets, pre-registered {'primary' if end.primary else 'secondary'})",
               "set": "+".join(sets), "quantity": claim.quantity, "estimate": end.estimate, "ci_low": np.nan,
               "ci_high": np.nan, "df": end.df, "p": end.p, "p_perm": np.nan, "p_vs_claim": np.nan, "bound": np.nan,
               "bound_text": "—", "power": np.nan, "seeds_for_power": None, "seeds_a": end.min_seeds,
               "seeds_b": end.min_seeds, "boot_low": np.nan, "boot_high": np.nan}
        note = f"iou ~ set + arm over {end.n_runs} runs ({kind}); fewest runs of an arm on a set: {end.min_seeds}"
        if not enough:
            rows.append({**row, "verdict": "undecided (one seed)", "bound_text": "no bound: one seed of an arm on a set",
                         "note": note})
            continue
        interval = {"difference": end.estimate, "ci_low": end.ci_low, "ci_high": end.ci_high, "se": end.se,
                    "df": end.df}
        # the bound and its wording are this module's; the verdict is the pre-registered two-sided
        # (Holm-adjusted for a secondary) test's, so that a one-sided bound alone cannot decide it
        decided = {**seed_verdict(interval, claim), "verdict": end.verdict}
        rows.append({**row, "ci_low": end.ci_low, "ci_high": end.ci_high, **decided, "note": note})
    return rows


# The model pairs the comparative claims compare, each with the function that writes its rows.
CLAIM_PAIRS = {("A1", "A0"): _a1_a0_rows, **{("A1", wnet): partial(_a1_wnet_rows, wnet=wnet) for wnet in WNET_CLAIMS},
               ("A1-classmean", "A0-classmean"): _classmean_rows}


def has_comparative_claims(models) -> bool:
    """Whether ``claim_rows`` has a claim to decide for runs of these models (one pair of CLAIM_PAIRS)."""
    return any(set(pair) <= set(models) for pair in CLAIM_PAIRS)


def claim_rows(table: pd.DataFrame, *, n_boot: int = 2000, seed: int = 0,
               train_tm: dict | None = None) -> pd.DataFrame:
    """The comparative claims on a per-sample table (``stats.load_per_sample``): one row per claim
    and set (and the TM claim over both sets) with Welch's estimate, interval, p, permutation p,
    verdict, bound, power and the bootstrap's interval. ``train_tm``: (set, model) → training TM at
    the best epoch (``training_ledger``), for the fit rule. Claims whose models are missing are left out."""
    inputs, rows = _Inputs(table, n_boot, seed, train_tm), []
    sets = sorted(table["set"].astype(str).unique())
    for set_name in sets:
        have = set(table.loc[table["set"].astype(str) == set_name, "model"])
        for pair, rows_of in CLAIM_PAIRS.items():
            if set(pair) <= have:
                rows += rows_of(inputs, set_name)
    if not rows:
        pairs = ", ".join(" with ".join(pair) for pair in CLAIM_PAIRS)
        raise KeyError(f"claim_rows: the table has none of the model pairs {pairs}; "
                       f"models {sorted(set(table['model']))}")
    both = [s for s in sets if {"A1", "A0"} <= set(table.loc[table["set"].astype(str) == s, "model"])]
    rows += _pooled_tm_row(inputs, both)
    rows += _thin_object_rows(inputs, [s for s in sets if set(CLASSMEAN_ARMS) <= set(
        table.loc[table["set"].astype(str) == s, "model"])])
    frame = pd.DataFrame(rows)
    frame["seeds_for_power"] = frame["seeds_for_power"].astype("Int64")
    return frame


def paper_tm_gaps() -> dict[str, float]:
    """The paper's A1 − A0 test TM per set, from its Table 1 (set A −0.008, set B −0.007)."""
    from rgbdvs.analysis.tables import paper_table1

    tm = paper_table1().set_index(["dataset", "model"])["tm"]
    return {name: round(float(tm[(dataset_label(name), "A1")] - tm[(dataset_label(name), "A0")]), 3) for name in SETS}


def _night_minus_day(run: pd.DataFrame) -> float:
    tod = run["time_of_day"].astype(str)
    return run.loc[tod == "night", "tm"].mean() - run.loc[tod.isin(DAY), "tm"].mean()


def _seed_values(table: pd.DataFrame, set_name: str, model: str, value) -> list[float]:
    """``value(run)`` for each training seed's per-sample table of ``model`` on ``set_name``."""
    runs, _ = stats._runs(table, set_name, model)
    return [float(value(run)) for run in runs]


def _signed(x: float) -> str:
    """A signed number to 4 decimals with a true minus sign, as the report prints it."""
    return f"{x:+.4f}".replace("-", "−")


def seed_plan(table: pd.DataFrame, *, planned_seeds: int = 5, paper_gaps: dict[str, float] | None = None) -> pd.DataFrame:
    """How many seeds the A1-vs-A0 claims need, for each set's TM gap and night contrast.

    From the per-seed values the claims use: each model's seed-to-seed SD, Welch's half-width
    with the seeds there are and with ``planned_seeds`` per model, and, where the paper gives the
    effect (TM: ``paper_tm_gaps``), the power to detect it now and at ``planned_seeds``, and the
    seeds per model for POWER (``welch.seeds_for_power``). A planning figure: it takes SDs
    measured on a few seeds for the true ones."""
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
            known = bool(np.isfinite(paper) and paper != 0)
            rows.append({"set": set_name, "quantity": quantity, "estimate": now["difference"],
                         "seeds_a1": len(a1), "seeds_a0": len(a0), "sd_a1": sd_a1, "sd_a0": sd_a0,
                         "half_width_now": (now["ci_high"] - now["ci_low"]) / 2,
                         "half_width_planned": welch_half_width(sd_a1, sd_a0, planned_seeds),
                         "planned_seeds": planned_seeds, "paper_gap": paper,
                         "power_now": welch_power(sd_a1, sd_a0, len(a1), len(a0), paper) if known else np.nan,
                         "power_planned": welch_power(sd_a1, sd_a0, planned_seeds, planned_seeds, paper)
                         if known else np.nan,
                         "seeds_for_power": seeds_for_power(sd_a1, sd_a0, paper, power=POWER) if known else None})
    frame = pd.DataFrame(rows)
    if "seeds_for_power" in frame:  # None: no paper effect, or beyond seeds_for_power's cap
        frame["seeds_for_power"] = frame["seeds_for_power"].astype("Int64")
    return frame


# --- how the runs trained -----------------------------------------------------------------------

BASIS_GROUPS = (("A0/A1", ("A0", "A1")), ("W-Net", ("W-Net",)), ("W-Net by A0/A1's recipe", (WNET_SGD_ARM,)),
                ("W-Net by A0/A1's recipe, zero-initialised depth head", (WNET_ZEROHEAD_ARM,)),
                ("class-mean arms", tuple(CLASSMEAN_ARMS)))


def training_ledger(logs: dict, stops: dict) -> pd.DataFrame:
    """One row per run: epochs, best epoch (lowest validation TM), how its training ended ("early
    stop" or "epoch cap", ``train.stop_reason``), its training and validation TM at the best epoch
    and its minutes. ``stops``: run tag → (early-stop patience, epoch cap or None), its config's."""
    from rgbdvs.train import STOP_LABELS, stop_reason

    rows = []
    for tag, log in sorted(logs.items()):
        if not len(log):
            continue
        best = int(np.argmin(log["val_tm"].to_numpy()))
        epochs, patience, cap = len(log), *stops[tag]
        ended = stop_reason(epochs, epochs - (best + 1), patience=patience, max_epochs=cap)
        rows.append({"run": str(tag), "set": tag.set, "model": tag.model, "seed": tag.seed, "epochs": epochs,
                     "best_epoch": best + 1, "stop": STOP_LABELS[ended], "cap": cap, "patience": patience,
                     "train_tm_at_best": float(log["train_tm"].iloc[best]) if "train_tm" in log else np.nan,
                     "val_tm_at_best": float(log["val_tm"].iloc[best]),
                     "minutes": float(log["seconds"].sum() / 60) if "seconds" in log else np.nan})
    return pd.DataFrame(rows, columns=["run", "set", "model", "seed", "epochs", "best_epoch", "stop", "cap", "patience",
                                       "train_tm_at_best", "val_tm_at_best", "minutes"])


def basis_line(ledger: pd.DataFrame) -> str:
    """How the runs' training ended, counted per model group: "A0/A1: 19 of 20 early-stopped,
    1 at the 200-epoch cap; W-Net: 0 of 2 early-stopped, 2 at the 30-epoch cap"."""
    parts = []
    for label, models in BASIS_GROUPS:
        runs = ledger[ledger["model"].isin(models)]
        if runs.empty:
            continue
        text = f"{label}: {(runs['stop'] == 'early stop').sum()} of {len(runs)} early-stopped"
        for cap, capped in runs[runs["stop"] == "epoch cap"].groupby("cap"):
            text += f", {len(capped)} at the {int(cap)}-epoch cap"
        if (unfinished := (runs["stop"] == "unfinished").sum()):
            text += f", {unfinished} unfinished"
        parts.append(text)
    return "; ".join(parts) if parts else "no training logs"


def scale_stops(scale: str, tags) -> dict:
    """Each run's (early-stop patience, epoch cap) by the scale's configuration (``Scale.train_config``):
    for results read without a plan."""
    from rgbdvs.scales import get_scale

    s = get_scale(scale)
    return {t: (c.early_stop_patience, c.max_epochs) for t in tags for c in [s.train_config(t.model, t.seed)]}


def fit_table(ledger: pd.DataFrame) -> dict:
    """(set, model) → training TM at the best epoch, mean over the model's seeds (the fit rule's input)."""
    return {(s, m): float(v) for (s, m), v in ledger.groupby(["set", "model"])["train_tm_at_best"].mean().items()
            if np.isfinite(v)}


# --- speed ------------------------------------------------------------------------------------

SPEED_CLAIMS = (("A0", "A1", "A0 is faster than A1"), ("A1", "W-Net", "one A1 is faster than four W-Nets"))
def _speed_rows(fps: pd.DataFrame) -> list[dict]:
    """The speed claims (point verdicts on FPS), for the sets whose rows exist. ``fps`` has a row per
    run (test_results.csv) or per model (table1.csv): dataset, model, fps and, where known,
    fps_device ("a; b" in a table whose row pools runs timed on several machines). FPS timed on different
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


def claims_table(table: pd.DataFrame, *, fps: pd.DataFrame | None, logs: dict, stops: dict,
                 n_boot: int = 2000, seed: int = 0) -> pd.DataFrame:
    """Every claim on a per-sample table (``claim_rows``, with the fit rule from the runs' ``logs``),
    the speed claims from ``fps`` (if given: one row per run, e.g. ``one_machine_fps``, or Table 1's)
    and, first, the ``basis`` column: how every run's training ended (``basis_line``; ``stops``: run
    tag → (patience, epoch cap))."""
    ledger = training_ledger(logs, stops)
    frame = claim_rows(table, n_boot=n_boot, seed=seed, train_tm=fit_table(ledger))
    if fps is not None:
        speed = pd.DataFrame(_speed_rows(fps))
        devices = sorted(set(fps["fps_device"].astype(str))) if "fps_device" in fps else []
        if len(devices) == 1 and not speed.empty:  # one machine timed them all: say which
            speed["note"] = speed["note"] + f" on {devices[0]}"
        frame = pd.concat([frame, speed], ignore_index=True)
    frame.insert(0, "basis", basis_line(ledger))
    return frame


def _interval(row) -> str:
    return "—" if not np.isfinite(row.estimate) else (
        _signed(row.estimate) if not np.isfinite(row.ci_low) else
        f"{_signed(row.estimate)} [{_signed(row.ci_low)}, {_signed(row.ci_high)}]")


def claims_markdown(frame: pd.DataFrame) -> str:
    """``claims_table``'s rows as a Markdown table (estimates and CIs to 4 decimals), its basis above
    and what each column is below."""
    lines = [f"Training: {frame['basis'].iloc[0]}.", "",
             "| claim | quantity | estimate [95 % CI] | permutation p | verdict | bound | bootstrap 95 % CI | note |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for row in frame.itertuples():
        boot = getattr(row, "boot_low", np.nan)
        boot = "—" if not np.isfinite(boot) else f"[{_signed(row.boot_low)}, {_signed(row.boot_high)}]"
        perm = getattr(row, "p_perm", np.nan)
        perm = "—" if not np.isfinite(perm) else f"{perm:.2f}"
        bound = getattr(row, "bound_text", "—")
        note = row.note if isinstance(row.note, str) else ""
        lines.append(f"| {row.claim} | {row.quantity} | {_interval(row)} | {perm} | {row.verdict} | "
                     f"{bound if isinstance(bound, str) else '—'} | {boot} | {note} |")
    lines += ["", "Estimate and 95 % CI: Welch's t over the per-seed test values (one training run is one "
              "observation); permutation p: exact, two-sided, over every split of the seed labels; bound: "
              "one-sided 95 % (Welch); bootstrap: hierarchical over seeds and test samples (secondary: too "
              "narrow at few seeds). FPS: point verdicts."]
    return "\n".join(lines) + "\n"


def decide_claims(results: Results, *, n_boot: int = 2000, seed: int = 0,
                  eval_dir: str | Path | None = None) -> pd.DataFrame:
    """Every claim of the paper on one scale's results (``claims_table``), read from its files.

    Reads the per-sample tables under ``eval_dir`` (default ``results.path / "eval"``); FPS from
    the scale's one-machine measurement where it has one, else its test results; each run's
    patience and cap from the scale's configuration (``scale_stops``)."""
    table = stats.load_per_sample(Path(eval_dir) if eval_dir is not None else Path(results.path) / "eval")
    fps = one_machine_fps(results.path)
    if fps is None:
        fps = results.test_results if results.test_results is not None else results.table1
    return claims_table(table, fps=fps, logs=results.logs, stops=scale_stops(results.scale, results.logs),
                        n_boot=n_boot, seed=seed)

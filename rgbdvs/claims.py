"""The paper's claims (SPEC), each checked against one scale's results.

`check_claims(results)` turns what `reproduce` wrote (Table 1 rows, per-class IoU, the
breakdown by condition) into one row per claim: the paper's evidence, ours, and a verdict.
A verdict is "held" or "did not hold" from the numbers alone; where seeds give a spread, a
gap smaller than that spread is called "held, within seed spread" so that a one-seed
ordering is never sold as a finding.
"""

from __future__ import annotations

import pandas as pd

from rgbdvs.runs import Results
from rgbdvs.splits import SETS, dataset_label

# The paper's largest A1-vs-W-Net TM gap (test B: 0.220 vs 0.186); "comparable" means no larger.
COMPARABLE_TM = 0.035
THIN_CLASSES = ("pole", "vehicle")
# Below this IoU a model does not segment a class at all, and comparing two such models says nothing.
MIN_CLASS_IOU = 0.01
DAY = ("morning", "noon", "evening")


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

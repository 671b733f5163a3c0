"""The gaps figure: paired model differences with their bootstrap CIs (from rgbdvs.analysis.stats).

One row of panels per (comparison, test set). Left: the TM gap overall and per condition
(time of day, ego moving or still, weather). Right: the IoU gaps on the whole test set —
the paper's joint IoU, the class-mean IoU and each class. A point is the point estimate, its
bar the CI; colour is the verdict where the table has one (``compare_pairs``), black where
it has none (``exploratory_gaps``: the gaps are exploratory, the verdicts are the claims'). Built without pyplot,
as rgbdvs.analysis.figures: the function returns a ``Figure``.

Every point has gid ``gap:<set>/<model_a>-<model_b>/<condition>=<value>/<metric>`` and its
bar ``ci:`` + the same, so tests (and notebooks) can find them.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd
from matplotlib.figure import Figure

from rgbdvs.analysis.figures import save_png

__all__ = ["VERDICT_COLOURS", "gap_figure", "panel_rows"]

VERDICT_COLOURS = {"held": "tab:green", "refuted": "tab:red", "undecided": "tab:gray", "": "black"}
_NEEDED = ("set", "model_a", "model_b", "condition", "value", "metric", "difference", "ci_low", "ci_high")


def panel_rows(table: pd.DataFrame, *, condition_metric: str = "tm") -> tuple[pd.DataFrame, pd.DataFrame]:
    """The rows drawn on the left (``condition_metric`` for every subset) and on the right
    (every IoU metric on the whole test set) of one comparison's panels."""
    left = table[table["metric"] == condition_metric]
    right = table[(table["condition"] == "all") & table["metric"].str.startswith("iou")]
    return left, right


def _label(row) -> str:
    return "all" if row["condition"] == "all" else f"{row['condition']}: {row['value']}"


def _draw(ax, rows: pd.DataFrame, labels: list[str], tag: str) -> None:
    for y, (_, row) in enumerate(rows.iterrows()):
        colour = VERDICT_COLOURS.get(str(row.get("verdict", "") if pd.notna(row.get("verdict", "")) else ""), "black")
        gid = f"{tag}/{row['condition']}={row['value']}/{row['metric']}"
        ax.plot([row["ci_low"], row["ci_high"]], [y, y], "-", color=colour, lw=1.5, gid=f"ci:{gid}")
        ax.plot([row["difference"]], [y], "o", color=colour, ms=4, gid=f"gap:{gid}")
    ax.axvline(0.0, color="black", lw=0.8)
    ax.set_yticks(range(len(labels)))
    ax.set_yticklabels(labels, fontsize=7)
    ax.set_ylim(len(labels) - 0.5, -0.5)  # first row on top
    ax.grid(axis="x", alpha=0.3)
    ax.tick_params(axis="x", labelsize=7)


def gap_figure(table: pd.DataFrame, *, condition_metric: str = "tm", path: str | Path | None = None) -> Figure:
    """Draw every comparison of ``table`` (the output of ``rgbdvs.analysis.stats.compare_pairs``)."""
    missing = [c for c in _NEEDED if c not in table]
    if missing:
        raise ValueError(f"gap_figure: table lacks column(s) {missing}; has {list(table.columns)}")
    groups = list(table.groupby(["model_a", "model_b", "set"], sort=True))
    if not groups:
        raise ValueError("gap_figure: empty table")
    heights = [max(len(panel_rows(g, condition_metric=condition_metric)[0]), 8) for _, g in groups]
    fig = Figure(figsize=(10, 0.22 * sum(heights) + 1.2 * len(groups)))
    axes = fig.subplots(len(groups), 2, squeeze=False, gridspec_kw={"height_ratios": heights})
    for r, ((model_a, model_b, set_name), group) in enumerate(groups):
        left, right = panel_rows(group, condition_metric=condition_metric)
        tag = f"{set_name}/{model_a}-{model_b}"
        _draw(axes[r, 0], left, [_label(row) for _, row in left.iterrows()], tag)
        _draw(axes[r, 1], right, [m.removeprefix("iou_") if m != "iou" else "joint IoU (Eq. 8)"
                                  for m in right["metric"]], tag)
        axes[r, 0].set_title(f"Set {set_name}: {condition_metric.upper()} of {model_a} − {model_b} "
                             "(< 0: first is better)", fontsize=8)
        axes[r, 1].set_title(f"Set {set_name}: IoU of {model_a} − {model_b} (> 0: first is better)", fontsize=8)
    level = f"{100 * table['confidence'].iloc[0]:g} %" if "confidence" in table else "the table's"
    legend = ("green held, red refuted, grey undecided" if "verdict" in table
              else "exploratory: the claims' verdicts use Welch's interval over seeds")
    fig.suptitle(f"Paired gaps with {level} hierarchical-bootstrap CIs; {legend}", fontsize=9)
    fig.tight_layout()
    save_png(fig, path)
    return fig

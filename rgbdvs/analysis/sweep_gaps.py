"""The A1 − A0 gap as a function of how much the RGB camera loses (the sweep beyond the paper).

Input: the long per-sample table of ``rgbdvs.analysis.stats.load_per_sample``, whose rows carry each
test sample's degradation levels as columns (the sweep set's metadata: darkness, read noise,
DVS model, ...) and an RGB signal-to-noise measure. :func:`sweep_gaps` cuts the samples into
cells — one per combination of the ``groups`` columns (e.g. DVS model × ego moving/still) and
bin of the ``x`` column — and in each cell computes the paired difference with the
hierarchical bootstrap of ``rgbdvs.analysis.stats.paired_bootstrap`` (seeds of each model resampled,
then the cell's test samples, shared by every run). :func:`sweep_figure` draws the gaps
against ``x``, one line per group.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.ticker import NullLocator

from rgbdvs.analysis import stats

__all__ = ["SWEEP_METRICS", "bin_samples", "finish_panel", "plot_with_cis", "save_figure", "sweep_figure",
           "sweep_gaps"]

SWEEP_METRICS = ("tm", "iou_pole", "iou_vehicle", "iou_pedestrian")
_SAMPLE = stats.SAMPLE_KEY


def _samples(table: pd.DataFrame, set_name: str, columns: Sequence[str]) -> pd.DataFrame:
    """One row per test sample of ``set_name``: its key and the sample-level ``columns``."""
    rows = table[table["set"].astype(str) == str(set_name)]
    if rows.empty:
        raise KeyError(f"sweep_gaps: no rows for set {set_name!r}; sets {sorted(table['set'].astype(str).unique())}")
    missing = [c for c in columns if c not in rows]
    if missing:
        raise KeyError(f"sweep_gaps: the table has no column(s) {missing}; columns {list(rows.columns)}")
    samples = rows.drop_duplicates(_SAMPLE)[[_SAMPLE, *columns]].sort_values(_SAMPLE).reset_index(drop=True)
    return samples


def bin_samples(values: pd.Series, bins: int | Sequence[float] | None) -> tuple[pd.Series, pd.Series]:
    """Each sample's bin label and the bin's median ``x``: ``None`` = every distinct value its own
    bin (discrete levels), an int = that many quantile bins, a sequence = the bin edges."""
    values = pd.to_numeric(values, errors="raise").astype(np.float64)
    if bins is None:
        labels = values.map(lambda v: f"{v:g}")
    else:
        edges = (np.unique(np.quantile(values, np.linspace(0, 1, int(bins) + 1))) if np.isscalar(bins)
                 else np.asarray(bins, dtype=np.float64))
        if len(edges) < 2 or np.any(np.diff(edges) <= 0):
            raise ValueError(f"bin_samples: bin edges must be ≥ 2 increasing values, got {edges}")
        index = np.clip(np.searchsorted(edges, values, side="right") - 1, 0, len(edges) - 2)
        labels = pd.Series([f"[{edges[i]:.3g}, {edges[i + 1]:.3g}]" for i in index], index=values.index)
    middle = values.groupby(labels).transform("median")
    return labels, middle


def sweep_gaps(table: pd.DataFrame, *, set_name: str, x: str, groups: Sequence[str] = (),
               bins: int | Sequence[float] | None = 4, model_a: str = "A1", model_b: str = "A0",
               metrics: Sequence[str] = SWEEP_METRICS, n_boot: int = 1000, seed: int = 0,
               min_samples: int = 10) -> pd.DataFrame:
    """A − B in every (group values, x bin) cell with ≥ ``min_samples`` test samples: one row per
    cell and metric with the difference, its CI, the cell's sample count and median ``x``.
    Verdicts as in ``stats.verdict`` (the paper's direction: A1 better). Seeded."""
    samples = _samples(table, set_name, [x, *groups])
    samples["x_bin"], samples["x_mid"] = bin_samples(samples[x], bins)
    keys = [*groups, "x_bin"]
    rows = []
    for position, (values, cell) in enumerate(samples.groupby(keys, sort=True)):
        if len(cell) < min_samples:
            continue
        chosen = table[table[_SAMPLE].isin(cell[_SAMPLE])]
        gaps = stats.paired_bootstrap(chosen, set_name=set_name, model_a=model_a, model_b=model_b, n_boot=n_boot,
                                      seed=seed + position, conditions=())
        gaps = gaps[gaps["metric"].isin(metrics)]
        labels = dict(zip(keys, values if isinstance(values, tuple) else (values,)))
        for _, gap in gaps.iterrows():
            rows.append({**labels, "x": x, "x_mid": float(cell["x_mid"].iloc[0]), "n_samples": len(cell),
                         **gap[["set", "model_a", "model_b", "metric", "difference", "ci_low", "ci_high",
                                "seeds_a", "seeds_b", "direction", "verdict"]].to_dict()})
    if not rows:
        raise ValueError(f"sweep_gaps: no cell of {keys} has ≥ {min_samples} samples ({len(samples)} samples in all)")
    return pd.DataFrame(rows).sort_values([*groups, "metric", "x_mid"], kind="stable").reset_index(drop=True)


_LINESTYLES = ("-", "--", ":", "-.")
TITLE_LINE = 56  # characters of an 8-pt title that fit one line over a 3.6-inch panel beside another such title


def plot_with_cis(ax, where: Sequence[float], values: Sequence[float], cis: pd.DataFrame, *, colour: str,
                  point_gids: Sequence[str], style: str = "-", label: str | None = None,
                  gid: str | None = None) -> None:
    """``values`` at ``where``, joined, each with its CI (``cis``' ci_low, ci_high) as a vertical bar;
    the line of every gap and ablation figure of the sweep."""
    ax.plot(where, values, style, marker="o", ms=3, color=colour, label=label, gid=gid)
    for x_at, low, high, point_gid in zip(where, cis["ci_low"], cis["ci_high"], point_gids, strict=True):
        ax.plot([x_at] * 2, [low, high], "-", color=colour, lw=1, alpha=0.6, gid=point_gid)


def sweep_figure(gaps: pd.DataFrame, *, groups: Sequence[str] = (), x_label: str | None = None,
                 path: str | Path | None = None) -> Figure:
    """One panel per metric: the gap against the bins' median ``x``, a line per group (colour by
    the first group column, line style by the second), CIs as bars. Points have gid
    ``sweep:<metric>/<group values>/<x_mid>``."""
    present = list(dict.fromkeys(gaps["metric"]))
    metrics = [m for m in SWEEP_METRICS if m in present] + [m for m in present if m not in SWEEP_METRICS]
    figure = Figure(figsize=(3.6 * len(metrics), 3.2), layout="constrained")
    axes = figure.subplots(1, len(metrics), squeeze=False)[0]
    colour_of = {v: f"C{i}" for i, v in enumerate(sorted(gaps[groups[0]].astype(str).unique()))} if groups else {}
    style_of = ({v: _LINESTYLES[i % 4] for i, v in enumerate(sorted(gaps[groups[1]].astype(str).unique()))}
                if len(groups) > 1 else {})
    for ax, metric in zip(axes, metrics):
        rows = gaps[gaps["metric"] == metric]
        for values, line in (rows.groupby(list(groups), sort=True) if groups else [((), rows)]):
            values = values if isinstance(values, tuple) else (values,)
            name = "/".join(map(str, values)) or "all"
            colour = colour_of.get(str(values[0]), "C0") if groups else "C0"
            style = style_of.get(str(values[1]), "-") if len(groups) > 1 else "-"
            line = line.sort_values("x_mid")
            plot_with_cis(ax, line["x_mid"], line["difference"], line, colour=colour, style=style, label=name,
                          gid=f"sweep-line:{metric}/{name}",
                          point_gids=[f"sweep:{metric}/{name}/{x:g}" for x in line["x_mid"]])
        if (rows["x_mid"] > 0).all() and rows["x_mid"].max() > 5 * rows["x_mid"].min():
            ax.set_xscale("log")  # contrast-to-noise spans an order of magnitude
            ax.xaxis.set_minor_locator(NullLocator())
        ticks = sorted(rows["x_mid"].unique())
        ax.set_xticks(ticks, [f"{t:.3g}" for t in ticks])
        model_a, model_b = rows["model_a"].iloc[0], rows["model_b"].iloc[0]
        sign = "<" if stats.better_direction(metric) == "negative" else ">"
        title, better = f"{metric}: {model_a} − {model_b}", f"({sign} 0: {model_a} better)"
        finish_panel(ax, f"{title} {better}" if len(title) + 1 + len(better) <= TITLE_LINE else f"{title}\n{better}")
        ax.set_xlabel(x_label or str(gaps["x"].iloc[0]), fontsize=8)
    axes[0].legend(fontsize=6, title="/".join(groups) or None, title_fontsize=6)
    return save_figure(figure, path)


def finish_panel(ax, title: str) -> None:
    """The zero line, title, small ticks and grid of every gap and ablation panel of the sweep."""
    ax.axhline(0.0, color="black", lw=0.8)
    ax.set_title(title, fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)


def save_figure(figure: Figure, path: str | Path | None) -> Figure:
    """``figure`` as a PNG at ``path`` (None: no file), and the figure back. rgbdvs.analysis.figures, which
    pulls in torch, is imported only when a file is asked for."""
    if path is not None:
        from rgbdvs.analysis.figures import save_png

        save_png(figure, path)
    return figure

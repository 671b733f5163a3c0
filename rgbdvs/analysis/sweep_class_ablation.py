"""Do the events carry the thin classes as the night darkens? The class-mean arm's DVS ablation on
the sweep set, per class.

The paper's A0 and A1 segment no poles, pedestrians or vehicles here (REPORT.md §7), so the
sweep's per-class gaps say nothing about the thin objects. The class-mean Dice arm
(``A1-classmean``) does segment them. Each of its runs is scored on the sweep scenes intact, with
its DVS zeroed and with a matched donor's DVS (``ablation.donor_key``), and the pooled IoU of
each class (ratio of summed counts) is compared in each condition: by day, and at night at each
light level; for every DVS model together and for each. The CI is ``ablation.dvs_changes``'
paired bootstrap over the condition's scenes, for one run's weights: it says nothing about
another training of the arm.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from rgbdvs.analysis.ablation import AblationResult, ablated_runs, dvs_changes
from rgbdvs.analysis.sweep_gaps import plot_with_cis, save_figure

__all__ = ["ARM_ABLATIONS", "SHOWN_CLASSES", "class_ablation_figure", "class_ablation_table", "sweep_conditions"]

ARM_ABLATIONS = ("zero", "swap_matched")
SHOWN_CLASSES = ("pole", "pedestrian", "vehicle")  # the figure's columns (claims.THIN_CLASSES: the claim's)
ALL_DVS = "all"
_SEP = " | "  # dvs_model | condition, in dvs_changes' subset name


def _light_label(level: float) -> str:
    return "1" if np.isclose(level, 1.0) else f"1/{1 / level:.0f}"


def sweep_conditions(per_sample: pd.DataFrame) -> dict[str, np.ndarray]:
    """Row masks "<DVS model> | <condition>": by day, and at night at each light level present
    (brightest first); for all DVS models together (ALL_DVS) and for each one."""
    night = per_sample["time_of_day"].astype(str).to_numpy() == "night"
    light = per_sample["night_light"].to_numpy(np.float64)
    conditions = {"day": ~night}
    for level in sorted(np.unique(light[night]), reverse=True):
        conditions[f"night, light {_light_label(level)}"] = night & np.isclose(light, level)
    dvs = per_sample["dvs_model"].astype(str).to_numpy()
    masks = {}
    for model in (ALL_DVS, *sorted(set(dvs))):
        of_model = np.ones(len(dvs), bool) if model == ALL_DVS else dvs == model
        masks.update({f"{model}{_SEP}{name}": of_model & mask for name, mask in conditions.items()})
    return masks


def class_ablation_table(results: Mapping[int, AblationResult], *, set_name: str, model: str) -> pd.DataFrame:
    """Every run's change (ablated − intact) of TM, MAE, joint IoU and each class's pooled IoU in
    each ``sweep_conditions`` cell, with its CI over the cell's scenes; one row per (run seed, mode,
    DVS model, condition, metric)."""
    if not results:
        raise ValueError(f"class_ablation_table: no {model} run's ablation for set {set_name!r}")
    frames = []
    for run_seed, mode, intact, ablated in ablated_runs(results):
        frames.append(dvs_changes(intact, ablated, mode=mode, seed=run_seed,
                                  subsets=sweep_conditions(intact)).assign(run_seed=run_seed))
    table = pd.concat(frames, ignore_index=True)
    parts = table.pop("subset").str.split(_SEP, n=1, expand=True, regex=False)
    table.insert(1, "dvs_model", parts[0])
    table.insert(2, "condition", parts[1])
    table.insert(0, "model", model)
    table.insert(0, "set", set_name)
    return table


def class_ablation_figure(table: pd.DataFrame, *, dvs_models: tuple[str, ...] = (ALL_DVS, "carla"),
                          path: str | Path | None = None) -> Figure:
    """A panel per (DVS model, shown class): the IoU change against the condition, a line per
    ablation, CIs as bars (the first run seed), and minus the intact IoU dashed (the floor).
    Points have gid ``class-ablation:<dvs>/<class>/<mode>/<condition>``."""
    rows = table[table["run_seed"] == table["run_seed"].min()]
    dvs_models = tuple(m for m in dvs_models if m in set(rows["dvs_model"]))
    conditions = list(dict.fromkeys(rows["condition"]))
    figure = Figure(figsize=(3.4 * len(SHOWN_CLASSES), 2.8 * len(dvs_models)), layout="constrained")
    axes = figure.subplots(len(dvs_models), len(SHOWN_CLASSES), squeeze=False)
    for r, dvs in enumerate(dvs_models):
        for c, cls in enumerate(SHOWN_CLASSES):
            ax = axes[r][c]
            cells = rows[(rows["dvs_model"] == dvs) & (rows["metric"] == f"iou_{cls}")]
            for k, (mode, line) in enumerate(cells.groupby("mode", sort=False)):
                line = line.set_index("condition").reindex(conditions)
                x = np.arange(len(conditions)) + 0.08 * (k - 0.5)
                plot_with_cis(ax, x, line["change"], line, colour=f"C{k}", label=mode,
                              gid=f"class-ablation-line:{dvs}/{cls}/{mode}",
                              point_gids=[f"class-ablation:{dvs}/{cls}/{mode}/{c}" for c in conditions])
            intact = cells.drop_duplicates("condition").set_index("condition").reindex(conditions)["intact"]
            # the floor: a change this low means all of the class's IoU went with the events
            ax.plot(range(len(conditions)), -intact.to_numpy(), "--", color="grey", lw=0.8, label="− intact IoU",
                    gid=f"class-ablation-floor:{dvs}/{cls}")
            ax.set_xticks(range(len(conditions)),
                          [f"{name}\n(IoU {iou:.2f})" for name, iou in zip(conditions, intact)], fontsize=6)
            ax.axhline(0.0, color="black", lw=0.8)
            ax.set_title(f"{cls} IoU, ablated − intact ({dvs} DVS)", fontsize=8)
            ax.tick_params(axis="y", labelsize=7)
            ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=6, title=str(rows["model"].iloc[0]), title_fontsize=6)
    return save_figure(figure, path)

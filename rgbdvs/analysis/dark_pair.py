"""Does training on darker nights change what fusing DVS is worth? The pair of a dark scale set
against the pair trained on today's nights, scene by scene on their shared sweep test set.

A dark scale (``rgbdvs.scales``: ``converged_night3``, ``converged_night10``) trains A0 and A1 on
set A with darker nights; its sweep test set is that of the scale it is set against (its
``Scale.baseline``), so every sweep scene has four scores: A0 and A1 trained on today's nights
("today") and on the darker ones ("dark"). Per scene and metric:

    gap_today = A1_today − A0_today      the A1 − A0 gap of the pair trained on today's nights
    gap_dark  = A1_dark − A0_dark        of the pair trained on darker ones
    gap_shift = gap_dark − gap_today     what dark training did to the gap
    A0_shift  = A0_dark − A0_today       what it did to each model
    A1_shift  = A1_dark − A1_today

The metrics are per-sample means (TM, MAE, joint IoU), so a cell's mean of a per-scene quantity is
that quantity of the cell's means. :func:`scene_table` puts the four scores of each scene side by
side (a model's seeds averaged) and refuses two tables of different scenes; :func:`shifts` gives
every quantity per cell (group values × bin of ``x``) with a percentile bootstrap CI over the
cell's scenes, one draw shared by all quantities. The CIs cover the scenes only: with one training
seed per model and scale they do not cover another seed's training.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from rgbdvs.analysis.stats import SAMPLE_KEY, better_direction
from rgbdvs.analysis.sweep_gaps import bin_samples, finish_panel, plot_with_cis, save_figure

__all__ = ["METRICS", "MODELS", "QUANTITIES", "SCENE_COLUMNS", "by_condition", "by_read_noise", "dark_pair_figure",
           "read_noise_figure", "scene_table", "shifts"]

METRICS = ("tm", "mae", "iou")  # per-sample means: the mean of a per-scene difference is the difference of means
MODELS = ("A0", "A1")
QUANTITIES = ("gap_today", "gap_dark", "gap_shift", "A0_shift", "A1_shift")
# What makes two rows the same scene (where both tables have the column): its file, conditions and levels
SCENE_COLUMNS = ("file_id", "town", "weather", "time_of_day", "ego_speed", "dvs_model", "night_light", "read_noise",
                 "lamp_occlusion", "force_night", "boundary_cnr", "mean_luma")
_SUFFIXES = ("today", "dark")


def _model_scores(table: pd.DataFrame, model: str, set_name: str, what: str) -> tuple[pd.DataFrame, list[int]]:
    """One row per scene of ``model`` on ``set_name``: its metrics averaged over the model's seeds."""
    rows = table[(table["set"].astype(str) == str(set_name)) & (table["model"] == model)]
    if rows.empty:
        have = sorted(set(zip(table["set"].astype(str), table["model"])))
        raise KeyError(f"dark_pair: the {what} table has no rows of set {set_name!r}, model {model!r}; have {have}")
    seeds = sorted(int(s) for s in rows["run_seed"].unique())
    counts = rows.groupby(SAMPLE_KEY).size()
    if (counts != len(seeds)).any():
        raise ValueError(f"dark_pair: in the {what} table not every {model} seed of {seeds} has scored the same "
                         f"scenes ({int((counts != len(seeds)).sum())} scenes lack a seed or appear twice)")
    return rows.groupby(SAMPLE_KEY, sort=True)[list(METRICS)].mean(), seeds


def _same_scenes(dark: pd.DataFrame, today: pd.DataFrame) -> None:
    """Raise unless ``dark`` and ``today`` (one row per scene, indexed by sample) hold the same scenes."""
    if not dark.index.equals(today.index):
        only = sorted(set(dark.index) ^ set(today.index))
        raise ValueError(f"dark_pair: the two tables score different scenes ({len(dark)} and {len(today)}, "
                         f"{len(only)} in one only, e.g. {SAMPLE_KEY} {only[:5]}); both must be the same sweep set")
    for column in (c for c in SCENE_COLUMNS if c in dark and c in today):
        a, b = dark[column], today[column]
        if pd.api.types.is_numeric_dtype(a) and pd.api.types.is_numeric_dtype(b):
            # measures of the rendered frames (boundary CNR, mean luma) differ by float32 rounding between
            # machines: up to 1e-5 relative measured on the converged sweep set; the levels are exact
            same = np.isclose(a.to_numpy(np.float64), b.to_numpy(np.float64), rtol=1e-4, atol=1e-9, equal_nan=True)
        else:
            same = (a.astype(str) == b.astype(str)).to_numpy()
        if not same.all():
            first = dark.index[~same][0]
            raise ValueError(f"dark_pair: scene {SAMPLE_KEY} {first} differs in {column!r} between the two tables "
                             f"({a.loc[first]!r} dark, {b.loc[first]!r} today); both must be the same sweep set")


def scene_table(dark: pd.DataFrame, today: pd.DataFrame, *, set_name: str) -> pd.DataFrame:
    """One row per scene: its conditions and ``<metric>_<model>_<today|dark>`` for A0 and A1.

    ``dark`` and ``today``: ``stats.load_per_sample`` tables of the dark scale's and its baseline's
    runs on the same sweep set. The seeds of each model are averaged (and listed in ``attrs``)."""
    frames, seeds = {}, {}
    for suffix, table in zip(_SUFFIXES, (today, dark)):
        for model in MODELS:
            scores, seeds[f"{model}_{suffix}"] = _model_scores(table, model, set_name, suffix)
            frames[f"{model}_{suffix}"] = scores
    scene_rows = {suffix: table[(table["set"].astype(str) == str(set_name)) & (table["model"] == MODELS[0])]
                  .drop_duplicates(SAMPLE_KEY).set_index(SAMPLE_KEY).sort_index()
                  for suffix, table in zip(_SUFFIXES, (today, dark))}
    _same_scenes(scene_rows["dark"], scene_rows["today"])
    for name, scores in frames.items():
        if not scores.index.equals(scene_rows["dark"].index):
            raise ValueError(f"dark_pair: {name} scored {len(scores)} scenes, not the {len(scene_rows['dark'])} of A0")
    conditions = [c for c in ("time_of_day", "weather", "ego", "dvs_model", "night_light", "read_noise",
                              "lamp_occlusion", "boundary_cnr") if c in scene_rows["dark"]]
    out = scene_rows["dark"][conditions].copy()
    for name, scores in frames.items():
        for metric in METRICS:
            out[f"{metric}_{name}"] = scores[metric].to_numpy(np.float64)
    out.attrs["seeds"] = seeds
    return out.reset_index()


def _per_scene(scenes: pd.DataFrame, metric: str) -> dict[str, np.ndarray]:
    """Every quantity of QUANTITIES per scene, for one metric."""
    value = {f"{m}_{s}": scenes[f"{metric}_{m}_{s}"].to_numpy(np.float64) for m in MODELS for s in _SUFFIXES}
    gap_today, gap_dark = value["A1_today"] - value["A0_today"], value["A1_dark"] - value["A0_dark"]
    return {"gap_today": gap_today, "gap_dark": gap_dark, "gap_shift": gap_dark - gap_today,
            "A0_shift": value["A0_dark"] - value["A0_today"], "A1_shift": value["A1_dark"] - value["A1_today"]}


def shifts(scenes: pd.DataFrame, *, x: str | None = None, groups: Sequence[str] = (),
           bins: int | Sequence[float] | None = None, metrics: Sequence[str] = METRICS, n_boot: int = 2000,
           seed: int = 0, confidence: float = 0.95, min_samples: int = 10) -> pd.DataFrame:
    """Each quantity of QUANTITIES in every (group values, ``x`` bin) cell of ``scenes`` (a
    :func:`scene_table`) with ≥ ``min_samples`` scenes: its mean, percentile CI over the cell's
    scenes, and whether the CI excludes 0. ``x=None``: one cell per group. ``bins`` as in
    ``sweep_gaps.bin_samples`` (None: each distinct value its own bin). Seeded."""
    if not 0 < confidence < 1:
        raise ValueError(f"dark_pair.shifts: confidence must be in (0, 1), got {confidence}")
    missing = [c for c in (*groups, *([x] if x else [])) if c not in scenes]
    if missing:
        raise KeyError(f"dark_pair.shifts: the scene table has no column(s) {missing}; columns {list(scenes.columns)}")
    cells = scenes.copy()
    if x is None:
        cells["x_bin"], cells["x_mid"] = "all", np.nan
    else:
        cells["x_bin"], cells["x_mid"] = bin_samples(cells[x], bins)
    keys, tail, rows = [*groups, "x_bin"], 100 * (1 - confidence) / 2, []
    for position, (values, cell) in enumerate(cells.groupby(keys, sort=True)):
        n = len(cell)
        if n < min_samples:
            continue
        rng = np.random.default_rng(np.random.SeedSequence([seed, position]))
        weights = rng.multinomial(n, np.full(n, 1.0 / n), size=n_boot).astype(np.float64) / n  # (R, n)
        labels = dict(zip(keys, values if isinstance(values, tuple) else (values,)))
        for metric in metrics:
            for quantity, per_scene in _per_scene(cell, metric).items():
                low, high = np.percentile(weights @ per_scene, [tail, 100 - tail])
                rows.append({**labels, "x": x or "", "x_mid": float(cell["x_mid"].iloc[0]), "n_samples": n,
                             "metric": metric, "quantity": quantity, "estimate": float(per_scene.mean()),
                             "ci_low": float(low), "ci_high": float(high), "excludes_zero": bool(low > 0 or high < 0),
                             "better": better_direction(metric)})
    if not rows:
        raise ValueError(f"dark_pair.shifts: no cell of {keys} has ≥ {min_samples} scenes ({len(scenes)} scenes in all)")
    return pd.DataFrame(rows).sort_values([*groups, "metric", "quantity", "x_mid"], kind="stable").reset_index(drop=True)


def by_read_noise(night: pd.DataFrame, *, min_samples: int = 10, **options) -> pd.DataFrame:
    """:func:`shifts` of the night scenes by the RGB camera's ``read_noise``: all night lights
    pooled (``night_light`` "all") and per light level (labelled ``f"{light:.4g}"``) where each of
    that light's noise levels has ≥ ``min_samples`` scenes. The pooled night-light cells mix noise
    levels a model may not have been trained on. ``options``: as :func:`shifts`."""
    parts = [shifts(night, x="read_noise", min_samples=min_samples, **options).assign(night_light="all")]
    counts = night.groupby(["night_light", "read_noise"]).size()
    full = [light for light, n in counts.groupby(level="night_light") if (n >= min_samples).all()]
    if full:
        per_light = shifts(night[night["night_light"].isin(full)], x="read_noise", groups=("night_light",),
                           min_samples=min_samples, **options)
        parts.append(per_light.assign(night_light=[f"{light:.4g}" for light in per_light["night_light"]]))
    table = pd.concat(parts, ignore_index=True)
    return table[["night_light", *table.columns.drop("night_light")]]


def _light_label(value: float) -> str:
    return "1" if np.isclose(value, 1.0) else f"1/{round(1 / value):d}" if value > 0 else f"{value:g}"


def by_condition(by_time: pd.DataFrame, by_light: pd.DataFrame, *, metric: str = "tm") -> pd.DataFrame:
    """The rows of ``metric`` by day, then at each night light level from the brightest, with a
    ``condition`` label ("day", "night 1", "night 1/3", …). ``by_time``: :func:`shifts` by
    ``time_of_day`` with a pooled "day"; ``by_light``: at night by ``night_light``, pooled over the
    DVS models."""
    day = by_time[(by_time["time_of_day"].astype(str) == "day") & (by_time["metric"] == metric)].assign(condition="day")
    night = by_light[by_light["metric"] == metric].sort_values("x_mid", ascending=False)
    night = night.assign(condition=[f"night {_light_label(v)}" for v in night["x_mid"]])
    return pd.concat([day, night], ignore_index=True)


def _gap_lines(dark_label: str) -> tuple[tuple[str, str, str, str], ...]:
    """(quantity, label, colour, style) of the two pairs' A1 − A0 gaps, alike in every figure."""
    return ("gap_today", "trained on today's nights", "C0", "--"), ("gap_dark", f"trained {dark_label}", "C1", "-")


def dark_pair_figure(by_time: pd.DataFrame, by_light: pd.DataFrame, *, metric: str = "tm", dark_label: str = "dark",
                     path: str | Path | None = None) -> Figure:
    """Three panels of ``metric`` by day and at each night light level (:func:`by_condition`): the
    A1 − A0 gap of both pairs, the shift of the gap, and each model's shift, with CIs. Points
    have gid ``dark_pair:<quantity>/<condition>``."""
    rows = by_condition(by_time, by_light, metric=metric)
    order = list(dict.fromkeys(rows["condition"]))
    position = {c: i for i, c in enumerate(order)}
    figure = Figure(figsize=(11, 3.2), layout="constrained")
    axes = figure.subplots(1, 3)
    panels = (_gap_lines(dark_label),
              (("gap_shift", f"gap {dark_label} − gap today", "C2", "-"),),
              (("A0_shift", f"A0: {dark_label} − today", "C3", "-"), ("A1_shift", f"A1: {dark_label} − today", "C4", "-")))
    sign = "<" if better_direction(metric) == "negative" else ">"
    titles = (f"{metric}: A1 − A0 ({sign} 0: A1 better)",
              f"{metric}: shift of the A1 − A0 gap ({sign} 0: {dark_label} moves it to A1)",
              f"{metric}: each model's shift ({sign} 0: {dark_label} better)")
    for ax, lines, title in zip(axes, panels, titles):
        for offset, (quantity, label, colour, style) in zip(np.linspace(-0.08, 0.08, len(lines)), lines):
            line = rows[rows["quantity"] == quantity]
            where = np.array([position[c] for c in line["condition"]], dtype=np.float64) + offset
            plot_with_cis(ax, where, line["estimate"], line, colour=colour, style=style, label=label,
                          gid=f"dark_pair-line:{quantity}",
                          point_gids=[f"dark_pair:{quantity}/{c}" for c in line["condition"]])
        ax.set_xticks(range(len(order)), order)
        finish_panel(ax, title)
        ax.legend(fontsize=6)
    return save_figure(figure, path)


def read_noise_figure(by_noise: pd.DataFrame, *, metric: str = "tm", dark_label: str = "dark",
                      path: str | Path | None = None) -> Figure:
    """The A1 − A0 gap of both pairs against the RGB read noise, one panel per ``night_light``
    group of ``by_noise`` (:func:`shifts` of night scenes by ``read_noise``, with a
    ``night_light`` column: "all" first, then each level from the brightest), with CIs. Points
    have gid ``dark_pair_noise:<quantity>/<night_light>/<read noise>``."""
    rows = by_noise[(by_noise["metric"] == metric) & by_noise["quantity"].isin(("gap_today", "gap_dark"))]
    if rows.empty:
        raise ValueError(f"dark_pair.read_noise_figure: no gap rows of metric {metric!r}; "
                         f"metrics {sorted(by_noise['metric'].unique())}")
    lights = list(dict.fromkeys(rows["night_light"].astype(str)))
    lights = [v for v in lights if v == "all"] + sorted((v for v in lights if v != "all"), key=float, reverse=True)
    figure = Figure(figsize=(3.0 * len(lights), 3.0), layout="constrained")
    axes = np.atleast_1d(figure.subplots(1, len(lights), sharey=True))
    sign = "<" if better_direction(metric) == "negative" else ">"
    for ax, light in zip(axes, lights):
        cell = rows[rows["night_light"].astype(str) == light]
        for offset, (quantity, label, colour, style) in zip((-0.04, 0.04), _gap_lines(dark_label)):
            line = cell[cell["quantity"] == quantity].sort_values("x_mid")
            where = np.log2(line["x_mid"].to_numpy(np.float64)) + offset
            plot_with_cis(ax, where, line["estimate"], line, colour=colour, style=style, label=label,
                          point_gids=[f"dark_pair_noise:{quantity}/{light}/{x:g}" for x in line["x_mid"]])
        levels = sorted(cell["x_mid"].unique())
        ax.set_xticks(np.log2(levels), [f"{v:g}" for v in levels])
        finish_panel(ax, "night, all lights" if light == "all" else f"night light {_light_label(float(light))}")
        ax.set_xlabel("RGB read noise (e⁻)", fontsize=7)
    axes[0].set_ylabel(f"{metric}: A1 − A0 ({sign} 0: A1 better)", fontsize=7)
    axes[0].legend(fontsize=6)
    return save_figure(figure, path)

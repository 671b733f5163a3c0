"""The sweep's outputs from per-run scores: one run scored on a set's sweep test set
(``score_run``), a pair's gaps by RGB SNR and by night light (``write_pair``), a darker-night
scale's pair against its baseline's, scene by scene (``write_dark_pair``), and one run's DVS
ablation on the sweep set (``ablate_run``) with the tables over the runs (``write_ablation``).

A run's sweep scores are one file, ``results/<scale>/sweep/eval/<tag>_per_sample.csv``, so a run
that joins is the only one scored.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Mapping, Sequence

import pandas as pd

from rgbdvs.constants import CLASSMEAN_ARM
from rgbdvs.fileio import write_text
from rgbdvs.runs import RunTag

if TYPE_CHECKING:
    from rgbdvs.analysis.ablation import AblationResult

# (prefix of the file names, model A, model B): A − B, the paper's claim direction
SWEEP_PAIRS = {"": ("A1", "A0"), "arms_": (CLASSMEAN_ARM, "A0-classmean")}
DARK_PAIR_BOOT, DARK_PAIR_SEED = 2000, 0
DARK_PAIR_TABLES = ("time_of_day", "night_light", "snr", "read_noise")


def pair_outputs(folder: Path, set_name: str, prefix: str = "") -> tuple[Path, Path, Path, Path]:
    """The set's gaps by RGB SNR and by night light, and their figures."""
    folder = Path(folder)
    return (folder / f"{set_name}_{prefix}gaps_snr.csv", folder / f"{set_name}_{prefix}gaps_night_light.csv",
            folder / f"{set_name}_{prefix}sweep.png", folder / f"{set_name}_{prefix}sweep_night_light.png")


def dark_pair_outputs(folder: Path, set_name: str) -> list[Path]:
    folder = Path(folder)
    return [folder / f"{set_name}_dark_pair_{what}.csv" for what in DARK_PAIR_TABLES] + [
        folder / f"{set_name}_dark_pair.png", folder / f"{set_name}_dark_pair_read_noise.png"]


def write_sweep_set_of(scale, set_name: str, root: Path, *, progress: bool = False) -> None:
    """The set's sweep test set of ``scale`` under ``root`` (resumable)."""
    from rgbdvs.synthetic.sweep import write_sweep_set

    write_sweep_set(root, set_name, scale.sweep_samples, seed=scale.data_seed, image_size=scale.image_size,
                    workers=scale.data_workers, progress=progress)


def score_run(checkpoint: dict, sweep_root: Path, set_name: str, out: Path, *, precision: str, device: str = "cpu",
              progress: bool = False) -> None:
    """Every sample of the set's sweep test set under ``sweep_root`` scored by ``checkpoint`` (a
    run's best weights), per sample, to ``out``."""
    from rgbdvs.checkpoint import model_from_checkpoint
    from rgbdvs.data import AuthorsLayoutDataset
    from rgbdvs.evaluate import evaluate

    test = AuthorsLayoutDataset(Path(sweep_root), (set_name, "test"))
    model = model_from_checkpoint(checkpoint, device=device)
    frame = evaluate(model, test, device=device, progress=progress, precision=precision).per_sample
    write_text(Path(out), frame.to_csv(index=False))


def write_pair(eval_dir: Path, tags: Sequence[RunTag], set_name: str, *, model_a: str, model_b: str,
               outputs: tuple[Path, Path, Path, Path]) -> None:
    """``model_a`` − ``model_b`` over ``tags``' sweep scores in ``eval_dir``: by RGB SNR (DVS model ×
    ego) and, at night, by night light level; the two CSVs and their figures (``outputs``)."""
    from rgbdvs.analysis.aggregate import rows_of
    from rgbdvs.analysis.stats import load_per_sample, write_csv
    from rgbdvs.analysis.sweep_gaps import sweep_figure, sweep_gaps

    table = rows_of(load_per_sample(Path(eval_dir)), tags)
    snr_csv, night_csv, png, night_png = outputs
    pair = dict(model_a=model_a, model_b=model_b)
    by_snr = sweep_gaps(table, set_name=set_name, x="boundary_cnr", groups=("dvs_model", "ego"), bins=4, **pair)
    write_csv(by_snr, snr_csv)
    night = table[table["time_of_day"].astype(str) == "night"]
    by_light = sweep_gaps(night, set_name=set_name, x="night_light", groups=("dvs_model",), bins=None, **pair)
    write_csv(by_light, night_csv)
    sweep_figure(by_snr, groups=("dvs_model", "ego"), x_label="RGB boundary contrast / noise (median of bin)",
                 path=png)
    sweep_figure(by_light, groups=("dvs_model",), x_label="night light (1 = the generator's night)", path=night_png)


def write_dark_pair(dark_eval: Path, baseline_eval: Path, tags: Sequence[RunTag], set_name: str, *,
                    night_light: float, outputs: Sequence[Path]) -> None:
    """A darker-night scale's A0/A1 pair (scores in ``dark_eval``) against its baseline's
    (``baseline_eval``) on the shared sweep set: the A1 − A0 gap of both, its shift and each model's
    shift, by time of day (and "day": morning, noon and evening pooled), at night by night light (per
    DVS model and pooled), by RGB SNR (DVS model × ego) and by read noise; the figures."""
    from rgbdvs.analysis.aggregate import rows_of
    from rgbdvs.analysis.dark_pair import by_read_noise, dark_pair_figure, read_noise_figure, scene_table, shifts
    from rgbdvs.analysis.stats import load_per_sample, write_csv

    dark = rows_of(load_per_sample(Path(dark_eval)), tags)
    today = rows_of(load_per_sample(Path(baseline_eval)), tags)
    scenes = scene_table(dark, today, set_name=set_name)
    boot = dict(n_boot=DARK_PAIR_BOOT, seed=DARK_PAIR_SEED)
    is_night = scenes["time_of_day"].astype(str) == "night"
    night, day = scenes[is_night], scenes[~is_night]
    pooled_day = [shifts(day, **boot).assign(time_of_day="day")] if len(day) else []
    by_time = pd.concat([*pooled_day, shifts(scenes, groups=("time_of_day",), **boot)], ignore_index=True)
    by_time = by_time[["time_of_day", *by_time.columns.drop("time_of_day")]]
    pooled = shifts(night, x="night_light", **boot)
    by_light = pd.concat([pooled.assign(dvs_model="all"), shifts(night, x="night_light", groups=("dvs_model",), **boot)],
                         ignore_index=True)
    by_snr = shifts(scenes, x="boundary_cnr", groups=("dvs_model", "ego"), bins=4, **boot)
    by_noise = by_read_noise(night, **boot)
    time_csv, light_csv, snr_csv, noise_csv, png, noise_png = outputs
    write_csv(by_time, time_csv)
    write_csv(by_light[["dvs_model", *pooled.columns]], light_csv)
    write_csv(by_snr, snr_csv)
    write_csv(by_noise, noise_csv)
    dark_pair_figure(by_time, pooled, dark_label=f"on nights at {night_light:.3g}", path=png)
    read_noise_figure(by_noise, dark_label=f"on nights at {night_light:.3g}", path=noise_png)


# Each run's DVS ablation on its set's sweep test set, kept per run in the scratch folder (about
# 1.2 MB of per-sample tables a run: not committed), and the ablated models' tables over the runs.
# the models ablated, and the prefix of their sets' file names
SWEEP_ABLATIONS = {"A1": "dvs_ablation", CLASSMEAN_ARM: "classmean_dvs_ablation"}


def ablation_modes(model: str) -> tuple[str, ...]:
    """The ablations a model's sweep runs go through: the three of A1 (zero, swap, swap_matched),
    the two of the class-mean arm (zero, swap_matched)."""
    from rgbdvs.analysis.ablation import ABLATIONS
    from rgbdvs.analysis.sweep_class_ablation import ARM_ABLATIONS

    if model not in SWEEP_ABLATIONS:
        raise KeyError(f"no sweep ablation of {model!r}; ablated models: {', '.join(SWEEP_ABLATIONS)}")
    return ARM_ABLATIONS if model == CLASSMEAN_ARM else ABLATIONS


def ablation_outputs(folder: Path, set_name: str, model: str) -> list[Path]:
    """The set's tables and figures of ``model``'s sweep ablation (``write_ablation``)."""
    folder, prefix = Path(folder), SWEEP_ABLATIONS[model]
    if model == CLASSMEAN_ARM:
        return [folder / f"{set_name}_{prefix}.csv", folder / f"{set_name}_{prefix}.png"]
    return [folder / f"{set_name}_{prefix}_snr.csv", folder / f"{set_name}_{prefix}_night_light.csv",
            *(folder / f"{set_name}_{prefix}_{mode}.png" for mode in ablation_modes(model))]


def ablate_run(checkpoint: dict, sweep_root: Path, set_name: str, tag: RunTag, folder: Path, *,
               device: str = "cpu", progress: bool = False) -> None:
    """``tag``'s best weights (``checkpoint``) on the set's sweep test set intact and under each of
    its model's ablations (``ablation.ablate_dvs``, donors drawn from the run's seed), stored in
    ``folder`` (``ablation_outputs.save``)."""
    from rgbdvs.analysis import ablation_outputs as per_run
    from rgbdvs.analysis.ablation import ablate_dvs
    from rgbdvs.checkpoint import model_from_checkpoint
    from rgbdvs.data import AuthorsLayoutDataset

    test = AuthorsLayoutDataset(Path(sweep_root), (set_name, "test"))
    model = model_from_checkpoint(checkpoint, device=device)
    per_run.save(ablate_dvs(model, test, modes=ablation_modes(tag.model), seed=tag.seed, device=device,
                            progress=progress), folder)


def write_ablation(ablations: Path, tags: Sequence[RunTag], set_name: str, model: str, *,
                   outputs: Sequence[Path]) -> None:
    """``model``'s sweep ablation over its runs ``tags`` (their folders under ``ablations``):
    A1's change by RGB SNR (DVS model × ego) and, at night, by night light, a figure per ablation;
    the class-mean arm's per-class IoU change by day and night light, and its figure."""
    from rgbdvs.analysis import ablation_outputs as per_run

    modes = ablation_modes(model)
    results = {t.seed: per_run.load(Path(ablations) / str(t), modes) for t in tags if t.model == model}
    write_ablation_tables(results, set_name, model, outputs=outputs)


def write_ablation_tables(results: Mapping[int, AblationResult], set_name: str, model: str, *,
                          outputs: Sequence[Path]) -> None:
    """``write_ablation``'s tables and figures from ``model``'s ablations by training seed."""
    from rgbdvs.analysis.stats import write_csv

    modes = ablation_modes(model)
    if model == CLASSMEAN_ARM:
        from rgbdvs.analysis.sweep_class_ablation import class_ablation_figure, class_ablation_table

        table = class_ablation_table(results, set_name=set_name, model=model)
        csv, png = outputs
        write_csv(table, csv)
        class_ablation_figure(table, path=png)
        return
    from rgbdvs.analysis.sweep_ablation import ablation_changes, ablation_table
    from rgbdvs.analysis.sweep_gaps import sweep_figure

    table = ablation_table(results, set_name=set_name)
    snr_csv, night_csv, *pngs = outputs
    by_snr = ablation_changes(table, set_name=set_name, x="boundary_cnr", groups=("dvs_model", "ego"), bins=4)
    write_csv(by_snr, snr_csv)
    night = table[table["time_of_day"].astype(str) == "night"]
    write_csv(ablation_changes(night, set_name=set_name, x="night_light", groups=("dvs_model",), bins=None), night_csv)
    for mode, png in zip(modes, pngs):
        sweep_figure(by_snr[by_snr["mode"] == mode], groups=("dvs_model", "ego"), path=png,
                     x_label="RGB boundary contrast / noise (median of bin)")

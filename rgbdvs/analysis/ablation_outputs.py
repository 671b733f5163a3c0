"""The DVS ablation of the test set from per-run results: one run's ablation stored as files
(``save``, ``load``), so that a run that joins is the only one ablated, and the tables over every
run (``write_tables``: ``ablation.csv``, ``ablation_ci.csv``).

A run's folder, ``results/<scale>/ablation/<tag>/``: ``changes.csv`` (written last), the intact
test's ``intact_per_sample.csv`` and each mode's ``<mode>_per_sample.csv``.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Mapping

import pandas as pd

from rgbdvs.analysis.ablation import ABLATIONS, AblationResult
from rgbdvs.analysis.stats import PER_SAMPLE_COLUMNS
from rgbdvs.fileio import read_table, write_text
from rgbdvs.runs import RunTag

CHANGES = "changes.csv"


def save(result: AblationResult, folder: Path) -> None:
    """``result``'s per-sample tables, then its changes (the file the workflow waits for)."""
    folder = Path(folder)
    write_text(folder / "intact_per_sample.csv", result.intact.per_sample.to_csv(index=False))
    for mode, evaluation in result.ablated.items():
        write_text(folder / f"{mode}_per_sample.csv", evaluation.per_sample.to_csv(index=False))
    write_text(folder / CHANGES, result.changes.to_csv(index=False))


def load(folder: Path, modes=ABLATIONS) -> AblationResult:
    """What ``save`` wrote, as the tables read it (each evaluation's per-sample table)."""
    folder = Path(folder)

    def table(name: str) -> SimpleNamespace:
        return SimpleNamespace(per_sample=read_table(folder / f"{name}_per_sample.csv", PER_SAMPLE_COLUMNS))

    return AblationResult(intact=table("intact"), ablated={mode: table(mode) for mode in modes},
                          changes=read_table(folder / CHANGES, ("mode", "metric", "change")))


def write_tables(results: Mapping[RunTag, AblationResult], changes_csv: Path, ci_csv: Path, *,
                 n_boot: int, seed: int) -> None:
    """Every run's changes with CIs over the test samples (``changes_csv``), and A1's change in TM /
    MAE / joint IoU with a CI over its seeds, then the samples (``ci_csv``: ``change_cis``,
    overall and by time of day, ego and weather), runs in the order given."""
    from rgbdvs.analysis.stats import write_csv
    from rgbdvs.analysis.sweep_ablation import ablation_table, change_cis

    frames, of_a1 = [], {}
    for tag, result in results.items():
        frames.append(result.changes.assign(set=tag.set, model=tag.model, run_seed=tag.seed))
        if tag.model == "A1":
            of_a1.setdefault(tag.set, {})[tag.seed] = result
    write_text(Path(changes_csv), pd.concat(frames, ignore_index=True).to_csv(index=False))
    cis = [change_cis(ablation_table(by_seed, set_name=set_name), set_name=set_name, n_boot=n_boot, seed=seed)
           for set_name, by_seed in of_a1.items()]
    write_csv(pd.concat(cis, ignore_index=True) if cis else pd.DataFrame(), Path(ci_csv))

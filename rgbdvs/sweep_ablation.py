"""Does A1 lean on its DVS more where the RGB is poorer? The DVS ablation on the sweep set.

``rgbdvs.ablation`` evaluates an A1 run intact, with its DVS zeroed and with another sample's
DVS. Here each ablation's per-sample table becomes a pseudo-model (``A1-zero``, ``A1-swap``)
beside the intact ``A1``, so that ``rgbdvs.sweep_gaps`` bins the change (ablated − intact;
positive TM: worse without the sample's own events) by RGB contrast-to-noise and by night light,
with CIs over the A1 seeds and the sweep samples. The bootstrap resamples the seeds of the intact
and the ablated pseudo-model apart although each pair shares its weights, so the CIs are wider
than a seed-paired one would be.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import pandas as pd

from rgbdvs import stats
from rgbdvs.ablation import ABLATIONS, AblationResult
from rgbdvs.sweep_gaps import SWEEP_METRICS, sweep_gaps

__all__ = ["ABLATED_MODEL", "ablation_changes", "ablation_table"]

ABLATED_MODEL = {mode: f"A1-{mode}" for mode in ABLATIONS}
# sweep_gaps' verdict reads A − B in the paper's A1-vs-A0 direction, which an ablation does not have
_NOT_AN_ABLATION_COLUMN = ("direction", "verdict")


def ablation_table(results: Mapping[int, AblationResult], *, set_name: str) -> pd.DataFrame:
    """Every A1 seed's intact per-sample table as model "A1" and each ablation's as ABLATED_MODEL,
    stacked as ``stats.load_per_sample`` stacks runs (keyed by training seed)."""
    if not results:
        raise ValueError(f"ablation_table: no A1 run's ablation for set {set_name!r}")
    frames = []
    for run_seed, result in sorted(results.items()):
        frames.append(stats.run_rows(result.intact.per_sample, set_name=set_name, model="A1", run_seed=run_seed))
        for mode, evaluation in result.ablated.items():
            frames.append(stats.run_rows(evaluation.per_sample, set_name=set_name, model=ABLATED_MODEL[mode],
                                         run_seed=run_seed))
    return stats.with_ego(pd.concat(frames, ignore_index=True))


def ablation_changes(table: pd.DataFrame, *, set_name: str, x: str, groups: Sequence[str] = (),
                     bins: int | Sequence[float] | None = 4, metrics: Sequence[str] = SWEEP_METRICS,
                     n_boot: int = 1000, seed: int = 0) -> pd.DataFrame:
    """For each ablation in ``table``: ablated − intact in every (groups, x bin) cell, with its CI
    (``sweep_gaps``), a ``mode`` column first."""
    frames = []
    for mode, model in ABLATED_MODEL.items():
        if model in set(table["model"]):
            gaps = sweep_gaps(table, set_name=set_name, x=x, groups=groups, bins=bins, model_a=model, model_b="A1",
                              metrics=metrics, n_boot=n_boot, seed=seed)
            frames.append(gaps.drop(columns=list(_NOT_AN_ABLATION_COLUMN)).assign(mode=mode))
    if not frames:
        raise KeyError(f"ablation_changes: the table has no ablated model ({', '.join(ABLATED_MODEL.values())}); "
                       f"models {sorted(set(table['model']))}")
    frame = pd.concat(frames, ignore_index=True)
    return frame[["mode", *[c for c in frame.columns if c != "mode"]]]

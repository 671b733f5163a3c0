"""Does A1 lean on its DVS more where the RGB is poorer? The DVS ablation on the sweep set.

``rgbdvs.analysis.ablation`` evaluates an A1 run intact, with its DVS zeroed and with another sample's
DVS. Here each run's per-sample change (ablated − intact of the same weights; positive TM: worse
without the sample's own events) becomes a pseudo-model (``A1-zero``, ``A1-swap``), compared
with a model of no change, so that ``rgbdvs.analysis.sweep_gaps`` bins the mean change by RGB
contrast-to-noise and by night light with a CI that resamples the A1 seeds of the *change*, then
the samples: paired within each seed, so A1's seed-to-seed spread in TM, which is larger than the
change, does not enter it. Only the per-sample means (TM, MAE, joint IoU) are linear, so that a
mean of changes is the change of the mean; the per-class IoUs (ratios of summed counts) are left
out.

Modes (``ablation.ABLATIONS``): "zero", "swap" (any other sweep scene's DVS) and "swap_matched"
(the DVS of another scene of the same ``ablation.donor_key``: DVS model, ego moving or still, time
of day and, at night, light level), so that a donor's event density, which differs between
those, cannot stand in for the scene's own events.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from rgbdvs.analysis import stats
from rgbdvs.analysis.ablation import ABLATIONS, AblationResult, ablated_runs
from rgbdvs.analysis.sweep_gaps import sweep_gaps

__all__ = ["ABLATED_MODEL", "LINEAR_METRICS", "NO_CHANGE", "ablation_changes", "ablation_table", "change_cis"]

ABLATED_MODEL = {mode: f"A1-{mode}" for mode in ABLATIONS}
LINEAR_METRICS = ("tm", "mae", "iou")
NO_CHANGE = "no change"  # the reference pseudo-model: every change 0
_CLASS_COLUMN = ("inter_", "union_", "iou_")


def _change(intact: pd.DataFrame, ablated: pd.DataFrame, *, where: str) -> pd.DataFrame:
    """``intact``'s rows with each linear metric replaced by ablated − intact; class columns dropped."""
    if len(intact) != len(ablated) or not intact[stats.SAMPLE_KEY].equals(ablated[stats.SAMPLE_KEY]):
        raise ValueError(f"ablation_table: {where}: the {len(intact)} intact and {len(ablated)} ablated rows "
                         f"are not the same samples in the same order")
    frame = intact.drop(columns=[c for c in intact.columns if c.startswith(_CLASS_COLUMN)])
    for metric in LINEAR_METRICS:
        frame[metric] = ablated[metric].to_numpy(np.float64) - intact[metric].to_numpy(np.float64)
    return frame


def ablation_table(results: Mapping[int, AblationResult], *, set_name: str) -> pd.DataFrame:
    """Each A1 seed's per-sample change under each ablation as model ABLATED_MODEL[mode], and one
    run of NO_CHANGE, stacked as ``stats.load_per_sample`` stacks runs (keyed by training seed)."""
    if not results:
        raise ValueError(f"ablation_table: no A1 run's ablation for set {set_name!r}")
    frames = []
    for run_seed, mode, intact, ablated in ablated_runs(results):
        change = _change(intact, ablated, where=f"A1 seed {run_seed}, {mode}")
        frames.append(stats.run_rows(change, set_name=set_name, model=ABLATED_MODEL[mode], run_seed=run_seed))
    reference = frames[0].copy()
    reference[list(LINEAR_METRICS)] = 0.0
    frames.append(reference.assign(model=NO_CHANGE, run_seed=0))
    return stats.with_ego(pd.concat(frames, ignore_index=True))


def _as_change(gaps: pd.DataFrame, mode: str) -> pd.DataFrame:
    """Gaps of ABLATED_MODEL[mode] against NO_CHANGE as A1's change under ``mode``: without a
    verdict (it reads A − B in the paper's A1-vs-A0 direction, which an ablation has not), with
    ``seeds`` (A1's runs) and ``model_b`` "A1"."""
    return (gaps.drop(columns=["direction", "verdict", "seeds_b"]).rename(columns={"seeds_a": "seeds"})
            .assign(mode=mode, model_b="A1"))


def change_cis(table: pd.DataFrame, *, set_name: str, n_boot: int = 2000, seed: int = 0) -> pd.DataFrame:
    """For each ablation in ``table``: A1's mean change overall and in each ``stats.CONDITIONS``
    subset, with ``stats.paired_bootstrap``'s CI over A1's seeds, then the samples."""
    return pd.concat([_as_change(stats.paired_bootstrap(table, set_name=set_name, model_a=model, model_b=NO_CHANGE,
                                                        n_boot=n_boot, seed=seed, claim_a_better=False), mode)
                      for mode, model in ABLATED_MODEL.items() if model in set(table["model"])], ignore_index=True)


def ablation_changes(table: pd.DataFrame, *, set_name: str, x: str, groups: Sequence[str] = (),
                     bins: int | Sequence[float] | None = 4, metrics: Sequence[str] = LINEAR_METRICS,
                     n_boot: int = 1000, seed: int = 0) -> pd.DataFrame:
    """For each ablation in ``table``: the mean change in every (groups, x bin) cell with its CI
    (``sweep_gaps`` against NO_CHANGE), as ablated − intact A1 (``model_b`` "A1"; ``seeds``: A1 runs)."""
    unknown = [m for m in metrics if m not in LINEAR_METRICS]
    if unknown:
        raise KeyError(f"ablation_changes: {unknown} are not per-sample means; valid: {', '.join(LINEAR_METRICS)}")
    frames = []
    for mode, model in ABLATED_MODEL.items():
        if model in set(table["model"]):
            frames.append(_as_change(sweep_gaps(table, set_name=set_name, x=x, groups=groups, bins=bins, model_a=model,
                                                model_b=NO_CHANGE, metrics=metrics, n_boot=n_boot, seed=seed), mode))
    if not frames:
        raise KeyError(f"ablation_changes: the table has no ablated model ({', '.join(ABLATED_MODEL.values())}); "
                       f"models {sorted(set(table['model']))}")
    frame = pd.concat(frames, ignore_index=True)
    return frame[["mode", *[c for c in frame.columns if c != "mode"]]]

"""Does A1 use its DVS input? Evaluate it with the DVS zeroed and with another sample's DVS.

Both ablations keep everything else of each test sample (RGB, targets, meta), so the change
in a metric is paired per sample: ablated minus intact, positive TM change = worse without
the sample's own events. "swap" gives each sample the DVS of another test sample through a
seeded derangement (no sample keeps its own), which keeps the event statistics realistic
while breaking their link to the scene; "swap_matched" does the same with a donor of the same
kind (equal ``match(meta)``, e.g. the same DVS model and ego motion), so that the donor's event
density and statistics cannot stand in for the scene's own events; "zero" removes the events
altogether (an input A1 never saw in training, so it also measures sensitivity to an
out-of-range input).

Built on :func:`rgbdvs.evaluate.evaluate` (batch 1, the same per-sample table). An A0 model
never reads ``dvs``, so for it every change is exactly 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Hashable, Iterator, Mapping, Sequence

import numpy as np
import pandas as pd
import torch
from torch.utils.data import Dataset, Subset

from rgbdvs.constants import CLASSES
from rgbdvs.data import dataset_meta
from rgbdvs.evaluate import Evaluation, evaluate

__all__ = ["ABLATIONS", "AblationResult", "DVSAblation", "ablate_dvs", "ablated_runs", "derangement",
           "derangement_within", "default_subsets", "donor_key", "dvs_changes"]

# "swap_matched" needs donor groups (ablate_dvs: ``match``, e.g. donor_key)
ABLATIONS = ("zero", "swap", "swap_matched")
SUBSETS = {"all": None, "night": ("time_of_day", "night")}


def derangement(n: int, *, seed: int | np.random.Generator = 0) -> np.ndarray:
    """A uniformly drawn permutation of range(n) with no fixed point (rejection sampling;
    about e draws on average)."""
    if n < 2:
        raise ValueError(f"derangement: needs n ≥ 2 samples to give each another one's DVS, got n={n}")
    rng = np.random.default_rng(seed)
    while True:
        perm = rng.permutation(n)
        if not np.any(perm == np.arange(n)):
            return perm


def _common_prefix(a: Hashable, b: Hashable) -> int:
    if not (isinstance(a, tuple) and isinstance(b, tuple)):
        return 0
    n = 0
    while n < min(len(a), len(b)) and a[n] == b[n]:
        n += 1
    return n


def derangement_within(groups: Sequence[Hashable], *, seed: int | np.random.Generator = 0) -> np.ndarray:
    """A permutation ``perm`` of range(len(groups)) with ``perm[i] != i`` and ``groups[perm[i]] ==
    groups[i]``: a derangement inside each group (groups taken in order of first appearance).

    A sample alone in its group joins the group of two or more whose key (a tuple, coarse to
    fine) shares the longest prefix with its own (ties: the larger group, then the first): the
    donor of the nearest kind. Where no group has two samples, all form one group."""
    members: dict[Hashable, list[int]] = {}
    for i, group in enumerate(groups):
        members.setdefault(group, []).append(i)
    shared = {g: idx for g, idx in members.items() if len(idx) >= 2}
    lone = [idx[0] for idx in members.values() if len(idx) < 2]
    if lone and not shared:
        shared = {None: list(range(len(groups)))}
        lone = []
    joined = {g: list(idx) for g, idx in shared.items()}
    order = {g: k for k, g in enumerate(shared)}
    for i in lone:
        best = max(shared, key=lambda g: (_common_prefix(groups[i], g), len(shared[g]), -order[g]))
        joined[best].append(i)
    rng = np.random.default_rng(seed)
    perm = np.empty(len(groups), dtype=np.int64)
    for idx in joined.values():
        idx = np.asarray(sorted(idx))
        perm[idx] = idx[derangement(len(idx), seed=rng)]
    return perm


def donor_key(meta: dict) -> tuple:
    """The kind of scene whose events a "swap_matched" donor shares, coarse to fine: DVS model
    (the sweep's ``dvs_model``, else the data's ``dvs_source``), ego moving or still, time of day,
    and the night light level at night (where the data vary it; by day it does not act). Fields
    a dataset's metadata lacks (the authors' release) are None, which makes the key coarser."""
    night = meta.get("time_of_day") == "night"
    light = meta.get("night_light")
    return (meta.get("dvs_model", meta.get("dvs_source")), float(meta.get("ego_speed", 0.0)) > 0,
            meta.get("time_of_day"), float(light) if night and light is not None else None)


class DVSAblation(Dataset):
    """``base``'s samples with ``dvs`` zeroed ("zero") or taken from sample ``perm[i]`` ("swap";
    "swap_matched": a donor of the same ``groups`` entry, one hashable per sample)."""

    def __init__(self, base: Dataset, mode: str, *, seed: int = 0, groups: Sequence[Hashable] | None = None) -> None:
        if mode not in ABLATIONS:
            raise KeyError(f"DVSAblation: unknown mode {mode!r}; valid: {', '.join(ABLATIONS)}")
        if (mode == "swap_matched") != (groups is not None):
            raise ValueError(f"DVSAblation: groups are needed by mode 'swap_matched' and only by it (mode {mode!r}, "
                             f"groups {'given' if groups is not None else 'not given'})")
        if groups is not None and len(groups) != len(base):
            raise ValueError(f"DVSAblation: {len(groups)} groups for {len(base)} samples")
        self.base, self.mode = base, mode
        self.perm = (derangement(len(base), seed=seed) if mode == "swap"
                     else derangement_within(groups, seed=seed) if mode == "swap_matched" else None)

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, i: int) -> dict:
        item = dict(self.base[i])  # a shallow copy: the base sample is never modified
        if "dvs" not in item:
            raise KeyError(f"DVSAblation: sample {i} has no 'dvs' entry; keys {sorted(item)}")
        if self.mode == "zero":
            item["dvs"] = torch.zeros_like(item["dvs"])
        else:
            donor = self.base[int(self.perm[i])]["dvs"]
            if donor.shape != item["dvs"].shape:
                raise ValueError(f"DVSAblation: sample {self.perm[i]}'s dvs {tuple(donor.shape)} does not fit "
                                 f"sample {i}'s {tuple(item['dvs'].shape)}")
            item["dvs"] = donor
        return item


def _class_iou(per_sample: pd.DataFrame, cls: str) -> float:
    """Ratio-of-sums IoU of a class over the rows (from counts), NaN where its union is empty."""
    union = per_sample[f"union_{cls}"].sum()
    return float(per_sample[f"inter_{cls}"].sum() / union) if union > 0 else float("nan")


def _ratio_change_ci(num_a: np.ndarray, den_a: np.ndarray, num_b: np.ndarray, den_b: np.ndarray,
                     draws: np.ndarray, confidence: float) -> tuple[float, float]:
    """Percentile CI of sum(num_b)/sum(den_b) − sum(num_a)/sum(den_a) over resampled rows
    (``draws``: n_boot × n indices; the same rows for both sides: paired). den = 1 is a mean."""
    with np.errstate(invalid="ignore", divide="ignore"):
        change = num_b[draws].sum(1) / den_b[draws].sum(1) - num_a[draws].sum(1) / den_a[draws].sum(1)
    change = change[np.isfinite(change)]
    if change.size == 0:
        return np.nan, np.nan
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(change, [tail, 100 - tail])
    return float(low), float(high)


def default_subsets(per_sample: pd.DataFrame) -> dict[str, np.ndarray]:
    """SUBSETS as row masks of ``per_sample``: every sample, and the night samples."""
    return {name: np.ones(len(per_sample), bool) if rule is None else (per_sample[rule[0]] == rule[1]).to_numpy()
            for name, rule in SUBSETS.items()}


def dvs_changes(intact: pd.DataFrame, ablated: pd.DataFrame, *, mode: str, n_boot: int = 1000, seed: int = 0,
                confidence: float = 0.95, subsets: Mapping[str, np.ndarray] | None = None) -> pd.DataFrame:
    """Mean TM/MAE/IoU and per-class IoU, intact vs ablated, in each subset (row masks; default
    overall and at night), each change with a paired bootstrap CI over the subset's samples (one
    model's weights: no seed spread in it); an empty subset has no rows.

    ``intact``/``ablated``: evaluate's per-sample tables of the same samples in the same order.
    """
    if len(intact) != len(ablated) or ("index" in intact and not intact["index"].equals(ablated["index"])):
        raise ValueError(f"dvs_changes: the {len(intact)} intact and {len(ablated)} ablated rows are not "
                         "the same samples in the same order")
    rows, rng = [], np.random.default_rng(seed)
    for subset, keep in (default_subsets(intact) if subsets is None else subsets).items():
        keep = np.asarray(keep, bool)
        if keep.shape != (len(intact),):
            raise ValueError(f"dvs_changes: subset {subset!r} is a mask of shape {keep.shape}, not ({len(intact)},)")
        if not keep.any():
            continue
        a, b, n = intact[keep], ablated[keep], int(keep.sum())
        draws = rng.integers(0, n, size=(n_boot, n))
        common = {"mode": mode, "subset": subset, "n_samples": n}
        for metric in ("tm", "mae", "iou"):
            before, after = a[metric].to_numpy(np.float64), b[metric].to_numpy(np.float64)
            diff, ones = after - before, np.ones(n)
            low, high = _ratio_change_ci(before, ones, after, ones, draws, confidence)
            rows.append(common | {"metric": metric, "intact": float(before.mean()), "ablated": float(after.mean()),
                                  "change": float(diff.mean()), "ci_low": low, "ci_high": high,
                                  "change_sd": float(diff.std(ddof=1)) if n > 1 else np.nan})
        for cls in CLASSES:
            if f"inter_{cls}" in a:
                before, after = _class_iou(a, cls), _class_iou(b, cls)
                counts = [t[f"{k}_{cls}"].to_numpy(np.float64) for t in (a, b) for k in ("inter", "union")]
                low, high = _ratio_change_ci(*counts, draws, confidence)
                rows.append(common | {"metric": f"iou_{cls}", "intact": before, "ablated": after,
                                      "change": after - before, "ci_low": low, "ci_high": high, "change_sd": np.nan})
    return pd.DataFrame(rows)


@dataclass
class AblationResult:
    intact: Evaluation
    ablated: dict[str, Evaluation]  # mode → evaluation with that DVS ablation
    changes: pd.DataFrame  # one row per (mode, subset, metric): intact, ablated, change

    def save(self, directory, *, prefix: str = "") -> None:
        """Write ``<prefix>dvs_ablation.csv`` (the changes) under ``directory``."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        self.changes.to_csv(directory / f"{prefix}dvs_ablation.csv", index=False)


def ablated_runs(results: Mapping[int, AblationResult]) -> Iterator[tuple[int, str, pd.DataFrame, pd.DataFrame]]:
    """(run seed, mode, intact per-sample table, ablated per-sample table) of every ablation of
    every run, runs by seed, modes in the order they were evaluated."""
    for run_seed, result in sorted(results.items()):
        for mode, evaluation in result.ablated.items():
            yield run_seed, mode, result.intact.per_sample, evaluation.per_sample


def ablate_dvs(model: torch.nn.Module, dataset: Dataset, *, modes: Sequence[str] = ABLATIONS, seed: int = 0,
               match: Callable[[dict], Hashable] | None = donor_key, device: str | torch.device = "cpu",
               limit: int | None = None, progress: bool = False) -> AblationResult:
    """Evaluate ``model`` on ``dataset`` intact and under each DVS ablation; the derangements of
    "swap" and "swap_matched" (donors of equal ``match(meta)``, default ``donor_key``) are drawn
    from ``seed`` over the evaluated samples (the first ``limit`` when given), and so is the
    bootstrap of the changes' CIs."""
    if limit is not None:
        dataset = Subset(dataset, range(min(limit, len(dataset))))
    if "swap_matched" in modes and match is None:
        raise ValueError(f"ablate_dvs: mode 'swap_matched' needs match, a donor key of a sample's meta (modes {list(modes)})")
    groups = [match(meta) for meta in dataset_meta(dataset)] if "swap_matched" in modes else None
    intact = evaluate(model, dataset, device=device, progress=progress)
    ablated, frames = {}, []
    for mode in modes:
        ablation = DVSAblation(dataset, mode, seed=seed, groups=groups if mode == "swap_matched" else None)
        ablated[mode] = evaluate(model, ablation, device=device, progress=progress)
        frames.append(dvs_changes(intact.per_sample, ablated[mode].per_sample, mode=mode, seed=seed))
    return AblationResult(intact=intact, ablated=ablated, changes=pd.concat(frames, ignore_index=True))

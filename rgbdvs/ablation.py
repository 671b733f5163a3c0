"""Does A1 use its DVS input? Evaluate it with the DVS zeroed and with another sample's DVS.

Both ablations keep everything else of each test sample (RGB, targets, meta), so the change
in a metric is paired per sample: ablated minus intact, positive TM change = worse without
the sample's own events. "swap" gives each sample the DVS of another test sample through a
seeded derangement (no sample keeps its own), which keeps the event statistics realistic
while breaking their link to the scene; "zero" removes the events altogether (an input A1
never saw in training, so it also measures sensitivity to an out-of-range input).

Built on :func:`rgbdvs.evaluate.evaluate` (batch 1, the same per-sample table). An A0 model
never reads ``dvs``, so for it every change is exactly 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd
import torch
from torch.utils.data import Dataset, Subset

from rgbdvs.constants import CLASSES
from rgbdvs.evaluate import Evaluation, evaluate

__all__ = ["ABLATIONS", "AblationResult", "DVSAblation", "ablate_dvs", "derangement", "dvs_changes"]

ABLATIONS = ("zero", "swap")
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


class DVSAblation(Dataset):
    """``base``'s samples with ``dvs`` zeroed ("zero") or taken from sample ``perm[i]`` ("swap")."""

    def __init__(self, base: Dataset, mode: str, *, seed: int = 0) -> None:
        if mode not in ABLATIONS:
            raise KeyError(f"DVSAblation: unknown mode {mode!r}; valid: {', '.join(ABLATIONS)}")
        self.base, self.mode = base, mode
        self.perm = derangement(len(base), seed=seed) if mode == "swap" else None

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


def dvs_changes(intact: pd.DataFrame, ablated: pd.DataFrame, *, mode: str) -> pd.DataFrame:
    """Mean TM/MAE/IoU and per-class IoU, intact vs ablated, overall and at night.

    ``intact``/``ablated``: evaluate's per-sample tables of the same samples in the same order.
    """
    if len(intact) != len(ablated) or ("index" in intact and not intact["index"].equals(ablated["index"])):
        raise ValueError(f"dvs_changes: the {len(intact)} intact and {len(ablated)} ablated rows are not "
                         "the same samples in the same order")
    rows = []
    for subset, rule in SUBSETS.items():
        keep = np.ones(len(intact), bool) if rule is None else (intact[rule[0]] == rule[1]).to_numpy()
        if not keep.any():
            continue
        a, b = intact[keep], ablated[keep]
        for metric in ("tm", "mae", "iou"):
            diff = b[metric].to_numpy() - a[metric].to_numpy()
            rows.append({"mode": mode, "subset": subset, "metric": metric, "n_samples": int(keep.sum()),
                         "intact": float(a[metric].mean()), "ablated": float(b[metric].mean()),
                         "change": float(diff.mean()), "change_sd": float(diff.std(ddof=1)) if diff.size > 1 else np.nan})
        for cls in CLASSES:
            if f"inter_{cls}" in a:
                before, after = _class_iou(a, cls), _class_iou(b, cls)
                rows.append({"mode": mode, "subset": subset, "metric": f"iou_{cls}", "n_samples": int(keep.sum()),
                             "intact": before, "ablated": after, "change": after - before, "change_sd": np.nan})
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


def ablate_dvs(model: torch.nn.Module, dataset: Dataset, *, modes: Sequence[str] = ABLATIONS, seed: int = 0,
               device: str | torch.device = "cpu", limit: int | None = None, progress: bool = False) -> AblationResult:
    """Evaluate ``model`` on ``dataset`` intact and under each DVS ablation; the derangement of
    "swap" is drawn from ``seed`` over the evaluated samples (the first ``limit`` when given)."""
    if limit is not None:
        dataset = Subset(dataset, range(min(limit, len(dataset))))
    intact = evaluate(model, dataset, device=device, progress=progress)
    ablated, frames = {}, []
    for mode in modes:
        ablated[mode] = evaluate(model, DVSAblation(dataset, mode, seed=seed), device=device, progress=progress)
        frames.append(dvs_changes(intact.per_sample, ablated[mode].per_sample, mode=mode))
    return AblationResult(intact=intact, ablated=ablated, changes=pd.concat(frames, ignore_index=True))

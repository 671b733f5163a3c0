"""Evaluation metrics of paper Sec. 3.3 (Eqs. 8–10) on multi-view tensors (B, V, C, H, W).

- IoU (Eq. 8): prediction and target thresholded (strictly > 0.5, as the authors' code);
  per view one ratio |P ∩ Y| / |P ∪ Y| over batch × 6 classes × pixels, then the mean
  over views. A view whose union is empty (nothing to find, nothing found) scores 1.0;
  the authors' code would give NaN there.
- MAE (Eq. 9): mean |p − y| of the [0, 1] depth per view, mean over views.
- TM (Eq. 10) = MAE + (1 − IoU), lower is better.

`MetricAccumulator` averages over an epoch either as the authors do (every batch weighted
equally) or exactly (as if all batches were one tensor).
"""

from __future__ import annotations

import math

import torch

from rgbdvs.losses import check_pair

REDUCTIONS = ("batch_mean", "exact")


def iou_counts(
    pred: torch.Tensor, target: torch.Tensor, *, threshold: float, dims: tuple[int, ...]
) -> tuple[torch.Tensor, torch.Tensor]:
    """Intersection and union counts (int64) of the thresholded maps, summed over `dims`.

    The one place the > threshold rule lives; rgbdvs.evaluate uses it for per-class counts.
    """
    p = pred > threshold
    y = target > threshold
    return (p & y).sum(dim=dims), (p | y).sum(dim=dims)


def _ratio_empty_is_one(inter: torch.Tensor, union: torch.Tensor) -> torch.Tensor:
    """inter / union as float64, 1.0 where union == 0 (an empty view is predicted perfectly)."""
    inter, union = inter.double(), union.double()
    return torch.where(union > 0, inter / union.clamp(min=1), torch.ones_like(union))


def iou(pred: torch.Tensor, target: torch.Tensor, threshold: float = 0.5) -> torch.Tensor:
    """Eq. 8, the authors' way: one IoU per view over batch × classes × pixels, mean over views.

    Returns a float64 scalar. A view with an empty union counts as 1.0.
    """
    check_pair(pred, target, name="iou")
    inter, union = iou_counts(pred, target, threshold=threshold, dims=(0, 2, 3, 4))
    return _ratio_empty_is_one(inter, union).mean()


def per_class_iou(pred: torch.Tensor, target: torch.Tensor, threshold: float = 0.5) -> torch.Tensor:
    """(C,) float64 IoU per class over every batch element, view and pixel; NaN where a class
    appears in neither prediction nor target (no evidence either way)."""
    check_pair(pred, target, name="per_class_iou")
    inter, union = iou_counts(pred, target, threshold=threshold, dims=(0, 1, 3, 4))
    inter, union = inter.double(), union.double()
    return torch.where(union > 0, inter / union.clamp(min=1), torch.full_like(union, math.nan))


def mae(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Eq. 9: mean |p − y| over each view's elements, then the mean over views (float64 scalar)."""
    check_pair(pred, target, name="mae")
    return (pred.double() - target.double()).abs().mean(dim=(0, 2, 3, 4)).mean()


def total_metric(mae: torch.Tensor | float, iou: torch.Tensor | float) -> torch.Tensor | float:
    """Eq. 10: TM = MAE + (1 − IoU). Works elementwise on tensors."""
    return mae + (1 - iou)


def _tasks(
    outputs: dict[str, torch.Tensor], batch: dict[str, torch.Tensor], *, name: str
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Detached (depth pred, depth target, seg pred, seg target) after shape checks."""
    for key in ("depth", "seg"):
        if key not in outputs or key not in batch:
            raise ValueError(f"{name}: key {key!r} missing; outputs have {sorted(outputs)}, batch has {sorted(batch)}")
    check_pair(outputs["depth"], batch["depth"], name=f"{name} depth")
    check_pair(outputs["seg"], batch["seg"], name=f"{name} seg")
    return outputs["depth"].detach(), batch["depth"].detach(), outputs["seg"].detach(), batch["seg"].detach()


def per_sample_metrics(
    outputs: dict[str, torch.Tensor], batch: dict[str, torch.Tensor], *, threshold: float = 0.5
) -> dict[str, torch.Tensor]:
    """"mae", "iou", "tm" as (B,) float64 tensors, each sample scored alone (as at batch size 1);
    Table 1's mean ± variance is taken over these."""
    dp, dy, sp, sy = _tasks(outputs, batch, name="per_sample_metrics")
    m = (dp.double() - dy.double()).abs().mean(dim=(2, 3, 4)).mean(dim=1)
    inter, union = iou_counts(sp, sy, threshold=threshold, dims=(2, 3, 4))  # (B, V)
    i = _ratio_empty_is_one(inter, union).mean(dim=1)
    return {"mae": m, "iou": i, "tm": total_metric(m, i)}


class MetricAccumulator:
    """Epoch averages of MAE, IoU, TM and of any losses passed to `update`.

    reduction="batch_mean" reproduces the authors: each batch's metric is computed, then the
    per-batch values are averaged with equal weight (their AverageMeter with n = 1), so a
    short last batch counts as much as a full one. reduction="exact" sums intersection/union
    counts per view and absolute errors over all pixels, so the result equals the metric on
    the concatenation of all batches. Losses are averaged per batch under "batch_mean" and
    weighted by batch size under "exact" (Dice is not additive, so that one stays approximate).
    """

    def __init__(self, reduction: str = "batch_mean", *, threshold: float = 0.5) -> None:
        if reduction not in REDUCTIONS:
            raise ValueError(f"unknown reduction {reduction!r}; valid: {', '.join(REDUCTIONS)}")
        self.reduction = reduction
        self.threshold = threshold
        self.reset()

    def reset(self) -> None:
        self.n_batches = 0
        self.n_samples = 0
        self._n_views: int | None = None
        self._sums: dict[str, float] = {}  # batch_mean: sums of per-batch metric values
        self._loss_sums: dict[str, float] = {}
        self._inter = self._union = self._abs_sum = self._count = None  # exact: per-view tensors

    def update(
        self,
        outputs: dict[str, torch.Tensor],
        batch: dict[str, torch.Tensor],
        losses: dict[str, torch.Tensor | float] | None = None,
    ) -> None:
        dp, dy, sp, sy = _tasks(outputs, batch, name="MetricAccumulator.update")
        clash = sorted(set(losses or {}) & {"mae", "iou", "tm"})
        if clash:  # checked before any state changes, so a refused update leaves no trace
            raise ValueError(f"MetricAccumulator.update: loss names {clash} clash with metric names")
        b, v = dp.shape[:2]
        if self._n_views is not None and v != self._n_views:
            raise ValueError(f"MetricAccumulator.update: batch has {v} views, earlier batches had {self._n_views}")
        self._n_views = v
        if self.reduction == "batch_mean":
            m, i = mae(dp, dy).item(), iou(sp, sy, threshold=self.threshold).item()
            for key, value in (("mae", m), ("iou", i)):
                self._sums[key] = self._sums.get(key, 0.0) + value
        else:
            inter, union = iou_counts(sp, sy, threshold=self.threshold, dims=(0, 2, 3, 4))
            abs_sum = (dp.double() - dy.double()).abs().sum(dim=(0, 2, 3, 4)).cpu()
            count = torch.full((v,), dp[:, 0].numel(), dtype=torch.int64)
            if self._inter is None:
                self._inter, self._union = inter.cpu(), union.cpu()
                self._abs_sum, self._count = abs_sum, count
            else:
                self._inter += inter.cpu()
                self._union += union.cpu()
                self._abs_sum += abs_sum
                self._count += count
        weight = 1 if self.reduction == "batch_mean" else b
        for key, value in (losses or {}).items():
            value = value.detach().item() if isinstance(value, torch.Tensor) else float(value)
            self._loss_sums[key] = self._loss_sums.get(key, 0.0) + weight * value
        self.n_batches += 1
        self.n_samples += b

    def compute(self) -> dict[str, float]:
        """{"mae", "iou", "tm", <loss names>...} as Python floats."""
        if self.n_batches == 0:
            raise ValueError("MetricAccumulator.compute: no batches were added")
        if self.reduction == "batch_mean":
            m = self._sums["mae"] / self.n_batches
            i = self._sums["iou"] / self.n_batches
        else:
            m = (self._abs_sum / self._count.double()).mean().item()
            i = _ratio_empty_is_one(self._inter, self._union).mean().item()
        denom = self.n_batches if self.reduction == "batch_mean" else self.n_samples
        out = {"mae": m, "iou": i, "tm": total_metric(m, i)}
        out.update({key: s / denom for key, s in self._loss_sums.items()})
        return out

"""Training losses of paper Sec. 3.3 (Eqs. 2–6) on multi-view tensors (B, V, C, H, W).

Every term is computed per view and then averaged over the V views, as the paper's
1/4 Σ_t does. Two conventions for combining the tasks:

- ``"paper"`` (default): total = (BCE + Dice) + 1.5 · Huber, Huber as written in Eq. 5.
- ``"code"`` (the authors' implementation): the depth term is ``smooth_l1(beta=0.5)``,
  which equals 2 × Eq. 5, and total = (BCE + Dice) + depth, without the 1.5;
  i.e. seg + 2 · Huber(Eq. 5).
- ``"wnet"`` (the W-Net baseline): BCE + Dice on U-Net 1, MSE on U-Net 2, summed over views.

- ``"paper_classmean"`` (an arm of the converged scale, not the paper's): as ``"paper"`` but with
  the Dice averaged over classes (``class_mean_dice_loss``), so that a thin class weighs as much
  as the road; the paper's joint Dice lets a model ignore poles for a loss of ~1 % of the pixels.

Training picks its loss by name through ``get_loss(name)`` (``LOSSES``: "paper", "code", "wnet",
"paper_classmean").

Weight decay (Eq. 7) is the optimizer's job, not a loss term here.
"""

from __future__ import annotations

from functools import partial
from typing import Callable

import torch
import torch.nn.functional as F

CONVENTIONS = ("paper", "code")
# Weight of the depth term in the total, per convention.
DEPTH_WEIGHT = {"paper": 1.5, "code": 1.0}


def check_pair(pred: torch.Tensor, target: torch.Tensor, *, name: str) -> None:
    """Both tensors (B, V, C, H, W) and of one shape; shared with rgbdvs.metrics."""
    if pred.ndim != 5:
        raise ValueError(f"{name}: expected (B, V, C, H, W) tensors, got pred shape {tuple(pred.shape)}")
    if pred.shape != target.shape:
        raise ValueError(
            f"{name}: pred shape {tuple(pred.shape)} differs from target shape {tuple(target.shape)}"
        )


def _view_mean(per_element: torch.Tensor) -> torch.Tensor:
    """(B, V, C, H, W) → scalar: mean over each view's elements, then over views."""
    return per_element.mean(dim=(0, 2, 3, 4)).mean()


def bce_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Eq. 2: binary cross-entropy over all elements of a view (pred after sigmoid), mean over views.

    torch clamps log to ≥ −100, so a confident wrong 0/1 prediction gives 100, not inf.
    """
    check_pair(pred, target, name="bce_loss")
    return _view_mean(F.binary_cross_entropy(pred, target.to(pred.dtype), reduction="none"))


def dice_loss(pred: torch.Tensor, target: torch.Tensor, eps: float = 1e-7) -> torch.Tensor:
    """Eq. 3, the authors' soft Dice: per view 1 − (2Σp·y + eps)/(Σp + Σy + eps), sums over the
    whole batch tensor of that view (batch, classes, pixels together); mean over views.
    """
    check_pair(pred, target, name="dice_loss")
    target = target.to(pred.dtype)
    dims = (0, 2, 3, 4)
    inter = (pred * target).sum(dim=dims)
    total = pred.sum(dim=dims) + target.sum(dim=dims)
    return (1.0 - (2.0 * inter + eps) / (total + eps)).mean()


def class_mean_dice_loss(pred: torch.Tensor, target: torch.Tensor, eps: float = 1e-7) -> torch.Tensor:
    """Soft Dice per (view, class): 1 − (2Σp·y + eps)/(Σp + Σy + eps) over the batch and pixels of
    that view and class; the mean over classes, then over views. A class absent from the batch
    and not predicted contributes 0 (eps/eps = 1)."""
    check_pair(pred, target, name="class_mean_dice_loss")
    target = target.to(pred.dtype)
    dims = (0, 3, 4)  # batch and pixels: (V, C) sums remain
    inter = (pred * target).sum(dim=dims)
    total = pred.sum(dim=dims) + target.sum(dim=dims)
    return (1.0 - (2.0 * inter + eps) / (total + eps)).mean()


def paper_classmean_loss(outputs: dict[str, torch.Tensor], batch: dict[str, torch.Tensor],
                         *, alpha: float = 0.5, eps: float = 1e-7) -> dict[str, torch.Tensor]:
    """Eq. 6 of the paper with the class-mean Dice in place of the joint one:
    total = BCE + class-mean Dice + 1.5 · Huber (Eq. 5). Same keys as :func:`multitask_loss`."""
    losses = multitask_loss(outputs, batch, "paper", alpha=alpha, eps=eps)
    dice = class_mean_dice_loss(outputs["seg"], batch["seg"], eps=eps)
    seg = losses["bce"] + dice
    return {**losses, "dice": dice, "seg": seg, "total": seg + DEPTH_WEIGHT["paper"] * losses["depth"]}


def bce_dice_loss(pred: torch.Tensor, target: torch.Tensor, eps: float = 1e-7) -> torch.Tensor:
    """Segmentation loss: BCE (Eq. 2) + Dice (Eq. 3), each averaged over views."""
    return bce_loss(pred, target) + dice_loss(pred, target, eps=eps)


def huber_loss(pred: torch.Tensor, target: torch.Tensor, alpha: float = 0.5) -> torch.Tensor:
    """Eqs. 4–5: z = 0.5·d² if |d| < α else α(|d| − 0.5α); mean per view, then over views.

    Equals ``torch.nn.HuberLoss(delta=alpha)`` and ``0.5 · smooth_l1(beta=alpha)`` for α = 0.5.
    """
    check_pair(pred, target, name="huber_loss")
    if alpha <= 0:
        raise ValueError(f"huber_loss: alpha must be > 0, got {alpha}")
    d = (pred - target.to(pred.dtype)).abs()
    z = torch.where(d < alpha, 0.5 * d * d, alpha * (d - 0.5 * alpha))
    return _view_mean(z)


def smooth_l1_depth_loss(pred: torch.Tensor, target: torch.Tensor, beta: float = 0.5) -> torch.Tensor:
    """The authors' depth loss, ``smooth_l1_loss(beta)`` per view, mean over views (= 2 × Eq. 5 at β = 0.5)."""
    check_pair(pred, target, name="smooth_l1_depth_loss")
    return _view_mean(F.smooth_l1_loss(pred, target.to(pred.dtype), reduction="none", beta=beta))


def _check_convention(convention: str) -> None:
    if convention not in CONVENTIONS:
        raise ValueError(f"unknown loss convention {convention!r}; valid: {', '.join(CONVENTIONS)}")


def multitask_loss(
    outputs: dict[str, torch.Tensor],
    batch: dict[str, torch.Tensor],
    convention: str = "paper",
    *,
    alpha: float = 0.5,
    eps: float = 1e-7,
) -> dict[str, torch.Tensor]:
    """Eq. 6 on model outputs and a batch, both keyed "depth" (B,V,1,H,W) and "seg" (B,V,6,H,W).

    Returns scalars "bce", "dice", "seg" (= bce + dice), "depth" and "total". "depth" is the
    unweighted depth term of the chosen convention — Huber Eq. 5 under "paper",
    smooth_l1(beta=alpha) = 2 × Eq. 5 under "code" — and total = seg + w·depth with
    w = 1.5 ("paper") or 1 ("code").
    """
    _check_convention(convention)
    for key in ("depth", "seg"):
        if key not in outputs or key not in batch:
            raise ValueError(
                f"multitask_loss: key {key!r} missing; outputs have {sorted(outputs)}, batch has {sorted(batch)}"
            )
    bce = bce_loss(outputs["seg"], batch["seg"])
    dice = dice_loss(outputs["seg"], batch["seg"], eps=eps)
    if convention == "paper":
        depth = huber_loss(outputs["depth"], batch["depth"], alpha=alpha)
    else:
        depth = smooth_l1_depth_loss(outputs["depth"], batch["depth"], beta=alpha)
    seg = bce + dice
    total = seg + DEPTH_WEIGHT[convention] * depth
    return {"bce": bce, "dice": dice, "seg": seg, "depth": depth, "total": total}


def wnet_loss(outputs: dict[str, torch.Tensor], batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """W-Net: BCE + Dice on U-Net 1, MSE on U-Net 2, per view. "seg" and "depth" are view
    means like our models'; "total" is the *sum* over views of each view's seg + depth loss,
    so that each of the 4 independent networks gets exactly the gradient of its own loss."""
    for key in ("depth", "seg"):
        if key not in outputs or key not in batch:
            raise ValueError(f"wnet_loss: key {key!r} missing; outputs have {sorted(outputs)}, batch has {sorted(batch)}")
    check_pair(outputs["depth"], batch["depth"], name="wnet_loss")
    views = outputs["seg"].shape[1]
    seg = bce_dice_loss(outputs["seg"], batch["seg"])
    depth = _view_mean(F.mse_loss(outputs["depth"], batch["depth"].to(outputs["depth"].dtype), reduction="none"))
    return {"seg": seg, "depth": depth, "total": views * (seg + depth)}


LossFn = Callable[[dict[str, torch.Tensor], dict[str, torch.Tensor]], dict[str, torch.Tensor]]
# name → loss(outputs, batch) returning at least "seg", "depth" and "total".
LOSSES: dict[str, LossFn] = {
    "paper": partial(multitask_loss, convention="paper"),
    "code": partial(multitask_loss, convention="code"),
    "wnet": wnet_loss,
    "paper_classmean": paper_classmean_loss,
}


def get_loss(name: str) -> LossFn:
    """The training loss registered as ``name``; unknown names raise a KeyError listing the valid ones."""
    try:
        return LOSSES[name]
    except KeyError:
        raise KeyError(f"unknown loss {name!r}; valid names: {', '.join(LOSSES)}") from None

"""The class-mean Dice arm ("paper_classmean"): hand-worked values against the joint Dice."""

import pytest
import torch

from rgbdvs.losses import class_mean_dice_loss, dice_loss, get_loss, huber_loss, bce_loss

EPS = 1e-7


def _seg(*views):
    """Per view, per class, a 2×2 list → (B=1, V, C, 2, 2) float64."""
    return torch.tensor(views, dtype=torch.float64).reshape(1, len(views), len(views[0]), 2, 2)


# View 0: class 0 (big) predicted perfectly on 3 pixels; class 1 (thin, 1 pixel) missed.
# View 1: p = 0.5 everywhere; class 0 on the top row, class 1 absent.
P = _seg([[[1, 1], [1, 0]], [[0, 0], [0, 0]]], [[[.5, .5], [.5, .5]], [[.5, .5], [.5, .5]]])
Y = _seg([[[1, 1], [1, 0]], [[0, 0], [0, 1]]], [[[1, 1], [0, 0]], [[0, 0], [0, 0]]])


def test_class_mean_dice_hand_worked():
    # view 0: class 0 → 1 − (6+ε)/(6+ε) = 0; class 1 → 1 − ε/(1+ε) ≈ 1; mean 0.5
    # view 1: class 0 → 1 − (2+ε)/(4+ε) ≈ 0.5; class 1 → 1 − ε/(2+ε) ≈ 1; mean 0.75
    view0 = (0.0 + (1 - EPS / (1 + EPS))) / 2
    view1 = ((1 - (2 + EPS) / (4 + EPS)) + (1 - EPS / (2 + EPS))) / 2
    assert class_mean_dice_loss(P, Y).item() == pytest.approx((view0 + view1) / 2, abs=1e-12)
    # The paper's joint Dice on view 0: 1 − 6/7 — the missed thin class costs 1/7, not 1/2.
    joint0 = dice_loss(P[:, :1], Y[:, :1]).item()
    assert joint0 == pytest.approx(1 - (6 + EPS) / (7 + EPS), abs=1e-12)
    assert class_mean_dice_loss(P[:, :1], Y[:, :1]).item() == pytest.approx(view0, abs=1e-12)


def test_paper_classmean_total_is_bce_plus_class_mean_dice_plus_1_5_huber():
    depth_p, depth_y = torch.full((1, 2, 1, 2, 2), 0.2, dtype=torch.float64), torch.zeros(1, 2, 1, 2, 2, dtype=torch.float64)
    pred = P.clamp(0.01, 0.99)
    out = get_loss("paper_classmean")({"seg": pred, "depth": depth_p}, {"seg": Y, "depth": depth_y})
    expected = bce_loss(pred, Y) + class_mean_dice_loss(pred, Y) + 1.5 * huber_loss(depth_p, depth_y)
    torch.testing.assert_close(out["total"], expected)
    torch.testing.assert_close(out["dice"], class_mean_dice_loss(pred, Y))
    assert huber_loss(depth_p, depth_y).item() == pytest.approx(0.5 * 0.2 ** 2)  # |d| < α = 0.5

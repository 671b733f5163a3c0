"""Tests of rgbdvs.losses: hand-worked values of Eqs. 2–6 and the paper/code conventions."""

import math

import pytest
import torch
import torch.nn.functional as F

from rgbdvs.losses import (
    CONVENTIONS,
    LOSSES,
    get_loss,
    bce_dice_loss,
    bce_loss,
    dice_loss,
    huber_loss,
    multitask_loss,
    smooth_l1_depth_loss,
)

EPS = 1e-7


def _views(*views):
    """Per-view 2×2 lists → (B=1, V, C=1, 2, 2) float64 tensor."""
    return torch.tensor(views, dtype=torch.float64).reshape(1, len(views), 1, 2, 2)


# B=1, V=2, one 2×2 channel.
#   view 0: p = 0.5 everywhere, y = [1, 1, 0, 0]
#   view 1: p = [0.9, 0.1, 0.9, 0.1], y = [1, 0, 0, 0]
SEG_P = _views([[0.5, 0.5], [0.5, 0.5]], [[0.9, 0.1], [0.9, 0.1]])
SEG_Y = _views([[1, 1], [0, 0]], [[1, 0], [0, 0]])


def test_bce_known_value():
    # view 0: −ln 0.5 = 0.693147 at every pixel.
    # view 1: −ln 0.9 (three pixels right) and −ln 0.1 (pixel 3 wrong):
    #         (3·0.105361 + 2.302585)/4 = 0.654667.     mean = (0.693147 + 0.654667)/2
    v0 = math.log(2)
    v1 = (3 * -math.log(0.9) - math.log(0.1)) / 4
    assert bce_loss(SEG_P, SEG_Y).item() == pytest.approx((v0 + v1) / 2, rel=1e-12)
    assert (v0 + v1) / 2 == pytest.approx(0.673907, abs=1e-6)


def test_dice_known_value_is_per_view():
    # view 0: Σp·y = 1.0, Σp + Σy = 2 + 2 → 1 − (2 + ε)/(4 + ε) ≈ 0.5
    # view 1: Σp·y = 0.9, Σp + Σy = 2 + 1 → 1 − (1.8 + ε)/(3 + ε) ≈ 0.4     mean ≈ 0.45
    # (one Dice over both views would be 1 − 3.8/7 = 0.457: the per-view mean differs)
    expected = ((1 - (2 + EPS) / (4 + EPS)) + (1 - (1.8 + EPS) / (3 + EPS))) / 2
    assert dice_loss(SEG_P, SEG_Y).item() == pytest.approx(expected, rel=1e-12)
    assert expected == pytest.approx(0.45, abs=1e-7)
    assert bce_dice_loss(SEG_P, SEG_Y).item() == pytest.approx(
        bce_loss(SEG_P, SEG_Y).item() + expected, rel=1e-12
    )


def test_dice_sums_over_the_whole_batch_of_a_view():
    # B=2, V=1: sample 0 perfect (p = y = [1,0,0,0]), sample 1 all wrong (p = [0,1,0,0], y = 0).
    # Batch-wide: Σp·y = 1, Σp + Σy = 2 + 1 → 1 − (2 + ε)/(3 + ε) ≈ 1/3
    # (a per-sample mean would be (0 + 1)/2 = 0.5).
    p = torch.tensor([[1.0, 0, 0, 0], [0, 1.0, 0, 0]]).reshape(2, 1, 1, 2, 2)
    y = torch.tensor([[1.0, 0, 0, 0], [0, 0, 0, 0]]).reshape(2, 1, 1, 2, 2)
    assert dice_loss(p, y).item() == pytest.approx(1 - (2 + EPS) / (3 + EPS), rel=1e-6)


def test_dice_of_empty_prediction_and_target_is_zero():
    z = torch.zeros(1, 2, 6, 2, 2)
    assert dice_loss(z, z).item() == pytest.approx(0.0)  # 1 − ε/ε


# Depth, B=1, V=2: view 0 differences d = [0.2, −0.4, 0.6, −1.0], view 1 d = 0.
#   z = 0.5·0.04 = 0.02, 0.5·0.16 = 0.08, 0.5·(0.6 − 0.25) = 0.175, 0.5·(1.0 − 0.25) = 0.375
#   view 0 mean = 0.65/4 = 0.1625, view 1 = 0 → Huber = 0.08125
DEPTH_Y = _views([[0.5, 0.5], [0.2, 1.0]], [[0.3, 0.3], [0.3, 0.3]])
DEPTH_P = DEPTH_Y + _views([[0.2, -0.4], [0.6, -1.0]], [[0, 0], [0, 0]])


def test_huber_known_value():
    assert huber_loss(DEPTH_P, DEPTH_Y).item() == pytest.approx(0.08125, rel=1e-12)


def test_huber_boundary_is_continuous():
    # |d| = α = 0.5 takes the linear branch: 0.5·(0.5 − 0.25) = 0.125 = 0.5·0.5², both branches agree.
    y = torch.zeros(1, 1, 1, 1, 1, dtype=torch.float64)
    assert huber_loss(y + 0.5, y).item() == pytest.approx(0.125)


def test_huber_equals_torch_huber_and_half_smooth_l1():
    g = torch.Generator().manual_seed(0)
    p = torch.rand(2, 4, 1, 5, 5, generator=g) * 2
    y = torch.rand(2, 4, 1, 5, 5, generator=g)
    h = huber_loss(p, y)
    torch.testing.assert_close(h, torch.nn.HuberLoss(delta=0.5)(p, y))
    torch.testing.assert_close(h, 0.5 * F.smooth_l1_loss(p, y, beta=0.5))
    torch.testing.assert_close(smooth_l1_depth_loss(p, y), 2 * h)


def _outputs_and_batch(seed=0):
    g = torch.Generator().manual_seed(seed)
    outputs = {
        "depth": torch.rand(2, 4, 1, 4, 4, generator=g),
        "seg": torch.rand(2, 4, 6, 4, 4, generator=g).clamp(0.01, 0.99),
    }
    batch = {
        "depth": torch.rand(2, 4, 1, 4, 4, generator=g),
        "seg": (torch.rand(2, 4, 6, 4, 4, generator=g) > 0.7).float(),
    }
    return outputs, batch


def test_multitask_paper_convention():
    outputs, batch = _outputs_and_batch()
    out = multitask_loss(outputs, batch)
    seg = bce_dice_loss(outputs["seg"], batch["seg"])
    hub = huber_loss(outputs["depth"], batch["depth"])
    assert set(out) == {"bce", "dice", "seg", "depth", "total"}
    torch.testing.assert_close(out["seg"], seg)
    torch.testing.assert_close(out["depth"], hub)
    torch.testing.assert_close(out["total"], seg + 1.5 * hub)


def test_multitask_code_convention_is_seg_plus_two_huber():
    outputs, batch = _outputs_and_batch()
    out = multitask_loss(outputs, batch, convention="code")
    seg = bce_dice_loss(outputs["seg"], batch["seg"])
    hub = huber_loss(outputs["depth"], batch["depth"])
    torch.testing.assert_close(out["depth"], 2 * hub)  # smooth_l1(beta=0.5) reported as is
    torch.testing.assert_close(out["total"], seg + 2 * hub)


@pytest.mark.parametrize("convention", CONVENTIONS)
def test_registered_loss_matches_function_and_backpropagates(convention):
    outputs, batch = _outputs_and_batch(seed=1)
    outputs = {k: v.clone().requires_grad_(True) for k, v in outputs.items()}
    out = get_loss(convention)(outputs, batch)
    torch.testing.assert_close(out["total"], multitask_loss(outputs, batch, convention)["total"])
    out["total"].backward()
    assert all(v.grad is not None and torch.isfinite(v.grad).all() for v in outputs.values())


def test_wnet_loss_is_views_times_seg_plus_mse():
    outputs, batch = _outputs_and_batch(seed=2)
    out = get_loss("wnet")(outputs, batch)
    mse = ((outputs["depth"] - batch["depth"]) ** 2).mean()  # equal-sized views: view mean = global mean
    torch.testing.assert_close(out["depth"], mse)
    torch.testing.assert_close(out["total"], 4 * (bce_dice_loss(outputs["seg"], batch["seg"]) + mse))


def test_every_training_loss_is_registered_once():
    assert set(LOSSES) == {"paper", "code", "wnet", "paper_classmean"}
    with pytest.raises(KeyError, match="paper, code, wnet"):
        get_loss("mine")


def test_perfect_prediction_losses():
    y = torch.zeros(1, 4, 6, 2, 2)
    y[:, :, 1] = 1.0  # all road
    d = torch.full((1, 4, 1, 2, 2), 0.3)
    out = multitask_loss({"seg": y, "depth": d}, {"seg": y, "depth": d})
    assert out["bce"].item() == pytest.approx(0.0)
    assert out["dice"].item() == pytest.approx(0.0, abs=1e-6)
    assert out["total"].item() == pytest.approx(0.0, abs=1e-6)


def test_unknown_convention_lists_valid_ones():
    outputs, batch = _outputs_and_batch()
    with pytest.raises(ValueError, match="valid: paper, code"):
        multitask_loss(outputs, batch, convention="mine")


@pytest.mark.parametrize("fn", [bce_loss, dice_loss, bce_dice_loss, huber_loss])
def test_shape_errors(fn):
    a = torch.rand(1, 4, 6, 2, 2)
    with pytest.raises(ValueError, match=r"\(1, 4, 6, 2, 2\) differs from target shape \(1, 4, 6, 2, 3\)"):
        fn(a, torch.rand(1, 4, 6, 2, 3))
    with pytest.raises(ValueError, match=r"\(B, V, C, H, W\).*\(4, 6, 2, 2\)"):
        fn(a[0], a[0])


def test_missing_key_error():
    outputs, batch = _outputs_and_batch()
    del outputs["depth"]
    with pytest.raises(ValueError, match="'depth' missing"):
        multitask_loss(outputs, batch)

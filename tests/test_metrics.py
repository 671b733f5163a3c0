"""Tests of rgbdvs.metrics: hand-worked IoU/MAE/TM (Eqs. 8–10) and the epoch accumulator."""

import math

import pytest
import torch

from rgbdvs.metrics import (
    REDUCTIONS,
    MetricAccumulator,
    iou,
    mae,
    per_class_iou,
    per_sample_metrics,
    total_metric,
)


def _views(*views):
    """Per-view 2×2 lists → (B=1, V, C=1, 2, 2) float32 tensor."""
    return torch.tensor(views, dtype=torch.float32).reshape(1, len(views), 1, 2, 2)


# B=1, V=2, one class, 2×2.
#   view 0: p = [0.9, 0.2, 0.7, 0.4] → on {0, 2};  y on {0}  → ∩ = 1, ∪ = 2 → 0.5
#   view 1: p = [0.8, 0.1, 0.1, 0.6] → on {0, 3};  y on {0, 3} → 1.0      IoU = 0.75
SEG_P = _views([[0.9, 0.2], [0.7, 0.4]], [[0.8, 0.1], [0.1, 0.6]])
SEG_Y = _views([[1, 0], [0, 0]], [[1, 0], [0, 1]])
# Depth: view 0 |d| = [0.1, 0.2, 0.3, 0.4] → 0.25; view 1 |d| = 0 → MAE = 0.125
DEPTH_Y = _views([[0.5, 0.5], [0.5, 0.5]], [[0.2, 0.4], [0.6, 0.8]])
DEPTH_P = DEPTH_Y + _views([[0.1, -0.2], [0.3, -0.4]], [[0, 0], [0, 0]])


def test_iou_known_value():
    assert iou(SEG_P, SEG_Y).item() == pytest.approx(0.75)


def test_iou_threshold_is_strict():
    # 0.5 itself is not "on" (authors: Yp > 0.5): p = 0.5 everywhere → nothing predicted.
    # view 0: ∩ = 0, ∪ = |y| = 1 → 0; view 1: ∩ = 0, ∪ = 2 → 0.
    assert iou(torch.full_like(SEG_P, 0.5), SEG_Y).item() == 0.0
    assert iou(SEG_P, SEG_Y, threshold=0.05).item() == pytest.approx((1 / 4 + 2 / 4) / 2)


def test_iou_of_empty_view_is_one():
    # view 0 empty in both → 1.0 (nothing to find, nothing found); view 1 as above → 1.0
    p, y = SEG_P.clone(), SEG_Y.clone()
    p[:, 0], y[:, 0] = 0.0, 0.0
    assert iou(p, y).item() == 1.0
    # empty target but a false positive → 0 for that view: (0 + 1)/2
    p[:, 0, 0, 0, 0] = 0.9
    assert iou(p, y).item() == pytest.approx(0.5)


def test_iou_is_one_ratio_per_view_not_per_sample():
    # B=2, V=1: sample 0 ∩ = 1, ∪ = 1; sample 1 ∩ = 0, ∪ = 3 → batch-wide 1/4 (per-sample mean: 0.5)
    p = torch.tensor([[1.0, 0, 0, 0], [1.0, 1.0, 1.0, 0]]).reshape(2, 1, 1, 2, 2)
    y = torch.tensor([[1.0, 0, 0, 0], [0, 0, 0, 0]]).reshape(2, 1, 1, 2, 2)
    assert iou(p, y).item() == pytest.approx(0.25)


def test_per_class_iou():
    # B=1, V=2, 3 classes, 1×2 pixels.
    # class 0: perfect in both views → 2/2 = 1; class 1: ∩ = 1, ∪ = 2 → 0.5; class 2: never → NaN
    y = torch.zeros(1, 2, 3, 1, 2)
    y[:, :, 0, 0, 0] = 1
    y[:, 0, 1, 0, 0] = 1
    p = y.clone()
    p[:, 1, 1, 0, 1] = 0.9  # a false positive of class 1 in view 1
    got = per_class_iou(p, y)
    assert got.shape == (3,)
    assert got[0].item() == 1.0 and got[1].item() == pytest.approx(0.5) and math.isnan(got[2].item())


def test_mae_and_tm_known_values():
    m = mae(DEPTH_P, DEPTH_Y)
    assert m.item() == pytest.approx(0.125, abs=1e-7)
    # TM = 0.125 + (1 − 0.75) = 0.375
    assert total_metric(m, iou(SEG_P, SEG_Y)).item() == pytest.approx(0.375, abs=1e-7)
    assert total_metric(0.1, 0.8) == pytest.approx(0.3)


def test_perfect_prediction():
    y = (torch.rand(2, 4, 6, 3, 3, generator=torch.Generator().manual_seed(0)) > 0.5).float()
    d = torch.rand(2, 4, 1, 3, 3)
    assert iou(y, y).item() == 1.0
    assert mae(d, d).item() == 0.0
    assert total_metric(mae(d, d), iou(y, y)).item() == 0.0
    s = per_sample_metrics({"depth": d, "seg": y}, {"depth": d, "seg": y})
    assert torch.equal(s["tm"], torch.zeros(2, dtype=torch.float64))


def test_per_sample_metrics_scores_each_sample_alone():
    # Sample 0 is the hand case (MAE 0.125, IoU 0.75, TM 0.375); sample 1 perfect (0, 1, 0).
    outputs = {"depth": torch.cat([DEPTH_P, DEPTH_Y]), "seg": torch.cat([SEG_P, SEG_Y])}
    batch = {"depth": torch.cat([DEPTH_Y, DEPTH_Y]), "seg": torch.cat([SEG_Y, SEG_Y])}
    s = per_sample_metrics(outputs, batch)
    assert set(s) == {"mae", "iou", "tm"} and all(v.shape == (2,) for v in s.values())
    torch.testing.assert_close(s["mae"], torch.tensor([0.125, 0.0], dtype=torch.float64))
    torch.testing.assert_close(s["iou"], torch.tensor([0.75, 1.0], dtype=torch.float64))
    torch.testing.assert_close(s["tm"], torch.tensor([0.375, 0.0], dtype=torch.float64))


def _random_pair(b, seed):
    g = torch.Generator().manual_seed(seed)
    outputs = {"depth": torch.rand(b, 4, 1, 3, 3, generator=g), "seg": torch.rand(b, 4, 6, 3, 3, generator=g)}
    batch = {
        "depth": torch.rand(b, 4, 1, 3, 3, generator=g),
        "seg": (torch.rand(b, 4, 6, 3, 3, generator=g) > 0.6).float(),
    }
    return outputs, batch


def test_exact_accumulator_equals_metric_on_concatenation():
    parts = [_random_pair(b, seed) for seed, b in enumerate((1, 2, 3))]
    acc = MetricAccumulator("exact")
    for outputs, batch in parts:
        acc.update(outputs, batch)
    cat = {k: torch.cat([outputs[k] for outputs, _ in parts]) for k in ("depth", "seg")}
    cat_y = {k: torch.cat([batch[k] for _, batch in parts]) for k in ("depth", "seg")}
    got = acc.compute()
    assert got["mae"] == pytest.approx(mae(cat["depth"], cat_y["depth"]).item(), rel=1e-12)
    assert got["iou"] == pytest.approx(iou(cat["seg"], cat_y["seg"]).item(), rel=1e-12)
    assert got["tm"] == pytest.approx(got["mae"] + 1 - got["iou"], rel=1e-12)
    assert acc.n_batches == 3 and acc.n_samples == 6


def test_batch_mean_accumulator_is_mean_of_batch_values():
    parts = [_random_pair(b, seed) for seed, b in enumerate((1, 2, 3))]
    acc = MetricAccumulator()  # "batch_mean" by default
    for outputs, batch in parts:
        acc.update(outputs, batch)
    m = sum(mae(o["depth"], b["depth"]).item() for o, b in parts) / 3
    i = sum(iou(o["seg"], b["seg"]).item() for o, b in parts) / 3
    got = acc.compute()
    assert got["mae"] == pytest.approx(m, rel=1e-12) and got["iou"] == pytest.approx(i, rel=1e-12)


def test_reductions_differ_on_uneven_batches():
    # V=1, one class, 2×2, every target all ones.
    # batch 1 (B=1): seg all wrong (∩ 0, ∪ 4 → IoU 0), depth off by 1 (MAE 1)
    # batch 2 (B=3): perfect (IoU 1, MAE 0)
    # batch_mean: IoU (0 + 1)/2 = 0.5, MAE 0.5, TM 1.0
    # exact:      IoU 12/16 = 0.75,   MAE 4/16 = 0.25, TM 0.5
    ones1, ones3 = torch.ones(1, 1, 1, 2, 2), torch.ones(3, 1, 1, 2, 2)
    batches = [
        ({"seg": torch.zeros_like(ones1), "depth": torch.zeros_like(ones1)}, {"seg": ones1, "depth": ones1}),
        ({"seg": ones3, "depth": ones3}, {"seg": ones3, "depth": ones3}),
    ]
    expected = {"batch_mean": (0.5, 0.5, 1.0), "exact": (0.75, 0.25, 0.5)}
    for reduction in REDUCTIONS:
        acc = MetricAccumulator(reduction)
        for outputs, batch in batches:
            acc.update(outputs, batch)
        got = acc.compute()
        assert (got["iou"], got["mae"], got["tm"]) == pytest.approx(expected[reduction])


@pytest.mark.parametrize("reduction, expected", [("batch_mean", (1.0 + 3.0) / 2), ("exact", (1 * 1.0 + 3 * 3.0) / 4)])
def test_accumulator_averages_losses(reduction, expected):
    acc = MetricAccumulator(reduction)
    for b, loss in ((1, 1.0), (3, 3.0)):
        outputs, batch = _random_pair(b, seed=b)
        acc.update(outputs, batch, losses={"total": torch.tensor(loss), "seg": loss / 2})
    got = acc.compute()
    assert got["total"] == pytest.approx(expected) and got["seg"] == pytest.approx(expected / 2)


def test_accumulator_reset():
    acc = MetricAccumulator("exact")
    acc.update(*_random_pair(2, seed=0))
    acc.reset()
    with pytest.raises(ValueError, match="no batches"):
        acc.compute()


def test_accumulator_errors():
    with pytest.raises(ValueError, match="valid: batch_mean, exact"):
        MetricAccumulator("median")
    acc = MetricAccumulator("exact")
    acc.update(*_random_pair(1, seed=0))
    outputs, batch = _random_pair(1, seed=1)
    with pytest.raises(ValueError, match="3 views, earlier batches had 4"):
        acc.update({k: v[:, :3] for k, v in outputs.items()}, {k: v[:, :3] for k, v in batch.items()})
    with pytest.raises(ValueError, match=r"\['iou'\] clash with metric names"):
        acc.update(outputs, batch, losses={"iou": 0.0})
    assert acc.n_batches == 1  # refused updates leave no trace


@pytest.mark.parametrize("fn", [iou, mae, per_class_iou])
def test_shape_errors(fn):
    with pytest.raises(ValueError, match=r"\(1, 2, 1, 2, 2\) differs from target shape \(1, 2, 1, 2, 3\)"):
        fn(torch.rand(1, 2, 1, 2, 2), torch.rand(1, 2, 1, 2, 3))
    with pytest.raises(ValueError, match=r"\(B, V, C, H, W\)"):
        fn(torch.rand(2, 1, 2, 2), torch.rand(2, 1, 2, 2))

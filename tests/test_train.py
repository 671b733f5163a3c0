"""Training: the paper's schedule on scripted TM sequences, bitwise resume, NaN guard.

Tiny stand-ins (``tests/standins.py``) keep this fast.
"""

from __future__ import annotations

import pandas as pd
import pytest
import torch
from standins import RandomSamples, TinyNet, tiny_config
from torch import nn

from rgbdvs.train import Schedule, TrainConfig, read_log, train

pytestmark = pytest.mark.usefixtures("tiny_model")  # conftest: "tiny" in the model registry


def run_schedule(tms, config: TrainConfig):
    """Feed a scripted validation-TM sequence to the training schedule; lr used per epoch."""
    optimizer = torch.optim.SGD([nn.Parameter(torch.zeros(1))], lr=config.lr, momentum=config.momentum)
    schedule = Schedule(optimizer, config)
    lrs, epoch = [], 0
    while not schedule.stop_reason(epoch) and epoch < len(tms):
        epoch += 1
        lrs.append(schedule.lr)
        schedule.step(tms[epoch - 1], epoch)
    return lrs, schedule.stop_reason(epoch)


def test_lr_halves_on_the_sixth_epoch_without_improvement_and_early_stop_after_35():
    # Best at epoch 1 (TM 1.0); epochs 2-7 are 6 without improvement (> patience 5), so the lr
    # halves after epoch 7 and epoch 8 runs at 0.05; again after 13 → 0.025 from epoch 14.
    # Epoch 14 improves (0.5) and resets the counters; then halvings after 20, 26, 32, 38, 44.
    # 35 epochs without improvement after epoch 14 → the last epoch is 49.
    tms = [1.0] * 13 + [0.5] * 100
    lrs, reason = run_schedule(tms, TrainConfig())
    expected = ([0.1] * 7 + [0.05] * 6 + [0.025] * 7 + [0.0125] * 6 + [0.00625] * 6 + [0.003125] * 6
                + [0.0015625] * 6 + [0.00078125] * 5)
    assert reason == "early_stop"
    assert len(lrs) == 49
    assert lrs == pytest.approx(expected, rel=1e-12)


def test_lr_never_goes_below_min_lr():
    # Halving every 6 epochs: 0.1·0.5^13 ≈ 1.22e-5 from epoch 80; the 14th cut would give
    # 6.1e-6, so it is clamped to min_lr 1e-5 from epoch 86 on.
    lrs, _ = run_schedule([1.0] * 120, TrainConfig(early_stop_patience=1000))
    assert lrs[79] == pytest.approx(0.1 * 0.5**13)
    assert lrs[85] == pytest.approx(1e-5) and lrs[84] == pytest.approx(0.1 * 0.5**13)
    assert min(lrs) == pytest.approx(1e-5) and lrs[-1] == pytest.approx(1e-5)


def test_small_improvements_below_torch_threshold_still_count_for_early_stopping():
    # A 1e-6 relative drop is "no improvement" for ReduceLROnPlateau (threshold 1e-4) but a new
    # best for early stopping and checkpoint selection, which compare strictly.
    tms = [1.0 - 1e-6 * e for e in range(60)]
    lrs, reason = run_schedule(tms, TrainConfig())
    assert reason == "" and len(lrs) == 60
    assert lrs[7] == pytest.approx(0.05)


def test_max_epochs_caps_training():
    lrs, reason = run_schedule([1.0 / (e + 1) for e in range(10)], TrainConfig(max_epochs=4))
    assert reason == "max_epochs" and len(lrs) == 4


def _weights(path):
    return torch.load(path, weights_only=True)["model"]


def test_interrupted_run_resumes_to_bitwise_identical_weights_and_log(tmp_path):
    train_set, val_set = RandomSamples(10, seed=1), RandomSamples(4, seed=2)
    full = train(tiny_config(max_epochs=4), train_set, val_set, tmp_path / "full")

    # Interrupt by a cap, then by an exception from the epoch callback; continue to 4 epochs.
    part = tmp_path / "part"
    train(tiny_config(max_epochs=1), train_set, val_set, part)

    def crash(row):
        if row["epoch"] == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(tiny_config(max_epochs=4), train_set, val_set, part, on_epoch_end=crash)
    resumed = train(tiny_config(max_epochs=4), train_set, val_set, part)

    assert resumed.epochs == full.epochs == 4 and resumed.stop_reason == "max_epochs"
    for name in ("last.pt", "best.pt"):
        a, b = _weights(tmp_path / "full" / name), _weights(part / name)
        assert a.keys() == b.keys()
        for key in a:
            assert torch.equal(a[key], b[key]), f"{name}: {key} differs after resuming"
    pd.testing.assert_frame_equal(full.log.drop(columns="seconds"), resumed.log.drop(columns="seconds"))
    pd.testing.assert_frame_equal(read_log(part / "log.csv").drop(columns="seconds"),
                                  read_log(tmp_path / "full" / "log.csv").drop(columns="seconds"))


def test_log_has_every_column_and_best_flags_follow_val_tm(tmp_path):
    result = train(tiny_config(max_epochs=3), RandomSamples(8), RandomSamples(4, seed=3), tmp_path)
    log = read_log(tmp_path / "log.csv")
    for phase in ("train", "val"):
        for key in ("seg", "depth", "total", "mae", "iou", "tm"):
            assert f"{phase}_{key}" in log
    assert {"epoch", "lr", "seconds", "best", "epochs_since_best"} <= set(log)
    assert log["epoch"].tolist() == [1, 2, 3]
    assert result.best_epoch == int(log.loc[log["val_tm"].idxmin(), "epoch"])
    assert torch.load(tmp_path / "best.pt", weights_only=True)["epoch"] == result.best_epoch
    # TM = MAE + 1 − IoU in every logged row.
    assert ((log["val_tm"] - (log["val_mae"] + 1 - log["val_iou"])).abs() < 1e-12).all()


def test_resume_with_another_configuration_is_refused(tmp_path):
    train(tiny_config(max_epochs=1), RandomSamples(4), RandomSamples(4), tmp_path)
    with pytest.raises(ValueError, match="lr"):
        train(tiny_config(max_epochs=2, lr=0.01), RandomSamples(4), RandomSamples(4), tmp_path)


def test_nan_loss_stops_with_a_clear_error(tmp_path):
    config = tiny_config(model_options={"nan": True})
    with pytest.raises(RuntimeError, match=r"non-finite model output 'depth'.*epoch 1, batch 0, lr=0.1"):
        train(config, RandomSamples(4), RandomSamples(4), tmp_path)


def test_wnet_configuration_is_the_w_net_papers():
    config = TrainConfig.for_wnet(model_options={"width": 0.25})
    assert (config.optimizer, config.lr, config.batch_size, config.loss, config.plateau) == ("adam", 1e-4, 2, "wnet", False)
    assert config.early_stop_patience == 35 and config.model == "W-Net"


def test_a_wnet_recipes_model_options_add_to_the_callers():
    from rgbdvs.train import WNET_RECIPES

    config = TrainConfig.for_wnet("sgd-zerohead", model_options={"width": 0.25})
    assert config.model_options == {"width": 0.25, "zero_init_depth_head": True}
    assert (config.optimizer, config.lr, config.batch_size, config.plateau) == ("sgd", 0.1, 16, True)
    assert TrainConfig.for_wnet("sgd", model_options={"width": 0.25}).model_options == {"width": 0.25}
    assert WNET_RECIPES["sgd-zerohead"]["model_options"] == {"zero_init_depth_head": True}  # not mutated
    assert TrainConfig.for_wnet("sgd-zerohead", model_options={"zero_init_depth_head": False}).model_options == {
        "zero_init_depth_head": False}  # the caller's last


def test_wnet_loss_gives_each_view_exactly_its_own_gradient():
    # Summing (not averaging) the views' losses: the gradient reaching view k equals the gradient
    # of view k's loss computed alone, so each of the 4 independent W-Nets trains as if alone.
    from rgbdvs.losses import wnet_loss

    g = torch.Generator().manual_seed(0)
    outputs = {"depth": torch.rand(2, 4, 1, 4, 4, generator=g).requires_grad_(),
               "seg": torch.rand(2, 4, 6, 4, 4, generator=g).clamp(0.01, 0.99).requires_grad_()}
    batch = {"depth": torch.rand(2, 4, 1, 4, 4, generator=g), "seg": (torch.rand(2, 4, 6, 4, 4, generator=g) > 0.5).float()}
    wnet_loss(outputs, batch)["total"].backward()
    for k in range(4):
        alone = {key: v.detach()[:, k:k + 1].clone().requires_grad_() for key, v in outputs.items()}
        wnet_loss(alone, {key: v[:, k:k + 1] for key, v in batch.items()})["total"].backward()
        for key in outputs:
            torch.testing.assert_close(outputs[key].grad[:, k:k + 1], alone[key].grad, rtol=1e-6, atol=1e-9)

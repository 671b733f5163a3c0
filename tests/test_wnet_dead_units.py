"""The dead-unit count of a W-Net's last decoder steps: a channel forced dead is counted dead, a live one alive."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
import torch

from rgbdvs.models import build_model

_PATH = Path(__file__).resolve().parents[1] / "scripts" / "wnet_dead_units.py"
_spec = importlib.util.spec_from_file_location("wnet_dead_units", _PATH)
dead_units = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(dead_units)


def _model():
    torch.manual_seed(0)
    return build_model("W-Net", width=0.125, min_channels=4)


def test_a_channel_with_a_large_negative_bn_shift_is_dead_and_nothing_else_changes():
    model, rgb = _model(), torch.rand(2, 4, 3, 32, 32)
    before = dead_units.active_shares(model, rgb)
    last_bn = model.nets["left"].depth_net.decoder[-1][-2]  # the step's last BatchNorm, before its ReLU
    assert isinstance(last_bn, torch.nn.BatchNorm2d)
    with torch.no_grad():
        last_bn.bias[1] = -1e3  # channel 1: normalised input − 1000 < 0 everywhere
    after = dead_units.active_shares(model, rgb)
    assert set(after) == {(v, p) for v in ("front", "left", "right", "back") for p in ("seg_net", "depth_net")}
    assert before[("left", "depth_net")][1] > 0.01 and after[("left", "depth_net")][1] == 0
    changed = {key for key in after if not torch.equal(after[key], before[key])}
    assert changed == {("left", "depth_net")}
    assert torch.equal(torch.cat([after[("left", "depth_net")][:1], after[("left", "depth_net")][2:]]),
                       torch.cat([before[("left", "depth_net")][:1], before[("left", "depth_net")][2:]]))
    counts = {(r.view, r.unet): r.alive for r in dead_units.table(after, alive=0.01).itertuples()}
    reference = {(r.view, r.unet): r.alive for r in dead_units.table(before, alive=0.01).itertuples()}
    assert counts == {**reference, ("left", "depth"): reference[("left", "depth")] - 1}


def test_the_hooks_are_removed():
    model = _model()
    dead_units.active_shares(model, torch.rand(1, 4, 3, 32, 32))
    assert all(not net.depth_net.decoder[-1]._forward_hooks for net in model.nets.values())


def test_a_model_other_than_wnet_is_refused():
    with pytest.raises(TypeError, match="MultiViewNet"):
        dead_units.active_shares(build_model("A1"), torch.rand(1, 4, 3, 32, 32))

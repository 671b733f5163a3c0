"""Models: sizes, shapes, ranges, gradients, fast-vs-reference equivalence, input checks."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from rgbdvs.models import (
    MODEL_REGISTRY,
    MultiViewNet,
    MultiViewWNet,
    ReferenceMultiViewNet,
    build_model,
    count_macs,
    count_parameters,
    load_from_fast,
)
from rgbdvs.models.reference import group_slice, paired_parameters

MODALITIES = {"A0": ("rgb",), "A1": ("rgb", "dvs")}
SMALL_WNET = {"width": 0.0625}


def make_inputs(batch: int = 2, size: int = 32, *, seed: int = 0, dtype=torch.float32) -> dict[str, torch.Tensor]:
    generator = torch.Generator().manual_seed(seed)
    return {
        "rgb": torch.rand(batch, 4, 3, size, size, generator=generator, dtype=dtype),
        "dvs": (torch.rand(batch, 4, 2, size, size, generator=generator) > 0.9).to(dtype),
    }


def randomize_batchnorm(model: nn.Module, seed: int = 1) -> None:
    """Non-trivial BN statistics and affine parameters, so eval-mode checks mean something."""
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, nn.BatchNorm2d):
                n = m.num_features
                m.running_mean.copy_(0.1 * torch.randn(n, generator=generator))
                m.running_var.copy_(0.5 + torch.rand(n, generator=generator))
                m.weight.copy_(0.5 + torch.rand(n, generator=generator))
                m.bias.copy_(0.1 * torch.randn(n, generator=generator))


def fast_and_reference(name: str, *, dropout: float = 0.5) -> tuple[MultiViewNet, ReferenceMultiViewNet]:
    torch.manual_seed(0)
    fast = MultiViewNet(modalities=MODALITIES[name], dropout=dropout)
    randomize_batchnorm(fast)
    reference = ReferenceMultiViewNet(modalities=MODALITIES[name], dropout=dropout)
    load_from_fast(reference, fast)
    return fast, reference


def assert_close(actual: torch.Tensor, expected: torch.Tensor, what: str, rtol: float = 1e-5) -> None:
    scale = expected.abs().max().clamp_min(1e-12)
    error = (actual - expected).abs().max() / scale
    assert error < rtol, f"{what}: max error {error:.2e} of max |value| {scale:.3g}"


# --- sizes ---------------------------------------------------------------------------


@pytest.mark.parametrize("name, expected", [("A0", 1_351_260), ("A1", 1_816_860)])
def test_parameter_counts_match_the_authors(name, expected):
    assert count_parameters(build_model(name)) == expected
    assert count_parameters(ReferenceMultiViewNet(modalities=MODALITIES[name])) == expected


def test_macs_fast_equals_reference_and_near_spec():
    inputs = make_inputs(batch=1, size=64)  # MACs scale with H·W: ×4 gives 128×128
    for name, spec in (("A0", 1.255e9), ("A1", 1.707e9)):
        fast = count_macs(build_model(name), inputs)
        assert fast == count_macs(ReferenceMultiViewNet(modalities=MODALITIES[name]), inputs)
        assert abs(4 * fast - spec) / spec < 0.03  # convs only (1.231 G, 1.679 G)


def test_count_macs_of_a_grouped_conv():
    conv = nn.Conv2d(8, 12, 3, padding=1, groups=4)
    assert count_macs(conv, torch.rand(1, 8, 5, 5)) == 12 * 25 * 2 * 9


# --- shapes, ranges, gradients --------------------------------------------------------


@pytest.mark.parametrize("name", ["A0", "A1", "W-Net"])
def test_output_shapes_and_ranges(name):
    options = SMALL_WNET if name == "W-Net" else {}
    model = build_model(name, **options).eval()
    with torch.no_grad():
        out = model(make_inputs(batch=1))
    assert out["depth"].shape == (1, 4, 1, 32, 32)
    assert out["seg"].shape == (1, 4, 6, 32, 32)
    assert out["depth"].dtype == torch.float32
    assert ((out["seg"] >= 0) & (out["seg"] <= 1)).all()
    if name != "W-Net":  # W-Net's depth has no final activation (its paper)
        assert (out["depth"] >= 0).all()


@pytest.mark.parametrize("name", ["A0", "A1", "W-Net"])
def test_gradients_reach_every_parameter(name):
    options = SMALL_WNET if name == "W-Net" else {"dropout": 0.0}
    model = build_model(name, **options).train()
    out = model(make_inputs())
    # seg near 0.5 everywhere has gradient; depth through ReLU needs some positive units
    (out["seg"].sum() + out["depth"].sum()).backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]
    assert not missing, f"no gradient reaches {missing[:5]}"


# --- fast model ≡ per-view reference -------------------------------------------------


@pytest.mark.parametrize("name", ["A0", "A1"])
def test_fast_equals_reference_in_eval(name):
    fast, reference = fast_and_reference(name)
    inputs = make_inputs()
    with torch.no_grad():
        got, expected = fast.eval()(inputs), reference.eval()(inputs)
    for task in expected:
        assert_close(got[task], expected[task], f"{name} eval {task}")


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("name", ["A0", "A1"])
def test_fast_equals_reference_in_train_outputs_and_gradients(name, dtype):
    """Train mode, dropout off: BN on batch statistics; outputs, gradients and running stats.

    Batch statistics of the 2×2 neck (32 px input, batch 2) make the network ill-conditioned,
    so float32 rounding grows to ~1e-5 in outputs and ~1e-3 in some gradients (eval mode
    agrees to ~1e-7). float64 shows the two compute the same function to ~1e-12; float32
    is then checked with tolerances that catch any real (layout) mistake.
    """
    fast, reference = fast_and_reference(name, dropout=0.0)
    fast, reference = fast.to(dtype), reference.to(dtype)
    rtol = {torch.float64: 1e-9, torch.float32: 1e-4}[dtype]
    inputs = make_inputs(dtype=dtype)
    got, expected = fast.train()(inputs), reference.train()(inputs)
    for task in expected:
        assert_close(got[task], expected[task], f"{name} train {task}", rtol=rtol)
    weights = {t: torch.rand(expected[t].shape, generator=torch.Generator().manual_seed(3), dtype=dtype) for t in expected}
    sum((got[t] * weights[t]).sum() for t in got).backward()
    sum((expected[t] * weights[t]).sum() for t in expected).backward()
    grad_scale = max(p.grad.abs().max() for p in reference.parameters())
    for label, ref_tensor, fast_tensor, group, groups in paired_parameters(reference, fast):
        if isinstance(ref_tensor, nn.Parameter):
            # relative to the largest gradient: a conv bias before train-mode BN has a
            # gradient that is 0 up to rounding
            error = (group_slice(fast_tensor.grad, group, groups) - ref_tensor.grad).abs().max() / grad_scale
            assert error < 10 * rtol, f"grad {label}: error {error:.2e} of the largest gradient {grad_scale:.3g}"
        else:  # BN running statistics were updated alike
            assert_close(group_slice(fast_tensor, group, groups).double(), ref_tensor.double(), label, rtol=rtol)


def test_reference_runs_in_float64():
    fast, reference = fast_and_reference("A1")
    reference = reference.double().eval()
    with torch.no_grad():
        out = reference(make_inputs(batch=1, size=16, dtype=torch.float64))
    assert out["seg"].dtype == torch.float64
    assert torch.isfinite(out["depth"]).all()


# --- inputs and registry ---------------------------------------------------------------


@pytest.mark.parametrize("model_class", [MultiViewNet, ReferenceMultiViewNet])
def test_size_not_multiple_of_16_raises(model_class):
    model = model_class(modalities=("rgb",))
    with pytest.raises(ValueError, match=r"\(1, 4, 3, 24, 32\)"):
        model({"rgb": torch.rand(1, 4, 3, 24, 32)})


def test_wnet_size_not_multiple_of_32_raises():
    with pytest.raises(ValueError, match="multiples of 32"):
        build_model("W-Net", **SMALL_WNET)({"rgb": torch.rand(1, 4, 3, 48, 48)})


def test_missing_modality_and_wrong_channels_are_named():
    model = build_model("A1")
    with pytest.raises(KeyError, match="dvs"):
        model({"rgb": torch.rand(1, 4, 3, 16, 16)})
    with pytest.raises(ValueError, match=r"inputs\['dvs'\].*\(1, 4, 3, 16, 16\)"):
        model({"rgb": torch.rand(1, 4, 3, 16, 16), "dvs": torch.rand(1, 4, 3, 16, 16)})


def test_a0_ignores_dvs():
    model = build_model("A0").eval()
    inputs = make_inputs(batch=1, size=16)
    with torch.no_grad():
        with_dvs = model(inputs)
        without = model({"rgb": inputs["rgb"]})
    assert torch.equal(with_dvs["seg"], without["seg"])


def test_build_model_unknown_name_lists_valid_names():
    with pytest.raises(KeyError) as error:
        build_model("A2")
    for name in MODEL_REGISTRY:
        assert name in str(error.value)


def test_build_model_dtype_default_and_option():
    assert next(build_model("A1").parameters()).dtype == torch.float32
    assert next(build_model("A0", dtype=torch.float64).parameters()).dtype == torch.float64
    assert build_model("A1", dropout=0.2).dropout.p == 0.2


@pytest.mark.parametrize("floor, decoder", [(1, (32, 16, 8, 4, 2)), (8, (32, 16, 8, 8, 8)), (16, (32, 16, 16, 16, 16))])
def test_wnet_min_channels_floors_the_scaled_widths(floor, decoder):
    net = build_model("W-Net", width=0.125, min_channels=floor).nets["front"]
    for unet in (net.seg_net, net.depth_net):
        assert tuple(block.out_channels for block in unet.decoder) == decoder
        assert unet.encoder.out_channels == tuple(max(floor, c) for c in (8, 8, 16, 32, 64))
        assert unet.head.in_channels == decoder[-1]
    out = build_model("W-Net", width=0.125, min_channels=floor).eval()({"rgb": torch.rand(1, 4, 3, 32, 32)})
    assert out["depth"].shape == (1, 4, 1, 32, 32) and out["seg"].shape == (1, 4, 6, 32, 32)


def test_wnet_min_channels_1_is_plain_scaling():
    torch.manual_seed(0)
    plain = build_model("W-Net", width=0.125)
    torch.manual_seed(0)
    floored = build_model("W-Net", width=0.125, min_channels=1)
    assert {k: v.shape for k, v in plain.state_dict().items()} == {k: v.shape for k, v in floored.state_dict().items()}
    assert all(torch.equal(a, b) for a, b in zip(plain.state_dict().values(), floored.state_dict().values()))
    assert "min_channels" not in repr(plain) and "min_channels=8" in repr(build_model("W-Net", width=0.125,
                                                                                       min_channels=8))


def test_wnet_zero_init_residual_starts_every_residual_block_as_its_shortcut():
    from rgbdvs.models.wnet import BasicBlock

    model = build_model("W-Net", width=0.125, zero_init_residual=True).eval()
    blocks = [m for m in model.modules() if isinstance(m, BasicBlock)]
    assert len(blocks) == 4 * 2 * 16  # views × U-Nets × ResNet-34's blocks
    x = torch.rand(2, blocks[1].conv1.in_channels, 8, 8)
    with torch.no_grad():
        assert torch.equal(blocks[1](x), torch.relu(blocks[1].shortcut(x)))
    assert "zero_init_residual=True" in repr(model)


def test_wnet_zero_init_depth_head_predicts_zero_depth_at_init_and_leaves_segmentation_alone():
    torch.manual_seed(0)
    plain = build_model("W-Net", width=0.125)
    torch.manual_seed(0)
    zeroed = build_model("W-Net", width=0.125, zero_init_depth_head=True)
    inputs = {"rgb": torch.rand(1, 4, 3, 32, 32)}
    with torch.no_grad():
        a, b = plain.eval()(inputs), zeroed.eval()(inputs)
    assert torch.count_nonzero(b["depth"]) == 0 and torch.count_nonzero(a["depth"]) > 0
    assert torch.equal(a["seg"], b["seg"])  # the same draws: only the depth heads' weights differ
    assert "zero_init_depth_head=True" in repr(zeroed)


@pytest.mark.parametrize("bad", [0, -2, 2.5, True])
def test_wnet_min_channels_must_be_a_positive_integer(bad):
    with pytest.raises(ValueError, match=f"min_channels must be an integer ≥ 1, got {bad!r}"):
        build_model("W-Net", width=0.125, min_channels=bad)


def test_wnet_views_are_independent():
    model = build_model("W-Net", depth_activation="relu", **SMALL_WNET).eval()
    assert isinstance(model, MultiViewWNet) and list(model.nets) == ["front", "left", "right", "back"]
    inputs = make_inputs(batch=1)
    changed = {"rgb": inputs["rgb"].clone()}
    changed["rgb"][:, 1] = torch.rand_like(changed["rgb"][:, 1])  # the left view
    with torch.no_grad():
        before, after = model(inputs), model(changed)
    assert torch.equal(before["depth"][:, 0], after["depth"][:, 0])  # front unchanged
    assert not torch.equal(before["seg"][:, 1], after["seg"][:, 1])
    assert (after["depth"] >= 0).all()  # the depth_activation="relu" option


def test_weight_init_is_kaiming_with_zero_biases():
    model = build_model("A1")
    head = model.heads["seg"]
    assert torch.count_nonzero(head.bias) == 0
    fan_in = head.weight.shape[1]  # per-view fan-in of the grouped 1×1 conv
    assert abs(head.weight.std().item() - (2 / fan_in) ** 0.5) < 0.15 * (2 / fan_in) ** 0.5


# --- BatchNorm folded for inference ------------------------------------------------------------


def test_fold_batchnorm_hand_worked_1x1():
    # conv: y = 2x + 1; BN (eval): γ = 3, β = 0.5, μ = 1, var = 4 - ε, so √(var + ε) = 2.
    from rgbdvs.models.blocks import fold_batchnorm

    conv = nn.Conv2d(1, 1, kernel_size=1)
    bn = nn.BatchNorm2d(1).eval()
    with torch.no_grad():
        conv.weight.fill_(2.0)
        conv.bias.fill_(1.0)
        bn.weight.fill_(3.0)
        bn.bias.fill_(0.5)
        bn.running_mean.fill_(1.0)
        bn.running_var.fill_(4.0 - bn.eps)
    fused = fold_batchnorm(conv, bn)
    # 3·(2x + 1 − 1)/2 + 0.5 = 3x + 0.5
    assert fused.weight.item() == pytest.approx(3.0) and fused.bias.item() == pytest.approx(0.5)
    x = torch.tensor([[[[0.0, 1.0, -2.0]]]])
    torch.testing.assert_close(fused(x), torch.tensor([[[[0.5, 3.5, -5.5]]]]))


@pytest.mark.parametrize("name", ["A0", "A1"])
@pytest.mark.parametrize("channels_last", [True, False])
def test_fused_model_equals_unfused_and_reference_in_eval(name, channels_last):
    fast, reference = fast_and_reference(name)
    fast.channels_last = channels_last
    fast.eval()
    reference.eval()
    fused = fast.fuse_for_inference()
    assert not any(isinstance(m, nn.BatchNorm2d) for m in fused.modules())
    assert any(isinstance(m, nn.BatchNorm2d) for m in fast.modules())  # the original is untouched
    x = make_inputs(seed=3)
    with torch.no_grad():
        expected, unfused, ref = fused(x), fast(x), reference(x)
    for task in ("depth", "seg"):
        assert_close(expected[task], unfused[task], f"{name} fused vs unfused {task}")
        assert_close(expected[task], ref[task], f"{name} fused vs reference {task}")


def test_fused_model_refuses_to_train():
    fused = build_model("A1", widths=(4, 4, 4, 8, 8)).fuse_for_inference()
    with pytest.raises(RuntimeError, match="fuse_for_inference"):
        fused.train()

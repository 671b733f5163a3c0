"""Building blocks shared by the models: conv-BN-ReLU blocks built from channel lists.

A block is described by its channel list, smp-style: ``ConvBlock([128, 64, 64, 64])`` is
three 3×3 convs (128→64, 64→64, 64→64), each followed by BatchNorm and ReLU.

``groups`` stacks independent copies of the block along the channel axis: with
``groups=4`` the block holds four distinct sets of weights, one per view, and expects the
four views' feature maps concatenated on the channel axis (view-major). A grouped conv is
exactly ``groups`` separate convs, and ``BatchNorm2d`` over ``groups·C`` channels is exactly
``groups`` separate ``BatchNorm2d(C)``, so one grouped block computes what a Python loop
over ``groups`` plain blocks computes, in one kernel launch per layer.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import torch
from torch import nn

from rgbdvs.constants import MODALITY_CHANNELS, VIEWS

__all__ = [
    "ConvBlock",
    "conv_bn_relu",
    "fold_batchnorm",
    "init_weights",
    "check_multiview_inputs",
    "view_names",
    "KAIMING_MODE",
    "KAIMING_NONLINEARITY",
]

# Kaiming-normal with fan_in: for a grouped conv torch computes fan_in from the weight
# shape (out, in/groups, k, k), i.e. the per-view fan-in, so a grouped block draws its
# weights from the same distribution as separate per-view blocks (fan_out would not:
# it would count all groups' outputs). ReLU gain (√2), which torch's default a=0
# leaky_relu also gives; the 1×1 heads get the same rule (SPEC: "every conv").
KAIMING_MODE = "fan_in"
KAIMING_NONLINEARITY = "relu"


def conv_bn_relu(
    in_channels: int, out_channels: int, *, groups: int = 1, bias: bool = True
) -> list[nn.Module]:
    """3×3 conv (stride 1, pad 1) → BatchNorm → ReLU; channels are per group."""
    return [
        nn.Conv2d(
            groups * in_channels, groups * out_channels, kernel_size=3, padding=1, groups=groups, bias=bias
        ),
        nn.BatchNorm2d(groups * out_channels),
        nn.ReLU(inplace=True),
    ]


class ConvBlock(nn.Sequential):
    """``len(channels) - 1`` × (conv3×3 → BN → ReLU), through ``channels`` (per group)."""

    def __init__(self, channels: Sequence[int], *, groups: int = 1, bias: bool = True) -> None:
        if len(channels) < 2:
            raise ValueError(f"ConvBlock needs at least 2 channel counts, got {list(channels)}")
        layers: list[nn.Module] = []
        for in_channels, out_channels in zip(channels[:-1], channels[1:]):
            layers += conv_bn_relu(in_channels, out_channels, groups=groups, bias=bias)
        super().__init__(*layers)
        self.channels = tuple(channels)
        self.groups = groups

    @property
    def out_channels(self) -> int:
        return self.groups * self.channels[-1]

    def fuse_batchnorm_(self) -> "ConvBlock":
        """Fold every BatchNorm into the conv before it (inference only: uses the running
        statistics), leaving ``nn.Identity`` in its place; in place, returns self."""
        for i in range(0, len(self), 3):
            conv, bn = self[i], self[i + 1]
            if isinstance(bn, nn.BatchNorm2d):
                self[i], self[i + 1] = fold_batchnorm(conv, bn), nn.Identity()
        return self


@torch.no_grad()
def fold_batchnorm(conv: nn.Conv2d, bn: nn.BatchNorm2d) -> nn.Conv2d:
    """The conv that computes ``bn(conv(x))`` with ``bn`` in eval mode (running statistics).

    Per output channel o: scale = γ_o / √(var_o + ε); W'_o = scale·W_o, b'_o = scale·(b_o − μ_o) + β_o.
    Grouped convs fold the same way (BatchNorm is per output channel either way). Computed in
    float64 so that the folded weights round once.
    """
    if bn.running_mean is None or bn.running_var is None:
        raise ValueError(f"fold_batchnorm: {bn} tracks no running statistics, so there is nothing to fold")
    if conv.out_channels != bn.num_features:
        raise ValueError(f"fold_batchnorm: conv has {conv.out_channels} output channels, BatchNorm {bn.num_features}")
    scale = bn.weight.double() / torch.sqrt(bn.running_var.double() + bn.eps)  # (out,)
    bias = conv.bias.double() if conv.bias is not None else torch.zeros_like(scale)
    fused = nn.Conv2d(conv.in_channels, conv.out_channels, conv.kernel_size, stride=conv.stride,
                      padding=conv.padding, dilation=conv.dilation, groups=conv.groups, bias=True,
                      device=conv.weight.device, dtype=conv.weight.dtype)
    fused.weight.copy_(conv.weight.double() * scale.view(-1, 1, 1, 1))
    fused.bias.copy_((bias - bn.running_mean.double()) * scale + bn.bias.double())
    return fused


def init_weights(module: nn.Module) -> None:
    """Kaiming-normal conv/linear weights, zero biases; BatchNorm weight 1, bias 0."""
    for m in module.modules():
        if isinstance(m, (nn.Conv2d, nn.Linear)):
            nn.init.kaiming_normal_(m.weight, mode=KAIMING_MODE, nonlinearity=KAIMING_NONLINEARITY)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, nn.modules.batchnorm._BatchNorm):
            nn.init.ones_(m.weight)
            nn.init.zeros_(m.bias)


def view_names(num_views: int) -> tuple[str, ...]:
    """``constants.VIEWS`` for the paper's 4 views; ``view0, view1, …`` otherwise."""
    if num_views == len(VIEWS):
        return VIEWS
    return tuple(f"view{i}" for i in range(num_views))


def check_multiview_inputs(
    inputs: Mapping[str, torch.Tensor],
    modalities: Sequence[str],
    *,
    num_views: int,
    multiple: int,
    model: str,
) -> tuple[int, int, int]:
    """Check every needed modality is a ``(B, V, C, H, W)`` tensor; return ``(B, H, W)``.

    Missing key → KeyError; wrong rank, view count, channel count, mismatched sizes or
    H, W not multiples of ``multiple`` → ValueError. Messages name the key and the shape.
    """
    sizes = None
    for modality in modalities:
        if modality not in inputs:
            raise KeyError(
                f"{model}: input has no {modality!r} tensor (needs {list(modalities)}, got keys {list(inputs)})"
            )
        x = inputs[modality]
        channels = MODALITY_CHANNELS[modality]
        if x.ndim != 5 or x.shape[1] != num_views or x.shape[2] != channels:
            raise ValueError(
                f"{model}: inputs[{modality!r}] must be (B, {num_views}, {channels}, H, W), got {tuple(x.shape)}"
            )
        height, width = x.shape[-2:]
        if height % multiple or width % multiple:
            raise ValueError(
                f"{model}: inputs[{modality!r}] has H, W = {height}, {width} (shape {tuple(x.shape)}); "
                f"both must be multiples of {multiple}"
            )
        if sizes is not None and (x.shape[0], height, width) != sizes:
            raise ValueError(
                f"{model}: inputs[{modality!r}] has shape {tuple(x.shape)}, which does not match "
                f"batch and size (B, H, W) = {sizes} of {modalities[0]!r}"
            )
        sizes = (x.shape[0], height, width)
    return sizes

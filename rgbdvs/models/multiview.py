"""The paper's multi-view, multi-task network (Fig. 2): A0 (RGB) and A1 (RGB + DVS).

Every per-view branch has its own weights, so the views cannot share a batch dimension.
Instead the views are stacked along the channel axis and each per-view layer is one
grouped convolution (``groups = V``); the depth and segmentation decoders have the same
widths, so they are stacked too (``groups = T·V``, task-major then view-major). A grouped
conv is exactly ``groups`` independent convs and BatchNorm over ``groups·C`` channels is
exactly per-group BatchNorm, so this computes what ``reference.ReferenceMultiViewNet``
computes with Python loops (``tests/test_models.py`` checks outputs and gradients).

Activations run in channels-last (NHWC) layout by default: on CPU oneDNN's grouped
convolutions are several times faster in NHWC than in NCHW (see
``benchmarks/benchmark_models.py``). The stacked channel axis is then the innermost one,
so splitting it into (task, view, channel) and concatenating skips is a cheap
``permute``/``cat`` on the last axis.

Channel layout names used in the shape comments: ``V`` views, ``M`` modalities, ``T``
tasks, ``w0..w4`` the widths (8, 16, 32, 64, 128), ``h = H/8``.
"""

from __future__ import annotations

import copy
from typing import Mapping, Sequence

import torch
import torch.nn.functional as F
from torch import nn

from rgbdvs.constants import MODALITY_CHANNELS, TASK_CHANNELS
from rgbdvs.models.blocks import ConvBlock, check_multiview_inputs, init_weights

__all__ = ["MultiViewNet", "TASK_ACTIVATIONS", "upsample", "validate_config"]

# Output activation per task (paper Sec. 3.2): depth ReLU, segmentation sigmoid.
TASK_ACTIVATIONS = {"depth": torch.relu, "seg": torch.sigmoid}


def upsample(x: torch.Tensor) -> torch.Tensor:
    """×2 bilinear upsampling, ``align_corners=True`` (the authors' ``nn.Upsample``)."""
    return F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=True)


def validate_config(modalities: Sequence[str], widths: Sequence[int], num_views: int) -> tuple[str, ...]:
    """Shared constructor checks of MultiViewNet and ReferenceMultiViewNet."""
    modalities = tuple(modalities)
    unknown = [m for m in modalities if m not in MODALITY_CHANNELS]
    if not modalities or unknown or len(set(modalities)) != len(modalities):
        raise ValueError(
            f"modalities must be distinct names from {list(MODALITY_CHANNELS)}, got {list(modalities)}"
        )
    if len(widths) != 5:
        raise ValueError(f"widths must list 5 feature widths (3 encoder levels, bottleneck, neck), got {widths}")
    if num_views < 1:
        raise ValueError(f"num_views must be ≥ 1, got {num_views}")
    return modalities


def _split_channels(x: torch.Tensor, *groups: int) -> torch.Tensor:
    """(B, C, H, W) → (B, H, W, *groups) with prod(groups) = C; a view for NHWC input."""
    batch, _, height, width = x.shape
    return x.permute(0, 2, 3, 1).reshape(batch, height, width, *groups)


def _merge_channels(x: torch.Tensor) -> torch.Tensor:
    """(B, H, W, *groups) → (B, C, H, W), the inverse of ``_split_channels``."""
    batch, height, width = x.shape[:3]
    return x.reshape(batch, height, width, -1).permute(0, 3, 1, 2)


def _cat_last(*parts: torch.Tensor) -> torch.Tensor:
    """``torch.cat(parts, dim=-1)`` for broadcast (expanded) inputs.

    At inference, copying into slices of a preallocated tensor is several times faster on CPU than
    ``torch.cat`` of expanded tensors along their innermost axis. (Splitting the conv
    instead, conv(cat[a, b]) = conv(a) + conv(b), avoids the copies but measured no faster.)
    """
    if torch.is_grad_enabled() and any(p.requires_grad for p in parts):
        # In training the slice copies' backward (CopySlices) costs more than cat's: measured
        # 26.9 vs 23.3 samples/s for A1 at batch 16, 64 px, 2 threads.
        shape = parts[0].shape[:-1]
        return torch.cat([p.expand(*shape, p.shape[-1]) for p in parts], dim=-1)
    sizes = [p.shape[-1] for p in parts]
    out = parts[0].new_empty(*parts[0].shape[:-1], sum(sizes))
    start = 0
    for part, size in zip(parts, sizes):
        out.narrow(-1, start, size).copy_(part)
        start += size
    return out


class MultiViewNet(nn.Module):
    """Multi-view depth + segmentation network; A0 = ``modalities=("rgb",)``, A1 = rgb + dvs.

    Input: ``{"rgb": (B, V, 3, H, W), "dvs": (B, V, 2, H, W)}`` (keys not in
    ``modalities`` are ignored); H, W multiples of 16. Output:
    ``{"depth": (B, V, 1, H, W) ≥ 0, "seg": (B, V, 6, H, W) in [0, 1]}``.
    """

    def __init__(
        self,
        *,
        modalities: Sequence[str] = ("rgb", "dvs"),
        widths: Sequence[int] = (8, 16, 32, 64, 128),
        num_views: int = 4,
        dropout: float = 0.5,
        channels_last: bool = True,
    ) -> None:
        super().__init__()
        self.modalities = validate_config(modalities, widths, num_views)
        self.tasks = tuple(TASK_CHANNELS)
        self.widths = tuple(widths)
        self.num_views = num_views
        self.channels_last = channels_last
        V, M, T = num_views, len(self.modalities), len(self.tasks)
        w0, w1, w2, w3, w4 = self.widths
        levels = (w0, w1, w2)

        # Per modality, per view (grouped over V): 3 encoder levels, 2 convs each.
        self.encoders = nn.ModuleDict()
        for modality in self.modalities:
            ins = (MODALITY_CHANNELS[modality],) + levels[:-1]
            self.encoders[modality] = nn.ModuleList(
                ConvBlock([c_in, c_out, c_out], groups=V) for c_in, c_out in zip(ins, levels)
            )
        # Per modality: the V views' pooled level-2 maps, concatenated → 3-conv bottleneck.
        self.view_fusion = nn.ModuleDict({m: ConvBlock([V * w2, w3, w3, w3]) for m in self.modalities})
        # All modalities, pooled once more → neck.
        self.neck = ConvBlock([M * w3, w4, w4, w4])
        # Per task: upsampled neck + every modality's bottleneck map → 3-conv bottleneck.
        self.task_fusion = nn.ModuleDict({t: ConvBlock([w4 + M * w3, w3, w3, w3]) for t in self.tasks})
        self.dropout = nn.Dropout(dropout)
        # Per task and view (grouped over T·V): decoder levels 2, 1, 0; each takes the
        # upsampled previous map and that view's skip from every modality.
        ups = (w3, w2, w1)  # channels coming up into levels 2, 1, 0
        self.decoder = nn.ModuleList(
            ConvBlock([c_up + M * c_skip, c_skip, c_skip], groups=T * V)
            for c_up, c_skip in zip(ups, reversed(levels))
        )
        # Per task and view: 1×1 head (grouped over V).
        self.heads = nn.ModuleDict(
            {t: nn.Conv2d(V * w0, V * TASK_CHANNELS[t], kernel_size=1, groups=V) for t in self.tasks}
        )
        init_weights(self)

    def forward(self, inputs: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        B, H, W = check_multiview_inputs(
            inputs, self.modalities, num_views=self.num_views, multiple=16, model=type(self).__name__
        )
        V, M, T = self.num_views, len(self.modalities), len(self.tasks)
        layout = torch.channels_last if self.channels_last else torch.contiguous_format

        skips: dict[str, list[torch.Tensor]] = {}
        fused: list[torch.Tensor] = []
        for modality in self.modalities:
            x = inputs[modality]  # (B, V, C, H, W)
            x = x.reshape(B, -1, H, W).contiguous(memory_format=layout)  # (B, V·C, H, W)
            skips[modality] = []
            for block in self.encoders[modality]:
                x = block(x)  # (B, V·w_l, H/2^l, W/2^l), l = 0, 1, 2
                skips[modality].append(x)
                x = F.max_pool2d(x, 2)
            # x: (B, V·w2, h, w), channels view-major = the views concatenated F, L, R, B.
            # The bottlenecks run in NCHW: at ≤ 16 px and batch 1 torch uses its own
            # (non-oneDNN) conv kernel, which is much slower on channels-last input.
            x = x.contiguous()
            fused.append(self.dropout(self.view_fusion[modality](x)))  # (B, w3, h, w)

        x = torch.cat([F.max_pool2d(f, 2) for f in fused], dim=1)  # (B, M·w3, h/2, w/2)
        x = self.dropout(self.neck(x))  # (B, w4, h/2, w/2)
        x = torch.cat([upsample(x), *fused], dim=1)  # (B, w4 + M·w3, h, w)
        x = torch.cat([self.dropout(self.task_fusion[t](x)) for t in self.tasks], dim=1)  # (B, T·w3, h, w)

        for level, block in zip((2, 1, 0), self.decoder):
            x = upsample(x)  # (B, T·w3, H', W') at level 2, else (B, T·V·w_{level+1}, H', W'); H' = H/2^level
            if level == 2:  # the task maps are shared by the V views at the first step
                up = _split_channels(x, T, 1, -1).expand(-1, -1, -1, T, V, -1)  # (B, H', W', T, V, w3)
            else:
                up = _split_channels(x, T, V, -1)  # (B, H', W', T, V, w_{level+1})
            skip = [_split_channels(skips[m][level], 1, V, -1) for m in self.modalities]  # (B, H', W', 1, V, w_level)
            skip = [s.expand(-1, -1, -1, T, -1, -1) for s in skip]  # shared by the T tasks
            x = _merge_channels(_cat_last(up, *skip))  # (B, T·V·(c_up + M·w_level), H', W')
            x = block(x)  # (B, T·V·w_level, H', W')

        outputs = {}
        for task, x_task in zip(self.tasks, x.chunk(T, dim=1)):  # each (B, V·w0, H, W)
            y = TASK_ACTIVATIONS[task](self.heads[task](x_task))  # (B, V·C_task, H, W)
            outputs[task] = y.reshape(B, V, -1, H, W).contiguous()  # (B, V, C_task, H, W)
        return outputs

    def fuse_for_inference(self) -> "MultiViewNet":
        """A copy for inference with every BatchNorm folded into its conv (same outputs in
        eval mode, one op fewer per layer); the copy cannot train (``train()`` raises)."""
        fused = copy.deepcopy(self).eval()
        for block in fused.modules():
            if isinstance(block, ConvBlock):
                block.fuse_batchnorm_()
        fused.fused = True
        return fused

    def train(self, mode: bool = True) -> "MultiViewNet":
        if mode and getattr(self, "fused", False):
            raise RuntimeError("MultiViewNet: this copy has its BatchNorm folded (fuse_for_inference); "
                               "train the unfused model instead")
        return super().train(mode)

    def extra_repr(self) -> str:
        fused = ", BatchNorm folded" if getattr(self, "fused", False) else ""
        return f"modalities={self.modalities}, widths={self.widths}, num_views={self.num_views}{fused}"

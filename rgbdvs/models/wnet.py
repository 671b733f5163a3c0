"""W-Net (Cantrell, Miller, Morato, VEHITS 2020), the paper's comparison model.

Two U-Nets in series ("W-Net connected"): U-Net 1 maps RGB to segmentation (sigmoid);
U-Net 2 maps RGB concatenated with U-Net 1's probabilities to depth (no final activation).
Each U-Net is a ResNet-34 encoder with the segmentation_models U-Net decoder, written here
from scratch (no segmentation_models or torchvision dependency):

* encoder: stem conv 7×7 stride 2 → BN → ReLU (skip at H/2), max-pool 3×3 stride 2, then
  BasicBlock stages [3, 4, 6, 3] of widths [64, 128, 256, 512] (skips at H/4, H/8, H/16;
  the last stage, H/32, is the decoder's input);
* decoder: 5 steps with (256, 128, 64, 32, 16) channels, each ×2 nearest upsampling,
  concatenation with the skip of that resolution (none at the last step), 2 × conv 3×3 →
  BN → ReLU (convs without bias, as smp does when BatchNorm follows);
* head: conv 3×3 to the output channels.

``width`` scales every encoder and decoder channel count (1.0 = the full model, about
24 M parameters per U-Net; e.g. 0.125 trains on a laptop CPU). Scaled, the decoder's last
steps get narrow: at 0.125 its channels are (32, 16, 8, 4, 2), so each output comes from two
full-resolution feature maps. ``min_channels`` floors every scaled count (8 gives
(32, 16, 8, 8, 8), A0/A1's narrowest decoder width); the default 1 is plain scaling.

The original froze an ImageNet-pretrained U-Net 1; no pretrained weights can be fetched here,
so both U-Nets are trained from scratch, from Kaiming-normal initialisation.
``zero_init_residual`` starts every residual block as its shortcut, ``zero_init_depth_head``
every depth head at zero (without it, SGD at lr 0.1 or 0.01 left the last maps of two or three
of the four depth U-Nets dead at width 0.125: REPORT.md Section 3.3).

``MultiViewWNet`` holds one independent W-Net per view (the RGBDVS paper trains 4).
"""

from __future__ import annotations

from typing import Literal, Mapping, Sequence

import torch
import torch.nn.functional as F
from torch import nn

from rgbdvs.constants import MODALITY_CHANNELS, TASK_CHANNELS
from rgbdvs.models.blocks import ConvBlock, check_multiview_inputs, init_weights, view_names

__all__ = ["BasicBlock", "ResNetEncoder", "UNet", "WNet", "MultiViewWNet"]

RESNET34_DEPTHS = (3, 4, 6, 3)
RESNET34_WIDTHS = (64, 128, 256, 512)
DECODER_CHANNELS = (256, 128, 64, 32, 16)


def _scaled(channels: Sequence[int], width: float, floor: int = 1) -> tuple[int, ...]:
    return tuple(max(floor, round(c * width)) for c in channels)


class BasicBlock(nn.Module):
    """ResNet basic block: 2 × conv 3×3 (+BN), identity or 1×1-conv shortcut, ReLU."""

    def __init__(self, in_channels: int, out_channels: int, *, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, out_channels, 3, stride=stride, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(out_channels)
        self.conv2 = nn.Conv2d(out_channels, out_channels, 3, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(out_channels)
        self.shortcut: nn.Module = nn.Identity()
        if stride != 1 or in_channels != out_channels:
            self.shortcut = nn.Sequential(
                nn.Conv2d(in_channels, out_channels, 1, stride=stride, bias=False), nn.BatchNorm2d(out_channels)
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = torch.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return torch.relu(y + self.shortcut(x))


class ResNetEncoder(nn.Module):
    """ResNet-34 feature extractor; returns the maps at H/2, H/4, H/8, H/16, H/32."""

    def __init__(
        self,
        in_channels: int,
        *,
        widths: Sequence[int] = RESNET34_WIDTHS,
        depths: Sequence[int] = RESNET34_DEPTHS,
    ) -> None:
        super().__init__()
        self.stem = nn.Sequential(
            nn.Conv2d(in_channels, widths[0], 7, stride=2, padding=3, bias=False),
            nn.BatchNorm2d(widths[0]),
            nn.ReLU(inplace=True),
        )
        self.stages = nn.ModuleList()
        previous = widths[0]
        for stage, (channels, depth) in enumerate(zip(widths, depths)):
            blocks = [BasicBlock(previous, channels, stride=1 if stage == 0 else 2)]
            blocks += [BasicBlock(channels, channels) for _ in range(depth - 1)]
            self.stages.append(nn.Sequential(*blocks))
            previous = channels
        self.out_channels = (widths[0], *widths)  # stem, stages 1–4

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        x = self.stem(x)  # (B, w0, H/2, W/2)
        features = [x]
        x = F.max_pool2d(x, 3, stride=2, padding=1)  # (B, w0, H/4, W/4)
        for stage in self.stages:
            x = stage(x)  # (B, w_i, H/4, ...) then H/8, H/16, H/32
            features.append(x)
        return features


class UNet(nn.Module):
    """ResNet-34 encoder + smp-style U-Net decoder + 3×3 head (no activation)."""

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        *,
        width: float = 1.0,
        min_channels: int = 1,
        decoder_channels: Sequence[int] = DECODER_CHANNELS,
    ) -> None:
        super().__init__()
        self.encoder = ResNetEncoder(in_channels, widths=_scaled(RESNET34_WIDTHS, width, min_channels))
        decoder_channels = _scaled(decoder_channels, width, min_channels)
        # Skips from deep to shallow: H/16, H/8, H/4, H/2, then none at full resolution.
        skip_channels = (*reversed(self.encoder.out_channels[:-1]), 0)
        up_channels = (self.encoder.out_channels[-1], *decoder_channels[:-1])
        self.decoder = nn.ModuleList(
            ConvBlock([up + skip, out, out], bias=False)
            for up, skip, out in zip(up_channels, skip_channels, decoder_channels)
        )
        self.head = nn.Conv2d(decoder_channels[-1], out_channels, 3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        *skips, x = self.encoder(x)  # x: (B, 512w, H/32, W/32)
        skips = skips[::-1] + [None]  # H/16, H/8, H/4, H/2, none
        for block, skip in zip(self.decoder, skips):
            x = F.interpolate(x, scale_factor=2, mode="nearest")
            if skip is not None:
                x = torch.cat([x, skip], dim=1)
            x = block(x)  # (B, decoder_channels[i], 2× previous size)
        return self.head(x)  # (B, out_channels, H, W)


class WNet(nn.Module):
    """Segmentation U-Net → (rgb, seg probabilities) → depth U-Net, for one view."""

    def __init__(
        self, *, width: float = 1.0, min_channels: int = 1, depth_activation: Literal["none", "relu"] = "none"
    ) -> None:
        super().__init__()
        if depth_activation not in ("none", "relu"):
            raise ValueError(f"depth_activation must be 'none' or 'relu', got {depth_activation!r}")
        rgb, seg, depth = MODALITY_CHANNELS["rgb"], TASK_CHANNELS["seg"], TASK_CHANNELS["depth"]
        self.seg_net = UNet(rgb, seg, width=width, min_channels=min_channels)
        self.depth_net = UNet(rgb + seg, depth, width=width, min_channels=min_channels)
        self.depth_activation = depth_activation

    def forward(self, rgb: torch.Tensor) -> dict[str, torch.Tensor]:
        seg = torch.sigmoid(self.seg_net(rgb))  # (B, 6, H, W)
        depth = self.depth_net(torch.cat([rgb, seg], dim=1))  # (B, 1, H, W)
        if self.depth_activation == "relu":
            depth = torch.relu(depth)
        return {"depth": depth, "seg": seg}


class MultiViewWNet(nn.Module):
    """One independent ``WNet`` per view, keyed by view name; uses only ``inputs["rgb"]``.

    Input ``{"rgb": (B, V, 3, H, W)}`` with H, W multiples of 32; output
    ``{"depth": (B, V, 1, H, W), "seg": (B, V, 6, H, W)}``. Depth has no final activation
    (as in the W-Net paper) unless ``depth_activation="relu"``.
    """

    def __init__(
        self,
        *,
        width: float = 1.0,
        min_channels: int = 1,
        zero_init_residual: bool = False,
        zero_init_depth_head: bool = False,
        num_views: int = 4,
        depth_activation: Literal["none", "relu"] = "none",
    ) -> None:
        super().__init__()
        if width <= 0:
            raise ValueError(f"width must be > 0, got {width}")
        if isinstance(min_channels, bool) or not isinstance(min_channels, int) or min_channels < 1:
            raise ValueError(f"min_channels must be an integer ≥ 1, got {min_channels!r}")
        self.width = width
        self.min_channels = min_channels
        self.num_views = num_views
        self.views = view_names(num_views)
        self.nets = nn.ModuleDict({view: WNet(width=width, min_channels=min_channels,
                                              depth_activation=depth_activation) for view in self.views})
        init_weights(self)
        self.zero_init_residual = zero_init_residual
        if zero_init_residual:  # each residual block starts as its shortcut (Goyal et al. 2017)
            for block in self.modules():
                if isinstance(block, BasicBlock):
                    nn.init.zeros_(block.bn2.weight)
        self.zero_init_depth_head = zero_init_depth_head
        if zero_init_depth_head:
            # A random head adds noise to the depth, and MSE then drives the maps it reads to zero (dead
            # ReLUs: the U-Net stops learning). From zero, the head first learns which maps carry depth.
            for net in self.nets.values():
                nn.init.zeros_(net.depth_net.head.weight)

    def forward(self, inputs: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        check_multiview_inputs(inputs, ("rgb",), num_views=self.num_views, multiple=32, model=type(self).__name__)
        rgb = inputs["rgb"]  # (B, V, 3, H, W)
        per_view = [self.nets[view](rgb[:, i]) for i, view in enumerate(self.views)]
        return {task: torch.stack([out[task] for out in per_view], dim=1) for task in TASK_CHANNELS}

    def extra_repr(self) -> str:
        floor = f", min_channels={self.min_channels}" if self.min_channels != 1 else ""
        zero = ", zero_init_residual=True" if self.zero_init_residual else ""
        head = ", zero_init_depth_head=True" if self.zero_init_depth_head else ""
        return f"width={self.width}{floor}{zero}{head}, views={self.views}"

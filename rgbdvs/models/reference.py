"""The plain per-view implementation of the paper's network, as drawn in Fig. 2.

One module per view, per modality and per task, and Python loops over the views: slow,
but obviously what the figure says. It exists to check ``MultiViewNet`` (same weights →
same outputs and gradients, see ``load_from_fast``) and as the speed baseline; in float64
(``.double()``) it is the authors' setting.
"""

from __future__ import annotations

from typing import Iterator, Mapping, Sequence

import torch
import torch.nn.functional as F
from torch import nn

from rgbdvs.constants import MODALITY_CHANNELS, TASK_CHANNELS
from rgbdvs.models.blocks import ConvBlock, check_multiview_inputs, init_weights, view_names
from rgbdvs.models.multiview import TASK_ACTIVATIONS, MultiViewNet, upsample, validate_config

__all__ = ["ReferenceMultiViewNet", "load_from_fast", "paired_parameters", "group_slice"]


def group_slice(tensor: torch.Tensor, group: int, groups: int) -> torch.Tensor:
    """Group ``group`` of ``groups`` copies stacked along dim 0 (the tensor itself if 1)."""
    return tensor.chunk(groups, dim=0)[group] if groups > 1 else tensor


class ReferenceMultiViewNet(nn.Module):
    """Same constructor, inputs and outputs as ``MultiViewNet``; per-view modules and loops."""

    def __init__(
        self,
        *,
        modalities: Sequence[str] = ("rgb", "dvs"),
        widths: Sequence[int] = (8, 16, 32, 64, 128),
        num_views: int = 4,
        dropout: float = 0.5,
    ) -> None:
        super().__init__()
        self.modalities = validate_config(modalities, widths, num_views)
        self.tasks = tuple(TASK_CHANNELS)
        self.widths = tuple(widths)
        self.num_views = num_views
        self.views = view_names(num_views)
        V, M = num_views, len(self.modalities)
        w0, w1, w2, w3, w4 = self.widths

        def encoder(in_channels: int) -> nn.ModuleList:
            return nn.ModuleList(
                [ConvBlock([in_channels, w0, w0]), ConvBlock([w0, w1, w1]), ConvBlock([w1, w2, w2])]
            )

        def decoder() -> nn.ModuleList:
            return nn.ModuleList(
                [
                    ConvBlock([w3 + M * w2, w2, w2]),  # 32 px
                    ConvBlock([w2 + M * w1, w1, w1]),  # 64 px
                    ConvBlock([w1 + M * w0, w0, w0]),  # 128 px
                ]
            )

        self.encoders = nn.ModuleDict(
            {m: nn.ModuleDict({v: encoder(MODALITY_CHANNELS[m]) for v in self.views}) for m in self.modalities}
        )
        self.view_fusion = nn.ModuleDict({m: ConvBlock([V * w2, w3, w3, w3]) for m in self.modalities})
        self.neck = ConvBlock([M * w3, w4, w4, w4])
        self.task_fusion = nn.ModuleDict({t: ConvBlock([w4 + M * w3, w3, w3, w3]) for t in self.tasks})
        self.dropout = nn.Dropout(dropout)
        self.decoders = nn.ModuleDict({t: nn.ModuleDict({v: decoder() for v in self.views}) for t in self.tasks})
        self.heads = nn.ModuleDict(
            {
                t: nn.ModuleDict({v: nn.Conv2d(w0, TASK_CHANNELS[t], kernel_size=1) for v in self.views})
                for t in self.tasks
            }
        )
        init_weights(self)

    def forward(self, inputs: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        check_multiview_inputs(
            inputs, self.modalities, num_views=self.num_views, multiple=16, model=type(self).__name__
        )
        # skips[modality][view] = [level-0, level-1, level-2 maps]
        skips: dict[str, dict[str, list[torch.Tensor]]] = {m: {} for m in self.modalities}
        fused = []
        for modality in self.modalities:
            pooled = []
            for i, view in enumerate(self.views):
                x = inputs[modality][:, i]  # (B, C, H, W)
                skips[modality][view] = []
                for block in self.encoders[modality][view]:
                    x = block(x)  # (B, w_l, H/2^l, W/2^l)
                    skips[modality][view].append(x)
                    x = F.max_pool2d(x, 2)
                pooled.append(x)  # (B, w2, H/8, W/8)
            x = torch.cat(pooled, dim=1)  # (B, V·w2, H/8, W/8)
            fused.append(self.dropout(self.view_fusion[modality](x)))  # (B, w3, H/8, W/8)

        x = torch.cat([F.max_pool2d(f, 2) for f in fused], dim=1)  # (B, M·w3, H/16, W/16)
        x = self.dropout(self.neck(x))  # (B, w4, H/16, W/16)
        x = torch.cat([upsample(x), *fused], dim=1)  # (B, w4 + M·w3, H/8, W/8)

        outputs = {}
        for task in self.tasks:
            task_map = self.dropout(self.task_fusion[task](x))  # (B, w3, H/8, W/8), shared by the views
            per_view = []
            for view in self.views:
                y = task_map
                for level, block in zip((2, 1, 0), self.decoders[task][view]):
                    skip = [skips[m][view][level] for m in self.modalities]
                    y = block(torch.cat([upsample(y), *skip], dim=1))  # (B, w_level, H/2^level, W/2^level)
                y = TASK_ACTIVATIONS[task](self.heads[task][view](y))  # (B, C_task, H, W)
                per_view.append(y)
            outputs[task] = torch.stack(per_view, dim=1)  # (B, V, C_task, H, W)
        return outputs


def _paired_modules(
    reference: ReferenceMultiViewNet, fast: MultiViewNet
) -> Iterator[tuple[str, nn.Module, nn.Module, int, int]]:
    """Yield ``(name, reference_module, fast_module, group, groups)``.

    The reference module holds group ``group`` of the ``groups`` stacked copies in the
    fast module (views, or task-major × view-major for the decoder).
    """
    if (reference.modalities, reference.widths, reference.num_views) != (
        fast.modalities,
        fast.widths,
        fast.num_views,
    ):
        raise ValueError(
            "reference and fast models differ: "
            f"{(reference.modalities, reference.widths, reference.num_views)} vs "
            f"{(fast.modalities, fast.widths, fast.num_views)}"
        )
    V = reference.num_views
    for modality in reference.modalities:
        for i, view in enumerate(reference.views):
            for level in range(3):
                yield (
                    f"encoders.{modality}.{view}.{level}",
                    reference.encoders[modality][view][level],
                    fast.encoders[modality][level],
                    i,
                    V,
                )
        yield f"view_fusion.{modality}", reference.view_fusion[modality], fast.view_fusion[modality], 0, 1
    yield "neck", reference.neck, fast.neck, 0, 1
    for t, task in enumerate(reference.tasks):
        yield f"task_fusion.{task}", reference.task_fusion[task], fast.task_fusion[task], 0, 1
        for i, view in enumerate(reference.views):
            for step in range(3):
                yield (
                    f"decoders.{task}.{view}.{step}",
                    reference.decoders[task][view][step],
                    fast.decoder[step],
                    t * V + i,
                    len(reference.tasks) * V,
                )
            yield f"heads.{task}.{view}", reference.heads[task][view], fast.heads[task], i, V


def paired_parameters(
    reference: ReferenceMultiViewNet, fast: MultiViewNet
) -> Iterator[tuple[str, torch.Tensor, torch.Tensor, int, int]]:
    """Yield ``(name, reference_tensor, fast_tensor, group, groups)`` for every parameter
    and BatchNorm buffer; ``group_slice(fast_tensor, group, groups)`` is the reference's
    copy (``num_batches_tracked`` is shared: groups = 1)."""
    for name, ref_module, fast_module, group, groups in _paired_modules(reference, fast):
        ref_tensors = dict(ref_module.named_parameters()) | dict(ref_module.named_buffers())
        fast_tensors = dict(fast_module.named_parameters()) | dict(fast_module.named_buffers())
        if ref_tensors.keys() != fast_tensors.keys():
            raise ValueError(f"{name}: tensors differ: {sorted(ref_tensors)} vs {sorted(fast_tensors)}")
        for key, ref_tensor in ref_tensors.items():
            shared = key.endswith("num_batches_tracked")
            yield f"{name}.{key}", ref_tensor, fast_tensors[key], (0 if shared else group), (1 if shared else groups)


@torch.no_grad()
def load_from_fast(reference: ReferenceMultiViewNet, fast: MultiViewNet) -> None:
    """Copy every weight and BatchNorm buffer of ``fast`` into ``reference``, slicing the
    stacked (grouped) tensors per view and task; dtypes follow ``reference``."""
    for name, ref_tensor, fast_tensor, group, groups in paired_parameters(reference, fast):
        piece = group_slice(fast_tensor, group, groups)
        if piece.shape != ref_tensor.shape:
            raise ValueError(f"{name}: fast slice {tuple(piece.shape)} vs reference {tuple(ref_tensor.shape)}")
        ref_tensor.copy_(piece)

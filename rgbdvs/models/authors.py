"""Load checkpoints saved by the authors' ``train.py`` (``model_weights.pth``) into ``MultiViewNet``.

The authors' A0/A1 (``arch.py``) hold one module per view, per modality and per task, named
``conv<level>_<step>_<modality>_<view>`` (``../shared/authors_checkpoint_keys.txt``). Converting
to ``MultiViewNet`` means:

- stacking the per-view (and per-task) layers along dim 0 into the grouped ones, in view order
  f, l, ri, r (and task order depth, seg for the decoder);
- reordering the input channels of every layer that fuses modalities: the authors concatenate
  DVS features before BGR ones, ``MultiViewNet`` concatenates in ``modalities`` order (rgb, dvs);
- folding their input convention into the first RGB convolution of each view. They feed BGR with
  the front view /25 and the others /255; rgbdvs feeds RGB, every view /255. With
  ``x_authors[c] = x_rgbdvs[2 − c] · 255 / s`` (s = 25 front, 255 otherwise), their first conv
  ``W_a · x_authors + b`` equals ``W_o · x_rgbdvs + b`` with ``W_o[:, c] = W_a[:, 2 − c] · 255 / s``:
  the fold is linear in the input, so it goes through the weight only, the bias (and the
  BatchNorm after the conv, which sees identical conv outputs) stay unchanged.

``front_scale_fold=False`` folds only the channel order: the converted model then expects the
front view as the authors scaled it (RGB/25, i.e. the rgbdvs front input × 10.2).
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import torch

from rgbdvs.checkpoint import read_torch_file
from rgbdvs.constants import TASK_CHANNELS, VIEW_SUFFIX, VIEWS
from rgbdvs.models.multiview import MultiViewNet

__all__ = ["AUTHORS_INPUT_SCALE", "authors_keys", "from_authors_state_dict", "infer_authors_arch",
           "is_authors_state_dict", "load_authors_checkpoint"]

# The authors' loader divides the front RGB view by 25 and every other image by 255.
AUTHORS_INPUT_SCALE = {"front": 25.0, "left": 255.0, "right": 255.0, "back": 255.0}
# Authors' modality names and the order in which their fused layers concatenate them.
_AUTHORS_MODALITY = {"rgb": "bgr", "dvs": "dvs"}
_AUTHORS_FUSION_ORDER = ("dvs", "rgb")
_TASK_NAME = {"depth": "dep", "seg": "seg"}
_DECODER_NAMES = ("conv2_1", "conv1_2", "conv0_3")  # decoder levels 2, 1, 0
_BN_TENSORS = ("weight", "bias", "running_mean", "running_var")
# Sequential index of conv<k> / bn<k> inside rgbdvs's ConvBlock (conv, BN, ReLU per layer).
_CONV_INDEX = {1: 0, 2: 3, 3: 6}
_BN_INDEX = {1: 1, 2: 4, 3: 7}
ARCH_MODALITIES = {"A0": ("rgb",), "A1": ("rgb", "dvs")}


def _block_pairs(authors: str, ours: str, convs: int) -> list[tuple[str, str]]:
    """(authors' key, our key) of one conv-BN block with ``convs`` layers."""
    pairs = []
    for k in range(1, convs + 1):
        pairs += [(f"{authors}.conv{k}.{t}", f"{ours}.{_CONV_INDEX[k]}.{t}") for t in ("weight", "bias")]
        pairs += [(f"{authors}.bn{k}.{t}", f"{ours}.{_BN_INDEX[k]}.{t}") for t in (*_BN_TENSORS, "num_batches_tracked")]
    return pairs


def authors_keys(arch: str) -> list[str]:
    """The state-dict keys the authors' ``arch`` (A0 or A1) saves, in no particular order."""
    return [a for group in _layout(arch) for a in group[1]]


def _layout(arch: str) -> list[tuple[str, list[str], str]]:
    """Every target tensor: (our key, the authors' keys stacked into it, kind).

    kind: "stack" (dim-0 concatenation of per-view/per-task tensors), "shared" (one
    ``num_batches_tracked`` for all stacked copies: the authors' first is taken).
    """
    if arch not in ARCH_MODALITIES:
        raise KeyError(f"unknown authors' architecture {arch!r}; valid: {', '.join(ARCH_MODALITIES)}")
    modalities = ARCH_MODALITIES[arch]
    suffixes = [VIEW_SUFFIX[v] for v in VIEWS]
    # (list of authors' block names stacked in order, our block name, convs per block)
    blocks: list[tuple[list[str], str, int]] = []
    for m in modalities:
        a = _AUTHORS_MODALITY[m]
        for level in range(3):
            blocks.append(([f"conv{level}_0_{a}_{s}" for s in suffixes], f"encoders.{m}.{level}", 2))
        blocks.append(([f"conv3_0_{a}"], f"view_fusion.{m}", 3))
    blocks.append((["conv_neck"], "neck", 3))
    for t in TASK_CHANNELS:
        blocks.append(([f"conv3_0_{_TASK_NAME[t]}"], f"task_fusion.{t}", 3))
    for step, name in enumerate(_DECODER_NAMES):
        blocks.append(([f"{name}_{_TASK_NAME[t]}_{s}" for t in TASK_CHANNELS for s in suffixes], f"decoder.{step}", 2))
    layout: list[tuple[str, list[str], str]] = []
    for authors_blocks, ours, convs in blocks:
        per_block = [_block_pairs(a, ours, convs) for a in authors_blocks]
        for j, (_, our_key) in enumerate(per_block[0]):
            kind = "shared" if our_key.endswith("num_batches_tracked") else "stack"
            layout.append((our_key, [pairs[j][0] for pairs in per_block], kind))
    for t in TASK_CHANNELS:
        for tensor in ("weight", "bias"):
            layout.append((f"heads.{t}.{tensor}", [f"final_{_TASK_NAME[t]}_{s}.{tensor}" for s in suffixes], "stack"))
    return layout


def infer_authors_arch(state_dict: Mapping[str, torch.Tensor]) -> str:
    """"A1" when the state dict has DVS encoder keys, else "A0"."""
    return "A1" if any(k.startswith("conv0_0_dvs_") for k in state_dict) else "A0"


def is_authors_state_dict(obj: object) -> bool:
    """Whether ``obj`` looks like a state dict saved by the authors' train.py."""
    return isinstance(obj, Mapping) and "conv0_0_bgr_f.conv1.weight" in obj and "conv_neck.conv1.weight" in obj


def _widths(sd: Mapping[str, torch.Tensor]) -> tuple[int, ...]:
    names = ("conv0_0_bgr_f", "conv1_0_bgr_f", "conv2_0_bgr_f", "conv3_0_bgr", "conv_neck")
    return tuple(int(sd[f"{n}.conv1.weight"].shape[0]) for n in names)


def _fused_parts(our_key: str, widths: tuple[int, ...]) -> list[int] | None:
    """Input-channel sizes [leading, per-modality...] of a fused conv1 weight, else None."""
    w0, w1, w2, w3, w4 = widths
    if our_key == "neck.0.weight":
        return [0, w3]
    if our_key.startswith("task_fusion.") and our_key.endswith(".0.weight"):
        return [w4, w3]
    for step, (up, skip) in enumerate(((w3, w2), (w2, w1), (w1, w0))):
        if our_key == f"decoder.{step}.0.weight":
            return [up, skip]
    return None


def _reorder_fused(weight: torch.Tensor, lead: int, width: int, modalities: tuple[str, ...]) -> torch.Tensor:
    """Input channels [lead, dvs, rgb] (authors) → [lead, rgb, dvs] (``modalities`` order)."""
    present = [m for m in _AUTHORS_FUSION_ORDER if m in modalities]
    parts = {m: weight[:, lead + i * width: lead + (i + 1) * width] for i, m in enumerate(present)}
    return torch.cat([weight[:, :lead], *(parts[m] for m in modalities)], dim=1)


def _check_keys(sd: Mapping[str, torch.Tensor], arch: str, source: str) -> None:
    expected, got = set(authors_keys(arch)), set(sd)
    missing, unexpected = sorted(expected - got), sorted(got - expected)
    if missing or unexpected:
        raise KeyError(
            f"{source}: not a state dict of the authors' {arch}: {len(missing)} missing keys "
            f"{missing[:8]}{' …' if len(missing) > 8 else ''}, {len(unexpected)} unexpected keys "
            f"{unexpected[:8]}{' …' if len(unexpected) > 8 else ''}"
        )


def _expected_rank(key: str) -> int:
    """4 for a conv weight (``….conv<k>.weight``, ``final_….weight``), 0 for a batch counter, else 1
    (biases and BatchNorm vectors)."""
    layer, tensor = key.rsplit(".", 1)
    if tensor == "num_batches_tracked":
        return 0
    is_conv = layer.rsplit(".", 1)[-1].startswith("conv") or layer.startswith("final_")
    return 4 if tensor == "weight" and is_conv else 1


def _check_tensors(sd: Mapping[str, torch.Tensor], arch: str, source: str) -> None:
    """Every entry a finite tensor of its layer's rank, before any is sliced or stacked."""
    for key in authors_keys(arch):
        value, expected = sd[key], _expected_rank(key)
        if not isinstance(value, torch.Tensor):
            raise ValueError(f"{source}: {key} is a {type(value).__name__}, expected a tensor")
        if value.dim() != expected:
            raise ValueError(f"{source}: {key} has shape {tuple(value.shape)} ({value.dim()}-D), expected a "
                             f"{expected}-D tensor")
        if value.is_floating_point() and not bool(torch.isfinite(value).all()):
            bad = int((~torch.isfinite(value)).sum())
            raise ValueError(f"{source}: {key} holds {bad} non-finite value(s) (NaN or inf) of {value.numel()}")


@torch.no_grad()
def from_authors_state_dict(
    state_dict: Mapping[str, torch.Tensor],
    arch: str = "A1",
    *,
    front_scale_fold: bool = True,
    dtype: torch.dtype = torch.float32,
    source: str = "state_dict",
    **options,
) -> MultiViewNet:
    """A ``MultiViewNet`` computing what the authors' ``arch`` computes (see the module docstring).

    Widths are read from the weights' shapes. ``options`` go to ``MultiViewNet`` (e.g.
    ``dropout``); the model is returned in eval mode. Wrong keys → KeyError, wrong shapes →
    ValueError, both naming ``source``.
    """
    _check_keys(state_dict, arch, source)
    modalities = ARCH_MODALITIES[arch]
    _check_tensors(state_dict, arch, source)
    widths = _widths(state_dict)
    model = MultiViewNet(modalities=modalities, widths=widths, **options)
    ours = model.state_dict()
    converted: dict[str, torch.Tensor] = {}
    for our_key, authors, kind in _layout(arch):
        tensors = [torch.as_tensor(state_dict[a]) for a in authors]
        if kind == "shared":
            converted[our_key] = tensors[0].clone()
            continue
        if our_key == "encoders.rgb.0.0.weight":
            tensors = [_fold_input(t, view, front_scale_fold) for t, view in zip(tensors, VIEWS)]
        parts = _fused_parts(our_key, widths)
        if parts is not None and len(modalities) > 1:
            tensors = [_reorder_fused(t, parts[0], parts[1], modalities) for t in tensors]
        odd = [(a, tuple(t.shape)) for a, t in zip(authors, tensors) if t.shape != tensors[0].shape]
        if odd:
            raise ValueError(f"{source}: {odd[0][0]} has shape {odd[0][1]}, but {authors[0]} (stacked with it into "
                             f"{our_key}) has {tuple(tensors[0].shape)}")
        value = torch.cat(tensors, dim=0) if len(tensors) > 1 else tensors[0]
        if value.shape != ours[our_key].shape:
            raise ValueError(f"{source}: {authors[0]}{' …' if len(authors) > 1 else ''} gives {our_key} of shape "
                             f"{tuple(value.shape)}, expected {tuple(ours[our_key].shape)} for widths {widths}")
        converted[our_key] = value.to(ours[our_key].dtype if kind == "shared" else dtype)
    model = model.to(dtype)
    model.load_state_dict(converted)
    return model.eval()


def _fold_input(weight: torch.Tensor, view: str, front_scale_fold: bool) -> torch.Tensor:
    """First RGB conv of one view: BGR → RGB input channels, and /s → /255 when folding the scale."""
    rgb_weight = weight.flip(1)  # input channel c of ours is channel 2 − c of theirs
    scale = 255.0 / AUTHORS_INPUT_SCALE[view] if front_scale_fold else 1.0  # side views: 255/255 = 1
    return rgb_weight.double().mul(scale).to(weight.dtype)


def load_authors_checkpoint(path: str | Path, arch: str | None = None, **options) -> MultiViewNet:
    """``from_authors_state_dict`` of a ``model_weights.pth``; ``arch`` inferred from the keys when None."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"authors' checkpoint not found: {path}")
    state_dict = read_torch_file(path, "authors' checkpoint")  # weights_only: no code in the file runs
    if not is_authors_state_dict(state_dict):
        keys = list(state_dict)[:5] if isinstance(state_dict, Mapping) else type(state_dict).__name__
        raise KeyError(f"{path}: not a state dict of the authors' A0/A1 (no conv0_0_bgr_f / conv_neck keys; "
                       f"first keys: {keys})")
    return from_authors_state_dict(state_dict, arch or infer_authors_arch(state_dict), source=str(path), **options)

"""Model size and cost: trainable parameters and multiply-accumulates (MACs).

MACs are counted with forward hooks on every ``nn.Conv2d`` (out elements × in_ch/groups ×
kh × kw, i.e. per output element one MAC per weight it touches; biases, BatchNorm,
activations, pooling and upsampling are not counted) and ``nn.Linear`` (out elements ×
in_features). Pass a batch of one to get the cost of one sample.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

__all__ = ["count_parameters", "count_macs"]


def count_parameters(model: nn.Module) -> int:
    """Number of trainable (``requires_grad``) parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def _conv_macs(module: nn.Conv2d, output: torch.Tensor) -> int:
    kh, kw = module.kernel_size
    return output.numel() * (module.in_channels // module.groups) * kh * kw


def _linear_macs(module: nn.Linear, output: torch.Tensor) -> int:
    return output.numel() * module.in_features


@torch.no_grad()
def count_macs(model: nn.Module, inputs: Any) -> int:
    """MACs of ``model(inputs)`` (convs and linears), for the batch in ``inputs``.

    The model runs once in eval mode (its mode is restored afterwards).
    """
    total = 0

    def hook(module: nn.Module, _args: Any, output: torch.Tensor) -> None:
        nonlocal total
        total += _conv_macs(module, output) if isinstance(module, nn.Conv2d) else _linear_macs(module, output)

    handles = [m.register_forward_hook(hook) for m in model.modules() if isinstance(m, (nn.Conv2d, nn.Linear))]
    was_training = model.training
    try:
        model.eval()
        model(inputs)
    finally:
        model.train(was_training)
        for handle in handles:
            handle.remove()
    return total

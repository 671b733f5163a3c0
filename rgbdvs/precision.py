"""Numeric precision of training and inference: ``"fp32"`` (default) or ``"bf16"``.

``bf16`` is autocast (CPU: oneDNN, whose convolutions use the AMX / AVX512-BF16 units where
the CPU has them; CUDA: tensor cores): convolutions and matmuls run in bfloat16, while the
weights, the optimizer state, BatchNorm statistics and (by the callers' ``.float()``) the
losses and metrics stay float32. Autocast casts the float32 master weights to bfloat16 on
the fly inside each op, so nothing is ever stored in bfloat16.

Where the hardware has no fast bfloat16, ``autocast`` still works (emulated, usually slower
than float32) and warns once, so a slow bf16 run is never a silent surprise.
"""

from __future__ import annotations

import contextlib
import warnings
from functools import lru_cache
from typing import ContextManager

import torch

__all__ = ["PRECISIONS", "autocast", "check_precision", "has_fast_bf16", "AUTOCAST_DTYPE"]

PRECISIONS = ("fp32", "bf16")
AUTOCAST_DTYPE = {"bf16": torch.bfloat16}
# /proc/cpuinfo flags of x86 CPUs with bfloat16 matrix or vector instructions.
FAST_BF16_CPU_FLAGS = ("amx_bf16", "avx512_bf16")

_warned: set[str] = set()


def check_precision(precision: str) -> str:
    """Return ``precision`` if it is one of ``PRECISIONS``; else ValueError naming the allowed ones."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    return precision


@lru_cache(maxsize=1)
def _cpu_flags() -> frozenset[str]:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    return frozenset(line.split(":", 1)[1].split())
    except OSError:
        pass
    return frozenset()


def has_fast_bf16(device: str | torch.device = "cpu") -> bool:
    """Whether ``device`` computes bfloat16 convolutions/matmuls in hardware.

    CPU: an AMX-BF16 or AVX512-BF16 flag in /proc/cpuinfo; where there is no cpuinfo, oneDNN's
    own report. CUDA: ``torch.cuda.is_bf16_supported()``.
    """
    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    if device.type != "cpu":
        return False
    flags = _cpu_flags()
    if flags:
        return any(flag in flags for flag in FAST_BF16_CPU_FLAGS)
    try:  # no /proc/cpuinfo (not Linux): ask oneDNN; an internal op, absent in some builds
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


def autocast(device: str | torch.device, precision: str = "fp32") -> ContextManager:
    """The context to run a forward pass in: nothing for ``"fp32"``, bfloat16 autocast for ``"bf16"``."""
    check_precision(precision)
    device = torch.device(device)
    if precision == "fp32":
        return contextlib.nullcontext()
    if device.type not in ("cpu", "cuda"):
        raise ValueError(f"precision {precision!r}: autocast supports devices 'cpu' and 'cuda', got {device}")
    if not has_fast_bf16(device) and device.type not in _warned:
        _warned.add(device.type)
        warnings.warn(
            f"precision 'bf16' on {device}: this hardware has no fast bfloat16 "
            f"(CPU flags {FAST_BF16_CPU_FLAGS} / CUDA bf16), so bf16 runs emulated and likely slower than fp32",
            RuntimeWarning,
            stacklevel=2,
        )
    return torch.autocast(device.type, dtype=AUTOCAST_DTYPE[precision])


def full_precision(outputs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Autocast's bfloat16/float16 outputs as float32, for losses and metrics; float32 and float64
    (the authors' precision) outputs are left as they are."""
    return {k: v.float() if v.dtype in (torch.bfloat16, torch.float16) else v for k, v in outputs.items()}

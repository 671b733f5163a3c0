"""Numeric precision of training and inference: ``"fp32"`` (default) or ``"bf16"``.

``bf16`` is autocast (CPU: oneDNN, whose convolutions use the AMX / AVX512-BF16 units where
the CPU has them; CUDA: tensor cores): convolutions and matmuls run in bfloat16, while the
weights, the optimizer state, BatchNorm statistics and (by the callers' ``.float()``) the
losses and metrics stay float32. Autocast casts the float32 master weights to bfloat16 on
the fly inside each op, so nothing is ever stored in bfloat16.

Where the CPU has no fast bfloat16 (no AMX, no AVX512-BF16), oneDNN's bfloat16 convolutions
are emulated and 7-10x slower than float32. There ``autocast`` keeps the same numerics with
float32 kernels instead (``bf16_kernels`` "fp32-emulated"): each convolution/matmul that autocast
runs in bfloat16 gets its operands rounded to bfloat16, computes in float32 (a product of two
bfloat16 numbers is exact in float32, and the hardware kernels accumulate in float32 too) and
rounds its output to bfloat16; backward rounds the gradients at the same points. It differs from
AMX or tensor cores only in the order of the float32 sums. ``RGBDVS_BF16_KERNELS=native`` forces
torch's own kernels (which then warn once that they are slow); ``=fp32-emulated`` forces the
emulation anywhere.
"""

from __future__ import annotations

import contextlib
import os
import warnings
from functools import lru_cache
from typing import ContextManager

import torch
from torch.overrides import TorchFunctionMode

__all__ = ["PRECISIONS", "BF16_KERNELS", "autocast", "bf16_is_slow", "bf16_kernels", "check_precision",
           "has_fast_bf16", "AUTOCAST_DTYPE"]

PRECISIONS = ("fp32", "bf16")
AUTOCAST_DTYPE = {"bf16": torch.bfloat16}
# /proc/cpuinfo flags of x86 CPUs with bfloat16 matrix or vector instructions.
FAST_BF16_CPU_FLAGS = ("amx_bf16", "avx512_bf16")

BF16_KERNELS = ("native", "fp32-emulated")  # how a bf16 convolution is computed: rgbdvs.precision.bf16_kernels
BF16_KERNELS_ENV = "RGBDVS_BF16_KERNELS"  # "auto" (default), or one of BF16_KERNELS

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


# The CPU features that decide how fast a convolution runs here, as /proc/cpuinfo names them.
KERNEL_FLAGS = (("avx2", "AVX2"), ("avx512f", "AVX512"), ("avx512_bf16", "AVX512-BF16"), ("amx_bf16", "AMX"))


def cpu_kernel_flags() -> str:
    """The CPU's kernel features from /proc/cpuinfo, e.g. "AVX2, AVX512, AVX512-BF16, no AMX", so
    that a speed is named by the instructions it ran on, not only by the CPU's marketing name;
    "unknown" without cpuinfo. No ";" in it: tables join several machines' names with "; "."""
    flags = _cpu_flags()
    if not flags:
        return "unknown"
    return ", ".join(name if flag in flags else f"no {name}" for flag, name in KERNEL_FLAGS)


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


def bf16_kernels(device: str | torch.device = "cpu") -> str:
    """Which kernels compute bf16 on ``device``: ``"native"`` (torch's: AMX / AVX512-BF16 through
    oneDNN, CUDA tensor cores) or ``"fp32-emulated"`` (float32 kernels on bfloat16-rounded operands,
    ``Bf16Operands``). By default native where the hardware is fast (``has_fast_bf16``) and on CUDA,
    emulated on a CPU without it; ``$RGBDVS_BF16_KERNELS`` overrides."""
    choice = os.environ.get(BF16_KERNELS_ENV, "auto")
    if choice not in ("auto", *BF16_KERNELS):
        raise ValueError(f"${BF16_KERNELS_ENV} must be 'auto' or one of {BF16_KERNELS}, got {choice!r}")
    if choice != "auto":
        return choice
    device = torch.device(device)
    return "fp32-emulated" if device.type == "cpu" and not has_fast_bf16(device) else "native"


def bf16_is_slow(device: str | torch.device = "cpu") -> bool:
    """Whether bf16 would run far slower than fp32 on ``device``: torch's own kernels asked for
    (``bf16_kernels``) on hardware without fast bfloat16."""
    return bf16_kernels(device) == "native" and not has_fast_bf16(device)


# The ops that torch's autocast runs in bfloat16 and that a model may call: convolutions and matmuls.
_LOW_PRECISION_OPS = frozenset({
    torch.conv1d, torch.conv2d, torch.conv3d, torch.conv_transpose1d, torch.conv_transpose2d,
    torch.conv_transpose3d, torch.nn.functional.linear, torch.matmul, torch.mm, torch.bmm, torch.addmm,
    torch.baddbmm, torch.addbmm, torch.Tensor.matmul, torch.Tensor.__matmul__, torch.Tensor.__rmatmul__,
    torch.Tensor.mm, torch.Tensor.bmm,
})


def _to_bf16_grid(value):
    """A float32/float16/bfloat16 tensor rounded to bfloat16 and held as float32 (exact); else unchanged."""
    if isinstance(value, torch.Tensor) and value.dtype in (torch.float32, torch.float16, torch.bfloat16):
        return value.to(torch.bfloat16).float()
    if isinstance(value, (list, tuple)):
        return type(value)(_to_bf16_grid(v) for v in value)
    return value


class Bf16Operands(TorchFunctionMode):
    """Inside bfloat16 autocast: compute autocast's bfloat16 ops with float32 kernels.

    Operands are rounded to bfloat16, the op runs in float32 (exact products, float32 sums, as
    the bfloat16 hardware does) and its output is rounded to bfloat16, so the op returns what a
    bfloat16 kernel returns up to the order of the sums. Autograd rounds each gradient at the
    same casts. Every other op runs under autocast as usual. Float64 calls are left alone, as
    autocast leaves them."""

    def __torch_function__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        if func not in _LOW_PRECISION_OPS or not torch.is_autocast_enabled("cpu") or any(
                isinstance(a, torch.Tensor) and a.dtype == torch.float64 for a in (*args, *kwargs.values())):
            return func(*args, **kwargs)
        with torch.autocast("cpu", enabled=False):
            out = func(*_to_bf16_grid(args), **{k: _to_bf16_grid(v) for k, v in kwargs.items()})
        return out.to(torch.bfloat16)


@contextlib.contextmanager
def _emulated_autocast(dtype: torch.dtype):
    with torch.autocast("cpu", dtype=dtype), Bf16Operands():
        yield


def autocast(device: str | torch.device, precision: str = "fp32", *, kernels: str | None = None) -> ContextManager:
    """The context to run a forward pass in: nothing for ``"fp32"``, bfloat16 autocast for ``"bf16"``,
    computed by ``kernels`` (one of ``BF16_KERNELS``; None: ``bf16_kernels(device)``)."""
    check_precision(precision)
    device = torch.device(device)
    if precision == "fp32":
        return contextlib.nullcontext()
    if device.type not in ("cpu", "cuda"):
        raise ValueError(f"precision {precision!r}: autocast supports devices 'cpu' and 'cuda', got {device}")
    kernels = bf16_kernels(device) if kernels is None else kernels
    if kernels not in BF16_KERNELS:
        raise ValueError(f"kernels must be one of {BF16_KERNELS} or None, got {kernels!r}")
    if kernels == "fp32-emulated":
        if device.type != "cpu":
            raise ValueError(f"bf16 kernels 'fp32-emulated' are for the CPU, got device {device}")
        return _emulated_autocast(AUTOCAST_DTYPE[precision])
    if not has_fast_bf16(device) and device.type not in _warned:
        _warned.add(device.type)
        warnings.warn(
            f"precision 'bf16' on {device}: this hardware has no fast bfloat16 "
            f"(CPU flags {FAST_BF16_CPU_FLAGS} / CUDA bf16), so torch's bf16 kernels run emulated and likely "
            f"slower than fp32 (${BF16_KERNELS_ENV}=native; unset it for the fast float32-kernel emulation)",
            RuntimeWarning,
            stacklevel=2,
        )
    return torch.autocast(device.type, dtype=AUTOCAST_DTYPE[precision])


def full_precision(outputs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Autocast's bfloat16/float16 outputs as float32, for losses and metrics; float32 and float64
    (the authors' precision) outputs are left as they are."""
    return {k: v.float() if v.dtype in (torch.bfloat16, torch.float16) else v for k, v in outputs.items()}

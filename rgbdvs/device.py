"""The device a verb is asked to run on, refused before any work where this torch build lacks it."""

from __future__ import annotations

import torch


def check_device(device: str | None) -> None:
    """Refuse a device this torch build cannot use (before any work, not after the data is read)."""
    if device is None:
        return
    try:
        kind = torch.device(device).type
    except (RuntimeError, TypeError) as exc:
        raise ValueError(f"unknown device {device!r} ({exc}); allowed: cpu, cuda, cuda:N, mps") from exc
    if kind == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {device!r}: no CUDA device (torch.cuda.is_available() is False in this torch "
                         "build); use --device cpu")
    if kind == "mps" and not (hasattr(torch.backends, "mps") and torch.backends.mps.is_available()):
        raise ValueError(f"device {device!r}: MPS is not available here; use --device cpu")
    if kind not in ("cpu", "cuda", "mps"):
        raise ValueError(f"device {device!r}: allowed: cpu, cuda, cuda:N, mps")

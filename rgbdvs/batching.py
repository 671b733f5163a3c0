"""Batches (DEVELOPERS.md "Data contracts"): collation, device transfer, the model's inputs.

The one ``collate`` of the package: training, evaluation and the figures all batch with it.
"""

from __future__ import annotations

from typing import Any

import torch

from rgbdvs.constants import MODALITY_CHANNELS


def collate(samples: list[dict[str, Any]]) -> dict[str, Any]:
    """Stack the tensors of samples (V, C, H, W) into a batch (B, V, C, H, W); ``meta`` becomes a
    dict of lists (None where a sample lacks a key: meta keys vary, e.g. only foggy samples have
    a visibility)."""
    if not samples:
        raise ValueError("collate: empty batch")
    batch: dict[str, Any] = {k: torch.stack([torch.as_tensor(s[k]) for s in samples])
                             for k in samples[0] if k != "meta"}
    keys = dict.fromkeys(k for s in samples for k in s.get("meta", {}))
    batch["meta"] = {k: [s.get("meta", {}).get(k) for s in samples] for k in keys}
    return batch


def to_device(batch: dict[str, Any], device: torch.device | str) -> dict[str, Any]:
    """Tensors of ``batch`` on ``device``; other values (``meta``) as they are."""
    return {k: v.to(device, non_blocking=True) if torch.is_tensor(v) else v for k, v in batch.items()}


def model_inputs(batch: dict[str, Any]) -> dict[str, torch.Tensor]:
    """The modality entries of a batch: what every model takes."""
    return {k: batch[k] for k in MODALITY_CHANNELS if k in batch}

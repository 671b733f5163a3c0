"""The one checkpoint format of the package, built, written and read here only.

A checkpoint is a dict that holds what is needed to rebuild its model:

- ``model``: the state dict; ``config``: the run's ``TrainConfig.to_dict()`` (its ``model`` and
  ``model_options`` name the architecture in ``rgbdvs.models``); ``epoch`` and ``val_tm``: when
  it was taken and its validation total metric.
- Resume checkpoints (``last.pt``) add ``optimizer``, ``schedule``, ``log`` (the epoch rows so
  far) and ``rng`` (``rgbdvs.rng.rng_state()``); ``best.pt`` holds the first four keys only.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import torch
from torch import nn

from rgbdvs.fileio import atomic_write

REQUIRED = ("model", "config", "epoch", "val_tm")
RESUME = ("optimizer", "schedule", "log", "rng")


def build_checkpoint(model: nn.Module, config: Mapping[str, Any], *, epoch: int, val_tm: float,
                     **resume: Any) -> dict[str, Any]:
    """The checkpoint dict of ``model``; ``resume`` takes exactly the ``RESUME`` keys, or none."""
    if resume and set(resume) != set(RESUME):
        raise ValueError(f"build_checkpoint: resume state needs {RESUME}, got {sorted(resume)}")
    return {"model": model.state_dict(), "config": dict(config), "epoch": int(epoch), "val_tm": float(val_tm),
            **resume}


def save_checkpoint(checkpoint: Mapping[str, Any], path: str | Path) -> Path:
    """Write atomically: a crash mid-write never leaves a truncated checkpoint under ``path``."""
    missing = [k for k in REQUIRED if k not in checkpoint]
    if missing:
        raise ValueError(f"save_checkpoint: {path}: checkpoint lacks {missing}")
    return atomic_write(path, lambda tmp: torch.save(dict(checkpoint), tmp))


def load_checkpoint(path: str | Path, *, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a checkpoint; a missing, unreadable or incomplete file raises an error naming ``path``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"missing checkpoint: {path}")
    try:
        checkpoint = torch.load(path, map_location=map_location, weights_only=False)
    except Exception as exc:  # torch raises several types for a damaged file
        raise ValueError(f"could not read checkpoint {path} (truncated or corrupt): {exc}") from exc
    missing = [k for k in REQUIRED if not isinstance(checkpoint, dict) or k not in checkpoint]
    if missing:
        raise ValueError(f"checkpoint {path} lacks the keys {missing}")
    return checkpoint


def model_from_config(config: Mapping[str, Any], *, device: str | torch.device | None = None) -> nn.Module:
    """A fresh model of the architecture a (Train)config dict names, from ``rgbdvs.models``."""
    from rgbdvs.models import build_model  # imported late: the schedule needs no model code

    return build_model(config["model"], device=device, **config.get("model_options", {}))


def model_from_checkpoint(checkpoint: Mapping[str, Any] | str | Path, *,
                          device: str | torch.device = "cpu") -> nn.Module:
    """The model a checkpoint (dict or path) holds, with its weights, in eval mode on ``device``."""
    if not isinstance(checkpoint, Mapping):
        checkpoint = load_checkpoint(checkpoint, map_location=device)
    model = model_from_config(checkpoint["config"], device=device)
    model.load_state_dict(checkpoint["model"])
    return model.eval()

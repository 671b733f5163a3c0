"""The one checkpoint format of the package, built, written and read here only.

A checkpoint is a dict that holds what is needed to rebuild its model:

- ``model``: the state dict; ``config``: the run's ``TrainConfig.to_dict()`` (its ``model`` and
  ``model_options`` name the architecture in ``rgbdvs.models``); ``epoch`` and ``val_tm``: when
  it was taken and its validation total metric.
- Resume checkpoints (``last.pt``) add ``optimizer``, ``schedule``, ``log`` (the epoch rows so
  far), ``rng`` (``rgbdvs.rng.rng_state()``) and ``best`` (the best epoch's ``model``, ``epoch``
  and ``val_tm``, so that a deleted ``best.pt`` can be rebuilt); ``best.pt`` holds the first
  four keys only.
- The compact form (``save_compact``/``load_compact``): a finished run's best weights as
  float16 with config and metadata, a few MB, committed under ``results/<scale>/runs/``.

Every file is read with ``torch.load(weights_only=True)`` (``safe_torch_load``): a checkpoint
holds tensors, numbers, strings and plain containers only, so reading one never runs code that a
crafted file carries; anything else is refused, naming the file.
"""

from __future__ import annotations

import hashlib
import io
import pickle
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch
from torch import nn

from rgbdvs.fileio import atomic_write

REQUIRED = ("model", "config", "epoch", "val_tm")
RESUME = ("optimizer", "schedule", "log", "rng", "best")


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
    return atomic_write(path, lambda tmp: _torch_save(dict(checkpoint), tmp))


def _torch_save(obj: Any, path: Path) -> None:
    # Through a file object: given a path, torch names the zip archive after the (random) temp
    # file, so the same weights would give different bytes and sha256 on every write.
    with open(path, "wb") as f:
        torch.save(obj, f)


# Some resume states hold numpy's MT19937 key as a uint32 array rather than the plain numbers
# ``rng.rng_state`` writes, and runs in progress resume from them. These four build an
# array from a dtype and bytes and call nothing else, so they are allowed while reading; no
# other global is.
_LEGACY_NUMPY_ARRAY = (np._core.multiarray._reconstruct, np.ndarray, np.dtype, np.dtypes.UInt32DType)


class UnsafeCheckpoint(ValueError):
    """A file that holds something other than tensors, numbers, strings and plain containers."""


def safe_torch_load(source: str | Path | bytes, name: str | Path, what: str = "checkpoint", *,
                    map_location: str | torch.device = "cpu") -> Any:
    """``torch.load(weights_only=True)`` of a path or of bytes read from ``name``: no code in the
    file runs. A file that needs anything else (a pickled object, a function) raises
    ``UnsafeCheckpoint``, a damaged one ``ValueError``, both naming ``name``."""
    stream = io.BytesIO(source) if isinstance(source, bytes) else source
    try:
        with torch.serialization.safe_globals(list(_LEGACY_NUMPY_ARRAY)):
            return torch.load(stream, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as exc:  # what weights_only raises for a global it does not allow
        detail = next((line.strip() for line in str(exc).splitlines() if "GLOBAL" in line or "Unsupported" in line),
                      str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
        raise UnsafeCheckpoint(f"refused {what} {name}: it holds more than tensors, numbers, strings and "
                               f"containers ({detail[:200]}); nothing in it was run") from None
    except Exception as exc:  # torch raises several types for a damaged file
        raise ValueError(f"could not read {what} {name} (truncated or corrupt): {str(exc)[:500]}") from exc


def read_torch_file(path: str | Path, what: str = "checkpoint", *,
                    map_location: str | torch.device = "cpu") -> Any:
    """``safe_torch_load`` of a file we or the authors wrote; a missing, damaged or unsafe file raises
    an error naming it."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"missing {what}: {path}")
    return safe_torch_load(path, path, what, map_location=map_location)


def load_checkpoint(path: str | Path, *, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a checkpoint; a missing, unreadable or incomplete file raises an error naming ``path``."""
    path = Path(path)
    checkpoint = read_torch_file(path, "checkpoint", map_location=map_location)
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


# --- the compact form of a finished run's best checkpoint (committed under results/) -------

COMPACT_FORMAT = "rgbdvs-compact-1"


def save_compact(checkpoint: Mapping[str, Any], path: str | Path, *, metadata: Mapping[str, Any] | None = None) -> str:
    """Write the weights of ``checkpoint`` as float16 with its config, epoch, val_tm and ``metadata``
    (atomically); return the file's sha256, which the committed run's manifest records.

    Only floating tensors are halved (integer buffers such as BatchNorm's counter stay exact).
    """
    missing = [k for k in REQUIRED if k not in checkpoint]
    if missing:
        raise ValueError(f"save_compact: {path}: checkpoint lacks {missing}")
    weights = {k: (v.detach().to("cpu", torch.float16) if v.is_floating_point() else v.detach().cpu())
               for k, v in checkpoint["model"].items()}
    compact = {"format": COMPACT_FORMAT, "model": weights, "config": dict(checkpoint["config"]),
               "epoch": int(checkpoint["epoch"]), "val_tm": float(checkpoint["val_tm"]),
               "metadata": dict(metadata or {})}
    atomic_write(path, lambda tmp: _torch_save(compact, tmp))
    return sha256_of(path)


def load_compact(path: str | Path, *, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """A compact checkpoint as an ordinary checkpoint dict, its weights back in float32
    (``model_from_checkpoint`` then rebuilds a float32 model); errors name ``path``."""
    path = Path(path)
    compact = read_torch_file(path, "compact checkpoint", map_location=map_location)
    if not isinstance(compact, dict) or compact.get("format") != COMPACT_FORMAT:
        found = compact.get("format") if isinstance(compact, dict) else type(compact).__name__
        raise ValueError(f"{path} is not a compact checkpoint ({COMPACT_FORMAT}); found {found!r}")
    weights = {k: (v.float() if v.is_floating_point() else v) for k, v in compact["model"].items()}
    return {"model": weights, "config": compact["config"], "epoch": compact["epoch"], "val_tm": compact["val_tm"],
            "metadata": compact.get("metadata", {})}


def sha256_of(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            h.update(chunk)
    return h.hexdigest()

"""Random state of a training run: seeding, saving and restoring every generator it uses."""

from __future__ import annotations

import random
from typing import Any

import numpy as np
import torch


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def rng_state() -> dict[str, Any]:
    """The state of Python's, numpy's, torch's (and CUDA's) global generators, as tensors, numbers,
    strings and tuples only (what ``torch.load(weights_only=True)`` reads back)."""
    state = {"torch": torch.get_rng_state(), "numpy": _numpy_state(), "python": random.getstate()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _numpy_state() -> tuple:
    """numpy's legacy state tuple with its uint32 key array as a list of ints."""
    name, key, pos, has_gauss, gauss = np.random.get_state()
    return name, [int(k) for k in key], int(pos), int(has_gauss), float(gauss)


def set_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    name, key, *rest = state["numpy"]  # key: a list (or, in some resume states, a uint32 array)
    np.random.set_state((name, np.asarray(key, dtype=np.uint32), *rest))
    random.setstate(state["python"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def epoch_generator(seed: int, epoch: int) -> torch.Generator:
    """The shuffling RNG of one epoch, a function of (seed, epoch) only: resuming needs no loader state."""
    g = torch.Generator()
    g.manual_seed(int(np.random.SeedSequence([seed, epoch]).generate_state(1, dtype=np.uint64)[0] >> 1))
    return g

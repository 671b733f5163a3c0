"""Models: the paper's A0/A1 (``MultiViewNet``), its plain per-view reference, and W-Net.

>>> model = build_model("A1")                      # RGB + DVS, float32, CPU
>>> model = build_model("W-Net", width=0.125)      # 4 reduced W-Nets, one per view

``MODEL_REGISTRY`` is the one registry of model names; tests add stand-ins to it with
``monkeypatch.setitem(MODEL_REGISTRY, "tiny", TinyNet)``.
"""

from __future__ import annotations

from functools import partial
from typing import Any, Callable

import torch
from torch import nn

from rgbdvs.models.authors import from_authors_state_dict, load_authors_checkpoint
from rgbdvs.models.multiview import MultiViewNet
from rgbdvs.models.profile import count_macs, count_parameters
from rgbdvs.models.reference import ReferenceMultiViewNet, load_from_fast
from rgbdvs.models.wnet import MultiViewWNet, WNet

__all__ = [
    "MODEL_REGISTRY",
    "build_model",
    "MultiViewNet",
    "ReferenceMultiViewNet",
    "MultiViewWNet",
    "WNet",
    "load_from_fast",
    "from_authors_state_dict",
    "load_authors_checkpoint",
    "count_parameters",
    "count_macs",
]

# name → constructor; keyword options of build_model go to the constructor.
MODEL_REGISTRY: dict[str, Callable[..., nn.Module]] = {
    "A0": partial(MultiViewNet, modalities=("rgb",)),
    "A1": partial(MultiViewNet, modalities=("rgb", "dvs")),
    "W-Net": MultiViewWNet,
}


def build_model(
    name: str, *, device: torch.device | str | None = None, dtype: torch.dtype = torch.float32, **options: Any
) -> nn.Module:
    """Build a registered model (``MODEL_REGISTRY``) on ``device`` in ``dtype``.

    ``options`` go to the model's constructor (e.g. ``dropout=0.0`` for A0/A1,
    ``width=0.125`` for W-Net). Unknown names raise a KeyError listing the valid ones.
    """
    try:
        constructor = MODEL_REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown model {name!r}; valid names: {', '.join(MODEL_REGISTRY)}") from None
    return constructor(**options).to(device=device, dtype=dtype)

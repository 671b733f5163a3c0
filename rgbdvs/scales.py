"""Named experiment scales: how much data, how many epochs and seeds a reproduction uses.

``paper`` is the paper's setting (4000/1000/1000 samples per set at 128 px, early stopping
only, for a GPU); ``medium`` and ``ci`` shrink it so that it runs on a few CPU cores.
Pick one by name, or through the environment variable ``RGBDVS_SCALE``.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass

ENV_VAR = "RGBDVS_SCALE"
DEFAULT_SCALE = "ci"


@dataclass(frozen=True)
class Scale:
    name: str
    image_size: int
    sizes: dict[str, int]  # samples per split of each set: {"train", "val", "test"}
    max_epochs: int | None  # A0/A1 cap; None = train until early stopping (the paper)
    seeds: tuple[int, ...]  # A0/A1 training seeds
    wnet_width: float  # channel multiplier of the W-Net stand-in (1.0 = the W-Net paper's)
    wnet_max_epochs: int | None
    wnet_batch_size: int = 2  # the W-Net paper's batch size
    wnet_seeds: tuple[int, ...] = (0,)  # W-Net is the expensive one: one seed unless asked
    batch_size: int = 16  # A0/A1, the paper's
    eval_samples: int | None = None  # test samples evaluated (None = the whole test split)
    fps_warmup: int = 5
    fps_repeats: int = 30
    workers: int = 0  # DataLoader workers (0: load in the training process; best on 2 cores)
    data_workers: int | None = None  # data-generation processes (None: all cores)
    data_seed: int = 0

    def __post_init__(self) -> None:
        missing = {"train", "val", "test"} - set(self.sizes)
        if missing:
            raise ValueError(f"Scale {self.name!r}: sizes lacks splits {sorted(missing)}")

    def to_dict(self) -> dict:
        return asdict(self)


SCALES: dict[str, Scale] = {
    # A few minutes on 2 CPU cores, data generation included: a smoke test of the pipeline.
    "ci": Scale(
        name="ci",
        image_size=64,
        sizes={"train": 48, "val": 16, "test": 16},
        max_epochs=4,
        seeds=(0,),
        wnet_width=0.125,
        wnet_max_epochs=2,
        batch_size=16,
        fps_warmup=2,
        fps_repeats=5,
    ),
    # About two hours on 2 CPU cores (measured: REPORT.md): enough epochs and seeds to see
    # the A0/A1 ordering and its spread across seeds.
    "medium": Scale(
        name="medium",
        image_size=64,
        sizes={"train": 800, "val": 200, "test": 200},
        max_epochs=12,
        seeds=(0, 1, 2),
        wnet_width=0.125,
        wnet_max_epochs=6,
        fps_repeats=50,
    ),
    # The paper's setting, for a GPU.
    "paper": Scale(
        name="paper",
        image_size=128,
        sizes={"train": 4000, "val": 1000, "test": 1000},
        max_epochs=None,
        seeds=(0,),
        wnet_width=1.0,
        wnet_max_epochs=None,
        fps_warmup=20,
        fps_repeats=200,
        workers=8,
    ),
}


def get_scale(name: str | None = None) -> Scale:
    """The scale called ``name``, else the one named by $RGBDVS_SCALE, else ``ci``."""
    name = name or os.environ.get(ENV_VAR) or DEFAULT_SCALE
    if name not in SCALES:
        raise KeyError(f"unknown scale {name!r}; known scales: {', '.join(SCALES)}")
    return SCALES[name]

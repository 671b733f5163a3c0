"""Tiny stand-ins for the real models and data, shared by the training, evaluation and
reproduce tests: a per-view 1×1-conv net with the models' dict interface, and random samples
in the sample format."""

from __future__ import annotations

import torch
from torch import nn
from torch.utils.data import Dataset

from rgbdvs.train import TrainConfig

TIME_OF_DAY = ("morning", "noon", "evening", "night")
WEATHER = ("sunny", "rainy", "foggy", "cloudy")


class TinyNet(nn.Module):
    """Per-view 1×1 convs: rgb (+dvs) → depth (ReLU), seg (sigmoid); dropout so RNG state matters."""

    def __init__(self, use_dvs: bool = True, hidden: int = 4, nan: bool = False) -> None:
        super().__init__()
        self.use_dvs, self.nan = use_dvs, nan
        self.body = nn.Sequential(nn.Conv2d(5 if use_dvs else 3, hidden, 1), nn.ReLU(), nn.Dropout(0.2))
        self.depth = nn.Conv2d(hidden, 1, 1)
        self.seg = nn.Conv2d(hidden, 6, 1)

    def forward(self, inputs):
        x = torch.cat([inputs["rgb"], inputs["dvs"]], dim=2) if self.use_dvs else inputs["rgb"]
        b, v = x.shape[:2]
        h = self.body(x.flatten(0, 1))  # (B·V, hidden, H, W)
        depth = torch.relu(self.depth(h))
        if self.nan:
            depth = depth * float("nan")
        return {"depth": depth.unflatten(0, (b, v)), "seg": torch.sigmoid(self.seg(h)).unflatten(0, (b, v))}



class RandomSamples(Dataset):
    """``n`` random samples in the sample format (V=4), reproducible from ``seed``."""

    def __init__(self, n: int = 12, *, size: int = 8, seed: int = 0) -> None:
        g = torch.Generator().manual_seed(seed)
        self.items = []
        for i in range(n):
            self.items.append({
                "rgb": torch.rand(4, 3, size, size, generator=g),
                "dvs": (torch.rand(4, 2, size, size, generator=g) > 0.8).float(),
                "depth": torch.rand(4, 1, size, size, generator=g),
                "seg": (torch.rand(4, 6, size, size, generator=g) > 0.6).float(),
                "meta": {"index": i, "town": "town02", "region": 1,
                         "weather": WEATHER[i % 4], "time_of_day": TIME_OF_DAY[(i // 4) % 4]},
            })

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, i: int):
        return self.items[i]


def tiny_config(**overrides) -> TrainConfig:
    settings = dict(model="tiny", batch_size=4, max_epochs=3, progress=False, seed=0)
    settings.update(overrides)
    return TrainConfig(**settings)

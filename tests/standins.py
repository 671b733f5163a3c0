"""Tiny stand-ins for the real models and data, shared by the training, evaluation and
workflow-verb tests: a per-view 1×1-conv net with the models' dict interface, random samples in
the sample format, a tiny scale, and a fake ``rgbdvs.data`` that serves random samples."""

from __future__ import annotations

import json
import sys
import types

import torch
from torch import nn
from torch.utils.data import Dataset

from rgbdvs.scales import Scale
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


# 6 + 4 + 4 samples of 8 px a set, two epochs, one seed: every job of a scale in seconds
TINY = Scale(name="tiny", image_size=8, sizes={"train": 6, "val": 4, "test": 4}, max_epochs=2, seeds=(0,),
             wnet_width=0.1, wnet_max_epochs=1, batch_size=3, fps_warmup=1, fps_repeats=2)
SEEDS = {(s, split): i for i, (s, split) in enumerate((s, p) for s in "AB" for p in ("train", "val", "test"))}


def install_models(monkeypatch) -> None:
    """The tiny models under the real names (A0, A1, W-Net; the class-mean arms build A0 and A1)."""
    from rgbdvs.models import MODEL_REGISTRY

    monkeypatch.setitem(MODEL_REGISTRY, "A0", lambda: TinyNet(use_dvs=False))
    monkeypatch.setitem(MODEL_REGISTRY, "A1", lambda: TinyNet())
    monkeypatch.setitem(MODEL_REGISTRY, "W-Net", lambda width: TinyNet(hidden=2))


def install_fake_data(monkeypatch) -> list[str]:
    """A fake ``rgbdvs.data``: a set is its sizes, and serves ``RandomSamples``; returns the list
    of sets written, one entry a set, in order. (The verbs check a set's files, so they take the
    real generator's tiny sets instead.)"""
    from rgbdvs import data as real_data

    written: list[str] = []

    def write_dataset(root, set_name, *, sizes, seed, image_size, workers, progress, **settings):
        root.mkdir(parents=True, exist_ok=True)
        (root / "sizes.json").write_text(json.dumps({"sizes": sizes, "image_size": image_size}))
        written.append(set_name)

    class AuthorsLayoutDataset(RandomSamples):
        def __init__(self, root, folder):
            set_name, split = folder
            info = json.loads((root / "sizes.json").read_text())
            super().__init__(info["sizes"][split], size=info["image_size"], seed=SEEDS[set_name, split])

    fake = types.ModuleType("rgbdvs.data")
    fake.write_dataset, fake.AuthorsLayoutDataset = write_dataset, AuthorsLayoutDataset
    fake.journal_path = real_data.journal_path
    fake.dataset_meta = real_data.dataset_meta  # reads the stand-ins' metadata alike
    monkeypatch.setitem(sys.modules, "rgbdvs.data", fake)
    return written


def install_scales(monkeypatch, *scales: Scale) -> None:
    """``scales`` (default: TINY) among the named ones, as ``--scale`` takes them."""
    from rgbdvs.scales import SCALES

    for scale in scales or (TINY,):
        monkeypatch.setitem(SCALES, scale.name, scale)

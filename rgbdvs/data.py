"""The authors' on-disk layout (DEVELOPERS.md): writer and torch Dataset.

Layout written by `write_dataset` (one root holds both sets, as the authors' release):
```
<root>/TrSet|VaSet|TeSet/rgb_<s>/<id>.png             RGB, stored so cv2.imread gives BGR
<root>/.../dvs_<s>/<id>.png                           B = positive, G = 0, R = negative
<root>/.../depth_<s>/<id>.png                         8-bit CARLA log depth
<root>/.../segmentation_<s>_min/<id-stem>_<S>.npy     (6, S, S) uint8 0/1, S = image size
<root>/.../events_<s>/<id-stem>.npy                   raw events, events.EVENT_DTYPE
<root>/.../meta/<id-stem>.json                        per-sample metadata (written last)
<root>/Tr1|Tr2|Va1|Va2|Te1|Te2/data_infon.yml         file ids of one town's split
<root>/<same folder>/metadata.csv                     file_id, set, split, town, weather, ...
```
<s> is the view suffix (f, l, ri, r). File ids are numeric, `<town digit><index:06d>.png`
(town01 sample 12 → `1000012.png`), so ids never collide across towns in one split folder.
The authors name masks `<stem>_128.npy`; we write `_<image size>` (the same at 128) and
record `image_size` in the YAML so that a reader finds them at other sizes too.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np
import torch
import yaml
from torch.utils.data import Dataset

from rgbdvs.constants import CLASSES, VIEW_SUFFIX, VIEWS
from rgbdvs.encoding import PALETTE, image_to_tensor, uint8_to_unit
from rgbdvs.events import EVENT_DTYPE, rasterize
from rgbdvs.fileio import atomic_write
from rgbdvs.splits import DEFAULT_SIZES, SPLITS, check_set, split_spec

if TYPE_CHECKING:  # the renderer is imported only by the writer, when it generates
    from rgbdvs.synthetic.generate import Sample

SPLIT_DIR = {"train": "TrSet", "val": "VaSet", "test": "TeSet"}
SPLIT_PREFIX = {"train": "Tr", "val": "Va", "test": "Te"}
SPLIT_KEY = {"train": "train_idx", "val": "val_idx", "test": "test_idx"}
YAML_NAME = "data_infon.yml"
META_COLUMNS = ("file_id", "set", "split", "town", "region", "weather", "time_of_day", "ego_speed",
                "index", "seed", "exposure_gain", "image_size", "visibility_m")
# Written only where a sample has it, so that sets made before it existed stay byte-identical:
# "dvs_source" is recorded for "carla" and absent for "linear" (the only source there was).
OPTIONAL_META_COLUMNS = ("dvs_source",)
LEGACY_DVS_SOURCE = "linear"
_META_TYPES = {"index": int, "seed": int, "image_size": int, "ego_speed": float, "exposure_gain": float,
               "visibility_m": float}


def yaml_folder(set_name: str, split: str) -> str:
    """Set A: Tr1 / Va2 / Te2; set B: Tr2 / Va1 / Te1 (the digit is the town)."""
    spec = split_spec(set_name, split)
    return f"{SPLIT_PREFIX[split]}{spec.town[-1]}"


def file_id(town: str, index: int) -> str:
    return f"{int(town[-1])}{index:06d}.png"


# ---- writing ------------------------------------------------------------------------------
def _imwrite(path: Path, image: np.ndarray) -> None:
    def w(tmp: Path) -> None:
        ok, buf = cv2.imencode(".png", image)
        if not ok:
            raise OSError(f"could not encode PNG for {path} (shape {image.shape})")
        tmp.write_bytes(buf.tobytes())
    atomic_write(path, w)


def _npsave(path: Path, array: np.ndarray) -> None:
    def w(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            np.save(f, array)
    atomic_write(path, w)


def write_sample(root: str | Path, sample: Sample) -> str:
    """Store one sample in the layout; returns its file id. Metadata JSON is written last."""
    root = Path(root)
    meta = sample.meta
    split, S = meta["split"], sample.rgb.shape[1]
    fid = file_id(meta["town"], meta["index"])
    stem = fid[:-4]
    base = root / SPLIT_DIR[split]
    for v, view in enumerate(VIEWS):
        s = VIEW_SUFFIX[view]
        _imwrite(base / f"rgb_{s}" / fid, cv2.cvtColor(sample.rgb[v], cv2.COLOR_RGB2BGR))
        dvs = np.zeros((S, S, 3), np.uint8)
        dvs[..., 0], dvs[..., 2] = sample.dvs[v, 0], sample.dvs[v, 1]  # BGR: blue +, red −
        _imwrite(base / f"dvs_{s}" / fid, dvs)
        _imwrite(base / f"depth_{s}" / fid, sample.depth_gray[v])
        _npsave(base / f"segmentation_{s}_min" / f"{stem}_{S}.npy", sample.mask[v].astype(np.uint8))
        _npsave(base / f"events_{s}" / f"{stem}.npy", np.asarray(sample.events[v], EVENT_DTYPE))
    record = {k: meta.get(k) for k in META_COLUMNS if k in meta} | {"file_id": fid, "image_size": S}
    if meta.get("dvs_source", LEGACY_DVS_SOURCE) != LEGACY_DVS_SOURCE:
        record["dvs_source"] = meta["dvs_source"]
    atomic_write(base / "meta" / f"{stem}.json", lambda p: p.write_text(json.dumps(record)))
    return fid


def write_dataset(root: str | Path, set_name: str, *, sizes: dict | None = None, seed: int = 0,
                  image_size: int = 128, workers: int | None = None, splits=SPLITS,
                  progress: bool = True, dvs_source: str = LEGACY_DVS_SOURCE) -> dict[str, int]:
    """Generate and store set `set_name`; resumable: samples already stored are skipped.
    ``dvs_source``: the generator's DVS model ("linear" or "carla", rgbdvs.synthetic.carla_dvs).

    Returns the number of samples generated now, per split.
    """
    from rgbdvs.synthetic.generate import generate_split

    check_set(set_name, where="write_dataset")
    root = Path(root)
    sizes = dict(DEFAULT_SIZES if sizes is None else sizes)
    made = {}
    for split in splits:
        n = int(sizes[split])
        spec = split_spec(set_name, split)
        meta_dir = root / SPLIT_DIR[split] / "meta"
        ids = [file_id(spec.town, i) for i in range(n)]
        todo = [i for i, fid in enumerate(ids) if not (meta_dir / f"{fid[:-4]}.json").exists()]
        for sample in generate_split(set_name, split, todo, seed=seed, image_size=image_size,
                                     workers=workers, progress=progress, dvs_source=dvs_source):
            write_sample(root, sample)
        made[split] = len(todo)
        records = []
        for fid in ids:
            rec = json.loads((meta_dir / f"{fid[:-4]}.json").read_text())
            was = (rec.get("seed"), rec.get("image_size"), rec.get("dvs_source", LEGACY_DVS_SOURCE))
            if was != (seed, image_size, dvs_source):
                raise ValueError(f"write_dataset: {meta_dir / (fid[:-4] + '.json')} was written with seed / "
                                 f"image size / dvs_source {was}, now asked for "
                                 f"{(seed, image_size, dvs_source)}; use another root")
            records.append(rec)
        folder = root / yaml_folder(set_name, split)
        info = {SPLIT_KEY[split]: ids, "n_total": n, "n_seg_class": len(CLASSES),
                "seg_classes": list(CLASSES), "seg_colors": [list(PALETTE[c]) for c in CLASSES],
                "set": set_name, "town": spec.town, "region": spec.region,
                "image_size": image_size, "seed": seed}
        atomic_write(folder / YAML_NAME, lambda p: p.write_text(yaml.safe_dump(info, sort_keys=False)))

        columns = META_COLUMNS + tuple(c for c in OPTIONAL_META_COLUMNS if any(c in r for r in records))

        def write_csv(p: Path) -> None:
            with open(p, "w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=columns)
                w.writeheader()
                for rec in records:
                    w.writerow({k: rec.get(k) for k in columns})
        atomic_write(folder / "metadata.csv", write_csv)
    return made


# ---- reading ------------------------------------------------------------------------------
def _imread(path: Path, flags: int) -> np.ndarray:
    if not path.is_file():
        raise FileNotFoundError(f"missing image file: {path}")
    image = cv2.imread(str(path), flags)
    if image is None:
        raise ValueError(f"could not decode image file (corrupt or not an image): {path}")
    return image


def _npload(path: Path) -> np.ndarray:
    if not path.is_file():
        raise FileNotFoundError(f"missing array file: {path}")
    try:
        return np.load(path, allow_pickle=False)
    except Exception as exc:  # numpy raises several types for a damaged file
        raise ValueError(f"could not read array file (corrupt): {path}: {exc}") from exc


def _tensor(image: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(image_to_tensor(image))


class AuthorsLayoutDataset(Dataset):
    """Samples of one town-split folder of the authors' layout, as the sample dict + meta.

    `folder`: a YAML folder name ("Tr1", "Va2", ...) or a (set_name, split) pair.
    `rasterize_events`: rebuild dvs from the raw `events_<s>` files instead of the PNGs.
    `channel_order`: "rgb" (default) or "bgr" (what the authors' OpenCV loader feeds).
    """

    def __init__(self, root: str | Path, folder: str | tuple[str, str], *, rasterize_events: bool = False,
                 channel_order: str = "rgb"):
        self.root = Path(root)
        if isinstance(folder, (tuple, list)):
            folder = yaml_folder(*folder)
        prefix = folder[:2]
        split = {v: k for k, v in SPLIT_PREFIX.items()}.get(prefix)
        if split is None:
            raise ValueError(f"AuthorsLayoutDataset: folder {folder!r} must start with Tr, Va or Te")
        if channel_order not in ("rgb", "bgr"):
            raise ValueError(f"AuthorsLayoutDataset: channel_order must be 'rgb' or 'bgr', got {channel_order!r}")
        self.folder, self.split = folder, split
        self.rasterize_events, self.channel_order = rasterize_events, channel_order
        ypath = self.root / folder / YAML_NAME
        if not ypath.is_file():
            raise FileNotFoundError(f"missing dataset YAML: {ypath}")
        try:
            info = yaml.safe_load(ypath.read_text())
        except yaml.YAMLError as exc:
            raise ValueError(f"could not parse dataset YAML {ypath}: {exc}") from exc
        if not isinstance(info, dict) or SPLIT_KEY[split] not in info:
            raise ValueError(f"dataset YAML {ypath} lacks the key {SPLIT_KEY[split]!r}")
        self.info = info
        self.ids = [str(i) for i in info[SPLIT_KEY[split]]]
        self.image_size = int(info.get("image_size", 128))  # the authors' masks are _128
        self.base = self.root / SPLIT_DIR[split]
        self.meta = {}
        mpath = self.root / folder / "metadata.csv"
        if mpath.is_file():
            with open(mpath, newline="") as f:
                self.meta = {row["file_id"]: row for row in csv.DictReader(f)}

    def __len__(self) -> int:
        return len(self.ids)

    def _meta(self, i: int, fid: str) -> dict:
        row = self.meta.get(fid)
        town = f"town0{self.folder[2:]}" if self.folder[2:].isdigit() else "unknown"
        if row is None:  # e.g. the authors' release, which has no metadata table
            return {"index": i, "file_id": fid, "town": town, "region": "unknown",
                    "weather": "unknown", "time_of_day": "unknown"}
        # CSV gives strings; empty cells (no visibility outside fog) are dropped.
        return {k: _META_TYPES.get(k, str)(v) for k, v in row.items() if v not in ("", None)}

    def __getitem__(self, i: int) -> dict:
        if not 0 <= i < len(self.ids):
            raise IndexError(f"AuthorsLayoutDataset({self.folder}): index {i} out of range {len(self.ids)}")
        fid = self.ids[i]
        stem = fid.rsplit(".", 1)[0]
        rgb, dvs, depth, seg = [], [], [], []
        for view in VIEWS:
            s = VIEW_SUFFIX[view]
            im = _imread(self.base / f"rgb_{s}" / fid, cv2.IMREAD_COLOR)
            rgb.append(_tensor(im if self.channel_order == "bgr" else cv2.cvtColor(im, cv2.COLOR_BGR2RGB)))
            if self.rasterize_events:
                ev = _npload(self.base / f"events_{s}" / f"{stem}.npy")
                h, w = rgb[-1].shape[1:]
                dvs.append(torch.from_numpy(uint8_to_unit(rasterize(ev, h, w))))
            else:
                d = _imread(self.base / f"dvs_{s}" / fid, cv2.IMREAD_COLOR)
                dvs.append(_tensor(d[..., [0, 2]]))  # blue = positive, red = negative
            g = _imread(self.base / f"depth_{s}" / fid, cv2.IMREAD_UNCHANGED)
            depth.append(_tensor(g if g.ndim == 2 else g[..., 0]))
            mpath = self.base / f"segmentation_{s}_min" / f"{stem}_{self.image_size}.npy"
            m = _npload(mpath)
            if m.ndim != 3 or m.shape[0] != len(CLASSES):
                raise ValueError(f"mask {mpath}: expected shape ({len(CLASSES)}, H, W), got {m.shape}")
            seg.append(torch.from_numpy(m.astype(np.float32)))
        return {"rgb": torch.stack(rgb), "dvs": torch.stack(dvs), "depth": torch.stack(depth),
                "seg": torch.stack(seg), "meta": self._meta(i, fid)}

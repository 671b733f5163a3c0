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
Beside the root (not in it), `<root's parent>/.<root name>.samples.jsonl` journals the blake2b of
every file of every sample written; a resumed `write_dataset` keeps only samples that match it.
"""

from __future__ import annotations

import csv
import json
import os
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np
import torch
import yaml
from torch.utils.data import Dataset, Subset

from rgbdvs.constants import CLASSES, VIEW_SUFFIX, VIEWS
from rgbdvs.synthetic.degradation import META_TYPES as DEGRADATION_META_TYPES
from rgbdvs.synthetic.degradation import Degradation, parse_bool, resolve_degradation
from rgbdvs.encoding import PALETTE, image_to_tensor, uint8_to_unit
from rgbdvs.events import EVENT_DTYPE, rasterize
from rgbdvs.fileio import atomic_write
from rgbdvs.synthetic.rgb_signal import MEASURE_NAMES
from rgbdvs.splits import DEFAULT_SIZES, SPLITS, check_set, split_spec

if TYPE_CHECKING:  # the renderer is imported only by the writer, when it generates
    from rgbdvs.synthetic.generate import Sample

SPLIT_DIR = {"train": "TrSet", "val": "VaSet", "test": "TeSet"}
SPLIT_PREFIX = {"train": "Tr", "val": "Va", "test": "Te"}
SPLIT_KEY = {"train": "train_idx", "val": "val_idx", "test": "test_idx"}
YAML_NAME = "data_infon.yml"
META_COLUMNS = ("file_id", "set", "split", "town", "region", "weather", "time_of_day", "ego_speed",
                "index", "seed", "exposure_gain", "image_size", "visibility_m")
# Written only where a sample has it, so that a set that does not use a field holds no trace of it:
# "dvs_source" is recorded for "carla" and absent for "linear" (the default: absent = linear); the
# other degradation settings (rgbdvs.synthetic.degradation) where they are not the defaults; the sweep set's
# scene stream, forced night and RGB signal measures (rgbdvs.synthetic.sweep) in its samples only.
SWEEP_META_TYPES = {"scene_stream": int, "dvs_model": str, "force_night": parse_bool,
                    **{m: float for m in MEASURE_NAMES}}
OPTIONAL_META_COLUMNS = ("dvs_source", *(k for k in DEGRADATION_META_TYPES if k != "dvs_source"),
                         *SWEEP_META_TYPES)
LEGACY_DVS_SOURCE = "linear"
_META_TYPES = {"index": int, "seed": int, "image_size": int, "ego_speed": float, "exposure_gain": float,
               "visibility_m": float, **DEGRADATION_META_TYPES, **SWEEP_META_TYPES}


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
    record |= {k: meta[k] for k in OPTIONAL_META_COLUMNS[1:] if k in meta}
    atomic_write(base / "meta" / f"{stem}.json", lambda p: p.write_text(json.dumps(record)))
    return fid


def write_split_index(root: Path, set_name: str, split: str, ids: list[str], records: list[dict], *,
                      image_size: int, seed: int) -> None:
    """The index YAML and metadata.csv of one split folder, from its samples' meta records."""
    spec = split_spec(set_name, split)
    folder = root / yaml_folder(set_name, split)
    info = {SPLIT_KEY[split]: ids, "n_total": len(ids), "n_seg_class": len(CLASSES),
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


# ---- the journal of written samples: what write_dataset checks before it keeps a stored one ----
def journal_path(root: str | Path) -> Path:
    """``<root's parent>/.<root name>.samples.jsonl``: beside the set, not in it, so that the set's
    files (and every hash of them) are those of a set written without it."""
    root = Path(root)
    return root.parent / f".{root.name}.samples.jsonl"


def _sample_paths(root: Path, split: str, fid: str, image_size: int) -> list[Path]:
    """Every file ``write_sample`` writes for one sample, its meta JSON last."""
    base, stem = root / SPLIT_DIR[split], fid[:-4]
    files = []
    for view in VIEWS:
        s = VIEW_SUFFIX[view]
        files += [base / f"rgb_{s}" / fid, base / f"dvs_{s}" / fid, base / f"depth_{s}" / fid,
                  base / f"segmentation_{s}_min" / f"{stem}_{image_size}.npy", base / f"events_{s}" / f"{stem}.npy"]
    return files + [base / "meta" / f"{stem}.json"]


def _sample_digests(root: Path, split: str, fid: str, image_size: int) -> dict[str, str] | None:
    """blake2b of each of a sample's files as they are on disk; None when one is missing or unreadable."""
    import hashlib

    digests = {}
    for path in _sample_paths(root, split, fid, image_size):
        try:
            digests[path.relative_to(root).as_posix()] = hashlib.blake2b(path.read_bytes(), digest_size=16).hexdigest()
        except OSError:
            return None
    return digests


def _journal_sample(log, root: Path, split: str, fid: str, image_size: int) -> None:
    """Append one written sample's digests, read back from disk (a short write shows as a mismatch)."""
    digests = _sample_digests(root, split, fid, image_size)
    if digests is None:
        raise OSError(f"write_dataset: sample {fid} of {root} ({split}) is incomplete on disk right after writing")
    log.write(json.dumps({"sample": f"{split}/{fid}", "files": digests}) + "\n")
    log.flush()
    os.fsync(log.fileno())


def read_journal(root: str | Path) -> dict[str, dict[str, str]]:
    """The digests the journal records per "<split>/<file id>", the last line of each sample winning;
    a line cut short by a kill is skipped (its sample is generated again)."""
    entries: dict[str, dict[str, str]] = {}
    try:
        lines = journal_path(root).read_text().splitlines()
    except (OSError, UnicodeDecodeError):
        return entries
    for line in lines:
        try:
            entry = json.loads(line)
            entries[entry["sample"]] = dict(entry["files"])
        except (ValueError, KeyError, TypeError):
            continue
    return entries


def _stored_record(path: Path, seed: int, image_size: int, degradation: Degradation) -> dict:
    """A stored sample's meta record, refused if it was generated with other settings."""
    rec = json.loads(path.read_text())
    was = (rec.get("seed"), rec.get("image_size"), Degradation.from_meta(rec).non_default_fields())
    now = (seed, image_size, degradation.non_default_fields())
    if was != now:
        raise ValueError(f"write_dataset: {path} was written with seed / image size / dvs_source and "
                         f"degradation {was}, now asked for {now}; use another root")
    return rec


def write_dataset(root: str | Path, set_name: str, *, sizes: dict | None = None, seed: int = 0,
                  image_size: int = 128, workers: int | None = None, splits=SPLITS,
                  progress: bool = True, dvs_source: str | None = None,
                  degradation: Degradation | None = None) -> dict[str, int]:
    """Generate and store set `set_name`; resumable: samples already stored, whose every file is
    what the journal (``journal_path``) recorded when it was written, are skipped; the others are
    generated again, so that the set this returns has been verified file by file.
    ``dvs_source``: the generator's DVS model ("linear" or "carla", rgbdvs.synthetic.carla_dvs;
    None: the degradation's, default "linear"). ``degradation``: the generator's settings
    (rgbdvs.synthetic.degradation; None: the defaults), recorded in each sample's metadata where not default.

    Returns the number of samples generated now, per split.
    """
    from rgbdvs.synthetic.generate import generate_split

    check_set(set_name, where="write_dataset")
    degradation = resolve_degradation(degradation, dvs_source, where="write_dataset")
    root = Path(root)
    sizes = dict(DEFAULT_SIZES if sizes is None else sizes)
    if not root.exists():  # a new set: a journal left from one removed is of no use
        journal_path(root).unlink(missing_ok=True)
    root.mkdir(parents=True, exist_ok=True)
    journal = read_journal(root)
    made = {}
    for split in splits:
        n = int(sizes[split])
        spec = split_spec(set_name, split)
        meta_dir = root / SPLIT_DIR[split] / "meta"
        ids = [file_id(spec.town, i) for i in range(n)]
        # A stored sample is kept only when every file is what the journal says was written; any
        # other (damaged, or in a set without a journal) is generated again.
        todo = [i for i, fid in enumerate(ids) if journal.get(f"{split}/{fid}") is None
                or journal[f"{split}/{fid}"] != _sample_digests(root, split, fid, image_size)]
        with open(journal_path(root), "a") as log:
            for sample in generate_split(set_name, split, todo, seed=seed, image_size=image_size,
                                         workers=workers, progress=progress, degradation=degradation):
                fid = write_sample(root, sample)
                _journal_sample(log, root, split, fid, image_size)
        made[split] = len(todo)
        records = [_stored_record(meta_dir / f"{fid[:-4]}.json", seed, image_size, degradation) for fid in ids]
        write_split_index(root, set_name, split, ids, records, image_size=image_size, seed=seed)
    return made


# ---- reading: every file is checked and every error names it ---------------------------------
class DataFileError(ValueError):
    """A dataset file that cannot be used as it is: `path` is the file, `problem` says what is wrong."""

    def __init__(self, path: str | Path, problem: str):
        self.path, self.problem = Path(path), problem
        super().__init__(f"{path}: {problem}")


class MissingDataFile(DataFileError, FileNotFoundError):
    """A file the layout (or an index YAML) names that does not exist."""


PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PNG_IEND = b"\x00\x00\x00\x00IEND\xaeB`\x82"  # the last chunk of every complete PNG
_PNG_COLOUR_CHANNELS = {0: 1, 2: 3, 3: 3, 4: 2, 6: 4}  # colour type → channels cv2 decodes to
# Channels each image kind may have: rgb and dvs as BGR (a 4th alpha channel is dropped, as the
# authors' cv2.imread(IMREAD_COLOR) drops it), depth as one 8-bit CARLA log-depth gray channel.
PNG_CHANNELS = {"rgb": (3, 4), "dvs": (3, 4), "depth": (1,)}
_DEPTH_EXPECTED = "expected a 1-channel 8-bit CARLA log-depth gray PNG (encoding.depth_to_log_gray)"


@dataclass(frozen=True)
class PngHeader:
    width: int
    height: int
    bit_depth: int
    colour_type: int

    @property
    def channels(self) -> int:
        return _PNG_COLOUR_CHANNELS.get(self.colour_type, 0)


def parse_png_header(head: bytes, tail: bytes, path: str | Path) -> PngHeader:
    """IHDR fields from a PNG's first 33 bytes; `tail` (its last 12 bytes) must be the IEND chunk."""
    if not head:
        raise DataFileError(path, "empty file, expected a PNG")
    if head[:8] != PNG_SIGNATURE:
        raise DataFileError(path, f"not a PNG (starts with {head[:8]!r})")
    if len(head) < 33 or head[12:16] != b"IHDR":
        raise DataFileError(path, "truncated or corrupt PNG: no IHDR header chunk")
    width, height, bit_depth, colour_type = struct.unpack(">IIBB", head[16:26])
    if tail != PNG_IEND:
        raise DataFileError(path, "truncated PNG: the file does not end with the IEND chunk")
    return PngHeader(width, height, bit_depth, colour_type)


def check_png_header(header: PngHeader, path: str | Path, kind: str, size: tuple[int, int]) -> None:
    """Refuse what the reader would misread: bit depth ≠ 8, wrong channels, wrong H×W."""
    if header.bit_depth != 8:
        hint = (f"; read as 8-bit levels its depth would span 0..{(2 ** header.bit_depth - 1) / 255:.0f} "
                f"instead of 0..1, {_DEPTH_EXPECTED}") if kind == "depth" and header.bit_depth > 8 else ""
        raise DataFileError(path, f"{header.bit_depth}-bit PNG, expected 8-bit{hint}")
    expected = PNG_CHANNELS[kind]
    if header.channels not in expected:
        if kind == "depth" and header.channels in (3, 4):
            raise DataFileError(path, f"{header.channels}-channel depth PNG: looks like CARLA's raw depth "
                                      f"encoding (metres = 1000·(R + 256·G + 65536·B)/(256³ − 1)); "
                                      f"{_DEPTH_EXPECTED}")
        raise DataFileError(path, f"{kind} PNG has {header.channels} channel(s) (colour type "
                                  f"{header.colour_type}), expected {' or '.join(map(str, expected))}")
    if (header.height, header.width) != tuple(size):
        raise DataFileError(path, f"{kind} image is {header.height}×{header.width} (H×W), expected "
                                  f"{size[0]}×{size[1]}, the dataset's image_size and its masks' size")


def read_png_header(path: Path, kind: str, size: tuple[int, int]) -> PngHeader:
    """Header-level check of one PNG: reads 45 bytes, decodes nothing."""
    try:
        with open(path, "rb") as f:
            head = f.read(33)
            f.seek(max(0, os.fstat(f.fileno()).st_size - len(PNG_IEND)))
            tail = f.read()
    except FileNotFoundError:
        raise MissingDataFile(path, "missing image file") from None
    except OSError as exc:  # a symlink loop, a folder, no permission
        raise DataFileError(path, f"could not read image file: {exc.strerror or exc}") from None
    header = parse_png_header(head, tail, path)
    check_png_header(header, path, kind, size)
    return header


def read_png(path: Path, kind: str, size: tuple[int, int]) -> np.ndarray:
    """Decode one checked PNG as cv2 gives it: (H, W) gray or (H, W, C) BGR(A), uint8."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise MissingDataFile(path, "missing image file") from None
    except OSError as exc:  # a symlink loop, a folder, no permission
        raise DataFileError(path, f"could not read image file: {exc.strerror or exc}") from None
    check_png_header(parse_png_header(data[:33], data[-len(PNG_IEND):], path), path, kind, size)
    try:
        image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    except cv2.error as exc:
        raise DataFileError(path, f"could not decode PNG: {exc}") from exc
    if image is None:
        raise DataFileError(path, "could not decode PNG (corrupt image data)")
    channels = 1 if image.ndim == 2 else image.shape[2]
    if image.dtype != np.uint8 or image.shape[:2] != tuple(size) or channels not in PNG_CHANNELS[kind]:
        raise DataFileError(path, f"{kind} PNG decoded to {image.dtype} {image.shape}, expected uint8 "
                                  f"{tuple(size)} with {PNG_CHANNELS[kind]} channel(s)")
    return image


def _npload(path: Path, *, what: str = "array") -> np.ndarray:
    if not path.is_file():
        if path.is_symlink():  # is_file() is False for a link that loops or dangles
            raise DataFileError(path, f"{what} file is a symbolic link that cannot be followed (a loop, or to nothing)")
        raise MissingDataFile(path, f"missing {what} file")
    try:
        return np.load(path, allow_pickle=False)
    except Exception as exc:  # numpy raises several types for a damaged file
        raise DataFileError(path, f"could not read {what} file (corrupt .npy): {exc}") from exc


def check_mask(mask: np.ndarray, path: str | Path, size: tuple[int, int]) -> None:
    """A mask is (6, H, W) in constants.CLASSES order, holding only 0 and 1."""
    expected = (len(CLASSES), *size)
    if mask.shape != expected:
        raise DataFileError(path, f"mask has shape {mask.shape}, expected {expected} "
                                  f"(classes {', '.join(CLASSES)} × H × W)")
    if mask.dtype.kind not in "biuf":
        raise DataFileError(path, f"mask has dtype {mask.dtype}, expected a bool, integer or float 0/1 mask")
    bad = (mask != 0) & (mask != 1)
    if bad.any():
        values = np.unique(mask[bad])
        shown = ", ".join(f"{v:g}" for v in values[:5]) + (", ..." if len(values) > 5 else "")
        hint = " (a 0/255 mask? divide it by 255)" if values.max() == 255 else ""
        raise DataFileError(path, f"mask holds values other than 0 and 1: {shown} in "
                                  f"{int(bad.sum())} of {mask.size} entries{hint}")


def read_mask(path: Path, size: tuple[int, int]) -> np.ndarray:
    mask = _npload(path, what="mask")
    check_mask(mask, path, size)
    return mask


def read_events(path: Path, size: tuple[int, int]) -> np.ndarray:
    """Raw events rasterized to the (2, H, W) uint8 event image; format errors name the file."""
    events = _npload(path, what="events")
    try:
        return rasterize(events, *size)
    except ValueError as exc:
        raise DataFileError(path, str(exc)) from exc


@dataclass(frozen=True)
class SplitIndex:
    """One town-split folder's index YAML, checked."""

    root: Path
    folder: str  # "Tr1", "Va2", ...
    split: str
    yaml_path: Path
    info: dict
    ids: tuple[str, ...]
    image_size: int

    @property
    def base(self) -> Path:
        return self.root / SPLIT_DIR[self.split]

    @property
    def size(self) -> tuple[int, int]:
        return self.image_size, self.image_size


_YAML_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # safe_load's rules, in C where built


def shown(value: object, limit: int = 80) -> str:
    """``repr(value)``, cut to ``limit`` characters: a message quotes a bad value, never floods."""
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit]}… ({len(text)} characters)"


def _refuse_aliases(text: str, ypath: Path) -> None:
    """A YAML anchor or alias (``&a`` / ``*a``): an index needs none, and nested aliases expand a few
    hundred bytes into gigabytes. Found by the parser's events, before anything is built."""
    try:
        for event in yaml.parse(text, Loader=_YAML_LOADER):
            if isinstance(event, yaml.AliasEvent) or getattr(event, "anchor", None):
                mark = getattr(event, "start_mark", None)
                where = f" at line {mark.line + 1}" if mark is not None else ""
                raise DataFileError(ypath, f"uses a YAML {'alias' if isinstance(event, yaml.AliasEvent) else 'anchor'} "
                                           f"{shown(event.anchor, 40)}{where}; a dataset index lists its values "
                                           f"plainly (aliases are refused)")
    except yaml.YAMLError:
        pass  # the load below reports it


def read_index(root: str | Path, folder: str) -> SplitIndex:
    """Parse and check `<root>/<folder>/data_infon.yml`; every error names the YAML."""
    root = Path(root)
    split = {v: k for k, v in SPLIT_PREFIX.items()}.get(folder[:2])
    if split is None:
        raise ValueError(f"dataset folder {folder!r} must start with Tr, Va or Te (e.g. 'Tr1', 'Te2')")
    ypath, key = root / folder / YAML_NAME, SPLIT_KEY[split]
    if not ypath.is_file():
        raise MissingDataFile(ypath, "missing dataset YAML")
    try:
        text = ypath.read_text()
        _refuse_aliases(text, ypath)
        info = yaml.load(text, Loader=_YAML_LOADER)
    except (yaml.YAMLError, UnicodeDecodeError, OSError) as exc:
        raise DataFileError(ypath, f"could not parse dataset YAML: {str(exc)[:300]}") from exc
    if not isinstance(info, dict) or key not in info:
        raise DataFileError(ypath, f"dataset YAML lacks the key {key!r}")
    ids = info[key]
    if not isinstance(ids, list) or not ids:
        raise DataFileError(ypath, f"{key} lists no samples (got {shown(ids)}), expected a list of PNG names")
    for k, fid in enumerate(ids):
        if not isinstance(fid, str) or not fid.endswith(".png") or "/" in fid:
            raise DataFileError(ypath, f"{key}[{k}] = {shown(fid)} is not a PNG file name such as '1000000.png'")
    twice = sorted({fid for fid in ids if ids.count(fid) > 1}) if len(set(ids)) < len(ids) else []
    if twice:
        raise DataFileError(ypath, f"{key} lists samples more than once: {', '.join(shown(t) for t in twice[:5])}")
    n_class = info.get("n_seg_class", len(CLASSES))
    if n_class != len(CLASSES):
        raise DataFileError(ypath, f"n_seg_class is {shown(n_class)}, expected {len(CLASSES)} ({', '.join(CLASSES)})")
    image_size = info.get("image_size", 128)  # the authors' masks are _128
    if isinstance(image_size, bool) or not isinstance(image_size, int) or image_size <= 0:
        raise DataFileError(ypath, f"image_size is {shown(image_size)}, expected a positive integer")
    return SplitIndex(root, folder, split, ypath, info, tuple(ids), image_size)


def sample_files(index: SplitIndex, fid: str, *, events: bool = False) -> list[tuple[str, Path]]:
    """(kind, path) of every file of one sample, in the order the reader reads them."""
    stem, base, files = fid[:-4], index.base, []
    for view in VIEWS:
        s = VIEW_SUFFIX[view]
        files += [("rgb", base / f"rgb_{s}" / fid), ("dvs", base / f"dvs_{s}" / fid),
                  ("depth", base / f"depth_{s}" / fid),
                  ("mask", base / f"segmentation_{s}_min" / f"{stem}_{index.image_size}.npy")]
        if events:
            files.append(("events", base / f"events_{s}" / f"{stem}.npy"))
    return files


def read_metadata(path: Path) -> dict[str, dict]:
    """metadata.csv rows (strings) by file id; {} when the table is absent (the authors' release)."""
    if not path.is_file():
        return {}
    try:
        with open(path, newline="") as f:
            return {row["file_id"]: row for row in csv.DictReader(f) if row.get("file_id")}
    except (csv.Error, UnicodeDecodeError) as exc:
        raise DataFileError(path, f"could not parse metadata table: {exc}") from exc


def meta_record(row: dict, path: Path, fid: str) -> dict:
    """A metadata.csv row typed; empty cells (no visibility outside fog) are dropped."""
    try:
        return {k: _META_TYPES.get(k, str)(v) for k, v in row.items() if v not in ("", None)}
    except (TypeError, ValueError) as exc:
        raise DataFileError(path, f"row of {fid}: {exc}") from exc


def dataset_meta(dataset, indices=None) -> list[dict]:
    """The metas of samples ``indices`` (default: all), without reading images where the dataset
    allows it: ``meta_of`` (AuthorsLayoutDataset), a Subset of such a dataset (only its own
    samples are looked up), or a list ``dataset.meta``."""
    indices = range(len(dataset)) if indices is None else indices
    if isinstance(dataset, Subset):
        return dataset_meta(dataset.dataset, [dataset.indices[i] for i in indices])
    if hasattr(dataset, "meta_of"):
        return [dataset.meta_of(i) for i in indices]
    meta = getattr(dataset, "meta", None)
    if isinstance(meta, (list, tuple)):
        return [meta[i] for i in indices]
    return [dataset[i]["meta"] for i in indices]


def check_channel_order(channel_order: str, owner: str) -> str:
    if channel_order not in ("rgb", "bgr"):
        raise ValueError(f"{owner}: channel_order must be 'rgb' or 'bgr', got {channel_order!r}")
    return channel_order


def read_rgb(path: Path, size: tuple[int, int], channel_order: str = "rgb") -> np.ndarray:
    """One checked RGB frame, (H, W, 3) uint8 in ``channel_order``; an alpha channel is dropped."""
    image = read_png(path, "rgb", size)[..., :3]  # cv2 gives BGR
    return image if channel_order == "bgr" else cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def read_dvs(path: Path, size: tuple[int, int]) -> np.ndarray:
    """One checked DVS frame, (H, W, 2) uint8: positive events (blue), negative (red)."""
    return read_png(path, "dvs", size)[..., [0, 2]]


def _tensor(image: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(image_to_tensor(image))


class AuthorsLayoutDataset(Dataset):
    """Samples of one town-split folder of the authors' layout, as the sample dict + meta.

    `folder`: a YAML folder name ("Tr1", "Va2", ...) or a (set_name, split) pair.
    `rasterize_events`: rebuild dvs from the raw `events_<s>` files instead of the PNGs.
    `channel_order`: "rgb" (default) or "bgr" (what the authors' OpenCV loader feeds).
    Every file is checked as it is read (format, bit depth, channels, H×W, mask values);
    errors are DataFileError / MissingDataFile naming the file. `rgbdvs.validate` checks all up front.
    """

    def __init__(self, root: str | Path, folder: str | tuple[str, str], *, rasterize_events: bool = False,
                 channel_order: str = "rgb"):
        self.root = Path(root)
        if isinstance(folder, (tuple, list)):
            folder = yaml_folder(*folder)
        check_channel_order(channel_order, "AuthorsLayoutDataset")
        self.index = read_index(self.root, folder)
        self.folder, self.split = folder, self.index.split
        self.rasterize_events, self.channel_order = rasterize_events, channel_order
        self.info, self.ids, self.image_size = self.index.info, list(self.index.ids), self.index.image_size
        self.base = self.index.base
        self.meta_path = self.root / folder / "metadata.csv"
        self.meta = read_metadata(self.meta_path)

    def __len__(self) -> int:
        return len(self.ids)

    def meta_of(self, i: int) -> dict:
        """Sample ``i``'s metadata (as ``self[i]["meta"]``), without reading its files."""
        if not 0 <= i < len(self.ids):
            raise IndexError(f"AuthorsLayoutDataset({self.folder}): index {i} out of range {len(self.ids)}")
        fid = self.ids[i]
        row = self.meta.get(fid)
        town = f"town0{self.folder[2:]}" if self.folder[2:].isdigit() else "unknown"
        if row is None:  # e.g. the authors' release, which has no metadata table
            return {"index": i, "file_id": fid, "town": town, "region": "unknown",
                    "weather": "unknown", "time_of_day": "unknown"}
        return meta_record(row, self.meta_path, fid)

    def __getitem__(self, i: int) -> dict:
        if not 0 <= i < len(self.ids):
            raise IndexError(f"AuthorsLayoutDataset({self.folder}): index {i} out of range {len(self.ids)}")
        fid, size = self.ids[i], self.index.size
        out = {"rgb": [], "dvs": [], "depth": [], "seg": []}
        for kind, path in sample_files(self.index, fid, events=self.rasterize_events):
            if kind == "rgb":
                out["rgb"].append(_tensor(read_rgb(path, size, self.channel_order)))
            elif kind == "dvs" and not self.rasterize_events:
                out["dvs"].append(_tensor(read_dvs(path, size)))
            elif kind == "events":
                out["dvs"].append(torch.from_numpy(uint8_to_unit(read_events(path, size))))
            elif kind == "depth":
                out["depth"].append(_tensor(read_png(path, "depth", size)[..., None]))
            elif kind == "mask":
                out["seg"].append(torch.from_numpy(read_mask(path, size).astype(np.float32)))
        return {k: torch.stack(v) for k, v in out.items()} | {"meta": self.meta_of(i)}



"""Check a dataset in the authors' layout up front, and fingerprint its content.

`validate_dataset` runs the reader's own per-file checks (`rgbdvs.data`) over every file that
the index YAMLs name and returns every problem at once, so a bad file is reported before any
training rather than in `evaluate`. `decode=True` decodes each PNG once (catches corrupt image
data); `decode=False` reads only each PNG's header and last 12 bytes (signature, bit depth,
channels, H×W, truncation). Masks are always read in full: their 0/1 values are the point.
`benchmarks/benchmark_validate.py` prints the cost per 1000 samples (128 px, 2 shared CPU
cores: decode 8.6 s, header-only 1.6 s; fingerprint 3.8 s uncached, 0.7 s cached).

`fingerprint_dataset` hashes the bytes of the index YAMLs, metadata tables and data files
(blake2b, streamed), with a per-file cache so that an unchanged file is not read again.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

from rgbdvs.data import (SPLIT_KEY, YAML_NAME, DataFileError, SplitIndex, meta_record, read_events,
                         read_index, read_mask, read_metadata, read_png, read_png_header, sample_files,
                         yaml_folder)
from rgbdvs.fileio import write_text
from rgbdvs.splits import SETS, SPLITS

FINGERPRINT_VERSION = "rgbdvs-dataset-fingerprint-2"
_CHUNK = 1 << 20
_RACY_S = 2.0  # a file changed this recently may change again within one mtime tick: not cached


@dataclass(frozen=True)
class Problem:
    path: Path  # the bad file (the YAML, for a sample it names that has no files)
    what: str

    def __str__(self) -> str:
        return f"{self.path}: {self.what}"


class DatasetProblems(ValueError):
    """Every problem `validate_dataset` found, in one error."""

    def __init__(self, problems: list[Problem], *, root: str | Path | None = None):
        self.problems = list(problems)
        where = f" in {root}" if root is not None else ""
        lines = "\n".join(f"  {p}" for p in self.problems)
        super().__init__(f"{len(self.problems)} bad dataset file(s){where}:\n{lines}")


def raise_if_problems(problems: list[Problem], *, root: str | Path | None = None) -> None:
    if problems:
        raise DatasetProblems(problems, root=root)


def _check_names(sets, splits) -> tuple[tuple[str, ...], tuple[str, ...]]:
    sets, splits = tuple(sets), tuple(splits)
    for label, names, allowed in (("set", sets, SETS), ("split", splits, SPLITS)):
        bad = [n for n in names if n not in allowed]
        if bad or not names:
            raise ValueError(f"unknown or no {label} name(s) {bad or list(names)}, expected some of {list(allowed)}")
    return sets, splits


def _indexes(root: Path, sets, splits) -> tuple[list[SplitIndex], list[Problem]]:
    indexes, problems = [], []
    for set_name in sets:
        for split in splits:
            try:
                indexes.append(read_index(root, yaml_folder(set_name, split)))
            except DataFileError as exc:
                problems.append(Problem(exc.path, exc.problem))
    return indexes, problems


def _check_file(kind: str, path: Path, index: SplitIndex, decode: bool) -> None:
    if kind == "mask":
        read_mask(path, index.size)
    elif kind == "events":
        read_events(path, index.size)
    elif decode:
        read_png(path, kind, index.size)
    else:
        read_png_header(path, kind, index.size)


def _check_sample(index: SplitIndex, fid: str, *, decode: bool, events: bool) -> list[Problem]:
    files = sample_files(index, fid, events=events)
    if not any(path.exists() for _, path in files):  # one line, not 16, for a sample the YAML invents
        return [Problem(index.yaml_path, f"{SPLIT_KEY[index.split]} names {fid}, but none of its {len(files)} files exist "
                                         f"(e.g. {files[0][1]})")]
    problems = []
    for kind, path in files:
        try:
            _check_file(kind, path, index, decode)
        except DataFileError as exc:
            problems.append(Problem(exc.path, exc.problem))
    return problems


def _check_metadata(index: SplitIndex) -> list[Problem]:
    path = index.yaml_path.with_name("metadata.csv")
    try:
        rows = read_metadata(path)
        for fid in index.ids:
            if fid in rows:
                meta_record(rows[fid], path, fid)
    except DataFileError as exc:
        return [Problem(exc.path, exc.problem)]  # the first bad row names the table
    return []


def validate_dataset(root: str | Path, sets=("A", "B"), splits=SPLITS, *, decode: bool = True,
                     events: bool = False) -> list[Problem]:
    """Every bad file of the dataset at `root` (empty list: all good), each with what is wrong.

    Checks each index YAML (exists, parses, lists samples, no duplicates) and every file of every
    sample it lists: exists, decodes, 8-bit, channels, H×W equal to the YAML's image_size (hence
    equal across views, modalities and masks), masks (6, H, W) holding only 0/1, and that the
    metadata table (where present) types its rows. `events=True`
    also checks the raw event files (needed by `AuthorsLayoutDataset(rasterize_events=True)`).
    """
    root = Path(root)
    sets, splits = _check_names(sets, splits)
    if not root.is_dir():
        return [Problem(root, "dataset root is not a folder")]
    indexes, problems = _indexes(root, sets, splits)
    for index in indexes:
        problems += _check_metadata(index)
        for fid in index.ids:
            problems += _check_sample(index, fid, decode=decode, events=events)
    return problems


# ---- fingerprint -----------------------------------------------------------------------------
def _relative_files(root: Path, sets, splits) -> list[str]:
    """Sorted posix paths, relative to `root`, of the files `dataset_files` lists."""
    sets, splits = _check_names(sets, splits)
    files: dict[str, None] = {}
    for set_name in sets:
        for split in splits:
            folder = yaml_folder(set_name, split)
            files[f"{folder}/{YAML_NAME}"] = files[f"{folder}/metadata.csv"] = None
            try:
                index = read_index(root, folder)
            except DataFileError:
                continue  # the YAML's bytes (or absence) still enter the fingerprint
            for fid in index.ids:
                for _, path in sample_files(index, fid, events=True):
                    files[path.relative_to(root).as_posix()] = None
    return sorted(files)


def dataset_files(root: str | Path, sets=("A", "B"), splits=SPLITS) -> list[Path]:
    """The index YAMLs, metadata tables and every sample file they name, raw events included.

    A file that does not exist is listed all the same: its absence is part of the fingerprint
    (a dataset without event files, as the authors' release, simply has them all absent).
    """
    return [Path(root) / rel for rel in _relative_files(Path(root), sets, splits)]


def _cache_path(root: Path, cache_dir: str | Path) -> Path:
    root = root.resolve()
    tag = hashlib.blake2b(str(root).encode(), digest_size=4).hexdigest()
    return Path(cache_dir) / f"{root.name}-{tag}.fingerprints.json"


def _load_cache(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
        return data["files"] if data.get("version") == FINGERPRINT_VERSION else {}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return {}  # no cache, or a damaged one: hash again


def _save_cache(path: Path, files: dict) -> None:
    try:
        write_text(path, json.dumps({"version": FINGERPRINT_VERSION, "files": files}))
    except OSError:
        pass  # a read-only place: the fingerprint is still right, only slower next time


def file_digest(path: Path) -> str:
    h = hashlib.blake2b(digest_size=16)
    with open(path, "rb") as f:
        while chunk := f.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def _digest(path: str, rel: str, cache: dict, now: float) -> tuple[int, str]:
    """(size, content digest), from the cache when size, mtime, ctime and inode are unchanged."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return -1, "missing"
    except OSError as exc:  # a symlink loop: fingerprinted as unreadable; validate_dataset names it
        return -1, f"unreadable ({exc.strerror})"
    # ctime cannot be set back by tools (cp -p, touch -d restore mtime only), so a rewrite shows.
    key = [st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino]
    entry = cache.get(rel)
    if entry is not None and entry[:4] == key:
        return st.st_size, entry[4]
    try:
        digest = file_digest(Path(path))
    except OSError as exc:  # a folder, no permission
        return -1, f"unreadable ({exc.strerror})"
    if now - max(st.st_mtime_ns, st.st_ctime_ns) / 1e9 > _RACY_S:
        cache[rel] = key + [digest]
    else:
        cache.pop(rel, None)
    return st.st_size, digest


def fingerprint_dataset(root: str | Path, sets=("A", "B"), splits=SPLITS, *,
                        cache_dir: str | Path | None = None) -> str:
    """Hex content fingerprint of the dataset at `root`: equal for equal bytes, wherever it lies.

    Hashes each file's bytes (blake2b) keyed by its path relative to `root`. With `cache_dir`,
    digests are cached per file in `cache_dir/<root name>-<path hash>.fingerprints.json`, keyed by
    size, mtime, ctime and inode, so an unchanged dataset costs one stat per file (nothing is
    written without it: a dataset's folder may be the user's, or read-only). Files changed
    in the last 2 s are hashed but not cached (a rewrite within one mtime tick could hide).
    """
    root = Path(root).resolve()
    files = _relative_files(root, sets, splits)
    cache_path = _cache_path(root, cache_dir) if cache_dir is not None else None
    cache = _load_cache(cache_path) if cache_path is not None else {}
    before = dict(cache)
    now = time.time()
    h = hashlib.blake2b(digest_size=16)
    h.update(f"{FINGERPRINT_VERSION}\nsets={','.join(sets)} splits={','.join(splits)}\n".encode())
    for rel in files:
        size, digest = _digest(f"{root}/{rel}", rel, cache, now)
        h.update(f"{rel}\t{size}\t{digest}\n".encode())
    if cache_path is not None and cache != before:
        _save_cache(cache_path, cache)
    return h.hexdigest()

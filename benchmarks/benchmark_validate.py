"""Seconds per 1000 samples of validate_dataset (decode, header-only) and fingerprint_dataset.

    python benchmarks/benchmark_validate.py --n 1000 --distinct 8 --image-size 128

Writes `--distinct` generated samples of set A's test split, then copies their files under
new ids until the split holds `--n` samples (real copies, so every file is read from disk or
page cache as in a real set; generating 1000 samples would take minutes). Also times data_stub.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import yaml

from rgbdvs.data import SPLIT_KEY, read_index, sample_files, write_dataset, yaml_folder
from rgbdvs.validate import fingerprint_dataset, validate_dataset

STUB = Path(__file__).resolve().parents[1] / "data_stub"


def build(root: Path, n: int, distinct: int, image_size: int) -> None:
    sizes = {"train": 0, "val": 0, "test": distinct}
    write_dataset(root, "A", sizes=sizes, splits=("test",), seed=0, image_size=image_size, workers=0,
                  progress=False)
    folder = yaml_folder("A", "test")
    index = read_index(root, folder)
    ids = list(index.ids)
    for k in range(distinct, n):
        fid = f"2{k:06d}.png"
        src = sample_files(index, index.ids[k % distinct], events=True)
        dst = sample_files(index, fid, events=True)
        for (_, a), (_, b) in zip(src, dst):
            shutil.copyfile(a, b)
        ids.append(fid)
    ypath = root / folder / "data_infon.yml"
    info = yaml.safe_load(ypath.read_text()) | {SPLIT_KEY["test"]: ids, "n_total": n}
    ypath.write_text(yaml.safe_dump(info, sort_keys=False))


def timed(label: str, n: int, fn) -> None:
    t = time.perf_counter()
    out = fn()
    s = time.perf_counter() - t
    shown = f"{len(out)} problems" if isinstance(out, list) else out[:12]
    print(f"{label:<34} {s:7.3f} s  = {1000 * s / n:7.3f} s per 1000 samples  ({shown})")


def measure(root: Path, n: int, sets, splits, cache_dir: Path) -> None:
    kw = dict(sets=sets, splits=splits)
    timed("validate decode=True", n, lambda: validate_dataset(root, **kw))
    timed("validate decode=False", n, lambda: validate_dataset(root, decode=False, **kw))
    timed("fingerprint, no cache", n, lambda: fingerprint_dataset(root, **kw))
    time.sleep(2.1)  # files written just now are too recent to cache (validate._RACY_S)
    timed("fingerprint, filling the cache", n, lambda: fingerprint_dataset(root, cache_dir=cache_dir, **kw))
    timed("fingerprint, cached", n, lambda: fingerprint_dataset(root, cache_dir=cache_dir, **kw))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=1000, help="samples in the generated split")
    p.add_argument("--distinct", type=int, default=8, help="generated samples the split is copied from")
    p.add_argument("--image-size", type=int, default=128)
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        print(f"data_stub: 12 samples at 64 px (both sets, all splits)")
        shutil.copytree(STUB, tmp / "stub")
        measure(tmp / "stub", 12, ("A", "B"), ("train", "val", "test"), tmp / "cache-stub")
        print(f"generated: {a.n} samples at {a.image_size} px (set A test)")
        build(tmp / "big", a.n, a.distinct, a.image_size)
        size = sum(f.stat().st_size for f in (tmp / "big").rglob("*") if f.is_file())
        print(f"  {size / 2 ** 20:.0f} MiB on disk")
        measure(tmp / "big", a.n, ("A",), ("test",), tmp / "cache-big")


if __name__ == "__main__":
    main()

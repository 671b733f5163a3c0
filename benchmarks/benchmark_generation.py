"""Samples per second of the synthetic generator, in one process and with the Pool.

    python benchmarks/benchmark_generation.py --n 40 --image-size 128 --workers 2
"""

from __future__ import annotations

import argparse
import os
import time

from rgbdvs.synthetic import generate_sample, generate_split


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=40, help="samples per measurement")
    p.add_argument("--image-size", type=int, default=128)
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    p.add_argument("--set", default="A")
    p.add_argument("--split", default="train")
    a = p.parse_args()
    generate_sample(a.set, a.split, 0, image_size=a.image_size)  # towns built, imports warm
    t = time.perf_counter()
    for i in range(a.n):
        generate_sample(a.set, a.split, i, image_size=a.image_size)
    single = a.n / (time.perf_counter() - t)
    print(f"single process: {single:.2f} samples/s ({1 / single:.3f} s/sample) at {a.image_size} px")
    t = time.perf_counter()
    for _ in generate_split(a.set, a.split, range(a.n), image_size=a.image_size, workers=a.workers,
                            progress=False):
        pass
    pool = a.n / (time.perf_counter() - t)
    print(f"pool of {a.workers}: {pool:.2f} samples/s; paper-size set (6000 samples) ≈ {6000 / pool / 60:.1f} min")


if __name__ == "__main__":
    main()

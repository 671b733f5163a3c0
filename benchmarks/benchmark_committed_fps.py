"""FPS of every committed run of a scale, all timed on this machine in one process: the speed
claims and Table 1's FPS column from one measurement, where each run's own evaluation timed it on
whatever machine trained it (``fps_device`` differs between runs).

    python benchmarks/benchmark_committed_fps.py --scale converged --threads 2 --out results/converged

For each committed run of both sets (``results/<scale>/runs/<tag>/best.compact.pt``), in the
precision its evaluation used (its manifest's ``precision``: bf16 for A0/A1 and the class-mean
arms at the converged scale, fp32 for W-Net), ``rgbdvs.evaluate.measure_fps`` at batch 1; the runs
are timed round-robin over ``--rounds`` rounds (load from other processes then hits all of them
alike) and each run's FPS is the median of its rounds. The machine is named by its CPU model and
its kernel features (AVX2 / AVX512-BF16 / AMX: ``precision.cpu_kernel_flags``), and bf16's kernels
(``precision.bf16_kernels``) are recorded. The input is a random sample of the scale's shape: a
convolutional network's time does not depend on the pixel values. With ``--out`` the table is
written as ``fps_one_machine.csv`` (read by the table1 and claims rules) and ``fps_one_machine.md``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import pandas as pd
import torch

from rgbdvs.checkpoint import load_compact, model_from_checkpoint
from rgbdvs.constants import VIEWS
from rgbdvs.evaluate import cpu_description, measure_fps
from rgbdvs.fileio import write_text
from rgbdvs.precision import bf16_kernels, cpu_kernel_flags
from rgbdvs.runs import RunTag, committed_runs
from rgbdvs.scales import get_scale

ROOT = Path(__file__).resolve().parents[1]


def committed_models(scale: str, sets: tuple[str, ...] = ("A", "B")) -> dict[RunTag, tuple[Path, str]]:
    """Every committed run of ``sets``: tag → (its best.compact.pt, the precision it was tested in)."""
    runs = ROOT / "results" / scale / "runs"
    found = {}
    for tag in committed_runs(runs):
        if tag.set in sets:
            manifest = json.loads((runs / str(tag) / "manifest.json").read_text())
            found[tag] = (runs / str(tag) / "best.compact.pt", manifest["key"]["train"]["precision"])
    return found


def random_sample(size: int, *, seed: int = 0) -> dict[str, torch.Tensor]:
    generator = torch.Generator().manual_seed(seed)
    views = len(VIEWS)
    return {"rgb": torch.rand(views, 3, size, size, generator=generator),
            "dvs": (torch.rand(views, 2, size, size, generator=generator) > 0.9).float()}


def machine_label(threads: int) -> str:
    """The CPU's model, its kernel features and the threads used: e.g. "AMD EPYC [AVX2, AVX512,
    AVX512-BF16, no AMX], 2 threads"."""
    return f"{cpu_description()} [{cpu_kernel_flags()}], {threads} threads"


def measure(models: dict[RunTag, tuple[Path, str]], *, size: int, rounds: int, repeats: int,
            warmup: int) -> pd.DataFrame:
    """Each run's median FPS over ``rounds`` round-robin rounds of ``repeats`` timed passes."""
    sample = random_sample(size)
    loaded = {tag: model_from_checkpoint(load_compact(path), device="cpu") for tag, (path, _) in models.items()}
    for tag, model in loaded.items():  # untimed: the first passes build each model's kernels
        measure_fps(model, sample, warmup=warmup, repeats=1, precision=models[tag][1])
    fps: dict[RunTag, list[float]] = {tag: [] for tag in loaded}
    for _ in range(rounds):
        for tag, model in loaded.items():
            fps[tag].append(measure_fps(model, sample, warmup=warmup, repeats=repeats, precision=models[tag][1]).fps)
    return pd.DataFrame([{"dataset": tag.dataset, "model": tag.model, "seed": tag.seed, "run": str(tag),
                          "precision": models[tag][1], "fps": statistics.median(values),
                          "fps_min": min(values), "fps_max": max(values)} for tag, values in fps.items()])


def markdown(frame: pd.DataFrame, header: str) -> str:
    lines = [header, "", "| run | precision | FPS (median) | min–max over rounds |", "| --- | --- | --- | --- |"]
    lines += [f"| {r.run} | {r.precision} | {r.fps:.1f} | {r.fps_min:.1f}–{r.fps_max:.1f} |" for r in frame.itertuples()]
    means = frame.groupby(["dataset", "model"], sort=False)["fps"].agg(["mean", "size"])
    lines += ["", "| dataset | model | runs | mean FPS |", "| --- | --- | --- | --- |"]
    lines += [f"| {d} | {m} | {int(r['size'])} | {r['mean']:.1f} |" for (d, m), r in means.iterrows()]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scale", default="converged")
    parser.add_argument("--sets", default="A,B")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=30, help="timed forward passes per round")
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--out", type=Path, help="write fps_one_machine.csv and .md into this folder")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    models = committed_models(args.scale, tuple(args.sets.split(",")))
    if not models:
        raise SystemExit(f"no committed run under results/{args.scale}/runs/ for sets {args.sets}")
    start = time.perf_counter()
    frame = measure(models, size=get_scale(args.scale).image_size, rounds=args.rounds, repeats=args.repeats,
                    warmup=args.warmup)
    machine = machine_label(args.threads)
    frame.insert(frame.columns.get_loc("fps") + 1, "fps_device", machine)
    frame["bf16_kernels"] = bf16_kernels("cpu")
    frame["rounds"], frame["repeats"] = args.rounds, args.repeats
    header = (f"scale {args.scale}: {len(frame)} committed runs timed in one process on {machine}, batch 1, bf16 "
              f"kernels {bf16_kernels('cpu')}; median of {args.rounds} round-robin rounds of {args.repeats} timed passes "
              f"({time.perf_counter() - start:.0f} s)")
    text = markdown(frame, header)
    print(text)
    if args.out:
        write_text(args.out / "fps_one_machine.csv", frame.to_csv(index=False))
        write_text(args.out / "fps_one_machine.md", text)


if __name__ == "__main__":
    main()

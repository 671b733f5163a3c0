"""FPS of committed runs' best weights, all timed on this machine in one process: the speed claims
on one machine where Table 1's rows were timed on different ones (``fps_device`` differs).

    python benchmarks/benchmark_committed_fps.py --scale converged --set A --threads 2

For each model (its lowest committed seed on the set): ``rgbdvs.evaluate.measure_fps`` at batch 1,
in each precision asked (bf16 only where this hardware has fast bfloat16, else it is skipped),
the models timed round-robin over ``--rounds`` rounds (load from other processes then hits all of
them alike) and the median of the rounds' FPS printed. The input is a random sample of the scale's
shape: a convolutional network's time does not depend on the pixel values.
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

import torch

from rgbdvs.checkpoint import load_compact, model_from_checkpoint
from rgbdvs.constants import VIEWS
from rgbdvs.evaluate import device_description, measure_fps
from rgbdvs.precision import has_fast_bf16
from rgbdvs.runs import committed_runs
from rgbdvs.scales import get_scale

ROOT = Path(__file__).resolve().parents[1]


def committed_models(scale: str, set_name: str) -> dict[str, Path]:
    """Each model's lowest committed seed on ``set_name``: model → its best.compact.pt."""
    runs = ROOT / "results" / scale / "runs"
    found: dict[str, Path] = {}
    for tag in committed_runs(runs):  # tag order: the lowest seed of each model first
        if tag.set == set_name:
            found.setdefault(tag.model, runs / str(tag) / "best.compact.pt")
    return dict(sorted(found.items()))


def random_sample(size: int, *, seed: int = 0) -> dict[str, torch.Tensor]:
    generator = torch.Generator().manual_seed(seed)
    views = len(VIEWS)
    return {"rgb": torch.rand(views, 3, size, size, generator=generator),
            "dvs": (torch.rand(views, 2, size, size, generator=generator) > 0.9).float()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scale", default="converged")
    parser.add_argument("--set", default="A", choices=("A", "B"))
    parser.add_argument("--precisions", default="fp32,bf16", help="comma-separated; bf16 is skipped without fast hardware")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=30, help="timed forward passes per round")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    models = committed_models(args.scale, args.set)
    if not models:
        raise SystemExit(f"no committed run under results/{args.scale}/runs/ for set {args.set}")
    precisions = [p for p in args.precisions.split(",") if p != "bf16" or has_fast_bf16("cpu")]
    sample = random_sample(get_scale(args.scale).image_size)
    loaded = {m: model_from_checkpoint(load_compact(path), device="cpu") for m, path in models.items()}
    rounds: dict[tuple[str, str], list[float]] = {(m, p): [] for m in loaded for p in precisions}
    for _ in range(args.rounds):
        for (model, precision), fps in rounds.items():
            fps.append(measure_fps(loaded[model], sample, warmup=3, repeats=args.repeats, precision=precision).fps)
    print(f"scale {args.scale}, set {args.set}, {device_description(torch.device('cpu'))}, {args.threads} threads, batch 1, "
          f"median of {args.rounds} rounds of {args.repeats} timed passes; precisions {', '.join(precisions)}"
          + ("" if "bf16" in precisions else " (bf16 skipped: no fast bfloat16 here)"))
    print("| model | run | " + " | ".join(f"FPS {p}" for p in precisions) + " |")
    print("| --- | --- |" + " --- |" * len(precisions))
    for model, path in models.items():
        cells = [f"{statistics.median(rounds[(model, p)]):.1f}" for p in precisions]
        print(f"| {model} | {path.parent.name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()

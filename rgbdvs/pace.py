"""How long one run of a scale will take on this machine, for the queue's stop time.

The committed runs' durations were measured on the machines that trained them (an AMX Xeon trained
A1 in bf16 at about 23 samples/s, an AVX2 EPYC does about 9), so the queue cannot go by them alone.
``expected_run_minutes`` times a few training steps and validation batches of the run's model here,
at the scale's image and batch size and in the run's precision, and multiplies by the epochs that
the committed runs of that model needed:

    minutes = epochs × (train / train speed + val / eval speed) × DATA_OVERHEAD + test / eval speed

It never answers less than the longest committed run of that model on this scale. For a run that
left half-done (by an interrupted queue or another machine) (``--log`` names its ``log.csv``), it counts only the epochs still to
come, and no fewer than the early stop's patience still needs after the run's best epoch:

    python -m rgbdvs.pace --scale converged --model A1 --precision bf16     # prints minutes
    python -m rgbdvs.pace --scale converged --model A1 --precision bf16 \
        --log runs/converged/train/A/A1/seed3-f786d9e2/log.csv             # the rest of that run
    python -m rgbdvs.pace --scale converged --model A1 --precision bf16 --set A --seed 3
                                          # the same, finding the folder reproduce would resume in
"""

from __future__ import annotations

import argparse
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import torch

from rgbdvs.runs import ROOT, committed_logs, longest_run_minutes
from rgbdvs.scales import Scale, get_scale

__all__ = ["DATA_OVERHEAD", "Pace", "Progress", "measure_speed", "committed_epochs", "expected_run_minutes",
           "read_progress"]

# Epoch time beyond the timed steps (data loading, logging, checkpoints, other work on the cores):
# converged_night3's A0 on an AVX2 EPYC took 37–43 s an epoch with the cores to itself, up to 121 s
# while tests ran and 57 s on average over its run, against 35 s of steps timed there (12.2 train /
# 50.7 validation samples/s): 1.1–1.2× alone, 1.6× that run. With the queue's +20 %, 1.4 covers both.
DATA_OVERHEAD = 1.4
RESULTS = ROOT / "results"


@dataclass(frozen=True)
class Pace:
    minutes: float
    epochs: int
    epochs_from: str  # where the epoch count came from
    train_samples_per_s: float
    eval_samples_per_s: float
    committed_minutes: float | None  # the longest committed run of the model on this scale
    load: float | None = None  # the 1-minute load average when the steps were timed (None: unknown)
    done: int = 0  # epochs an interrupted run already has; ``minutes`` and ``epochs`` are what remains

    def __str__(self) -> str:
        committed = "none" if self.committed_minutes is None else f"{self.committed_minutes:.0f} min"
        load = "" if self.load is None else f" (load average {self.load:.1f} on {os.cpu_count()} CPUs while timed)"
        done = f", {self.done} done" if self.done else ""
        return (f"{self.minutes:.0f} min: {self.epochs} epochs ({self.epochs_from}{done}) at {self.train_samples_per_s:.1f} "
                f"train / {self.eval_samples_per_s:.1f} eval samples/s measured here{load}; "
                f"longest committed {committed}")


def measure_speed(model_name: str, *, image_size: int, batch_size: int, precision: str, steps: int = 2,
                  model_options: dict | None = None, views: int = 4) -> tuple[float, float]:
    """(train, eval) samples per second of ``model_name`` on random inputs on this CPU: the median of
    ``steps`` SGD steps at ``batch_size`` (after one untimed), and of ``steps`` no-grad forwards."""
    from rgbdvs.models import build_model
    from rgbdvs.precision import autocast

    if steps < 1:
        raise ValueError(f"measure_speed: steps must be >= 1, got {steps}")
    generator = torch.Generator().manual_seed(0)
    model = build_model(model_name, **(model_options or {}))
    inputs = {"rgb": torch.rand(batch_size, views, 3, image_size, image_size, generator=generator),
              "dvs": (torch.rand(batch_size, views, 2, image_size, image_size, generator=generator) > 0.9).float()}
    optimizer = torch.optim.SGD(model.parameters(), lr=1e-3, momentum=0.9)

    def train_step() -> None:
        with autocast("cpu", precision):
            out = model(inputs)
        loss = sum(v.float().square().mean() for v in out.values())  # the speed, not the loss, is measured
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    def eval_step() -> None:
        with torch.no_grad(), autocast("cpu", precision):
            model(inputs)

    def median_seconds(fn, train: bool) -> float:
        model.train(train)
        fn()
        times = []
        for _ in range(steps):
            start = time.perf_counter()
            fn()
            times.append(time.perf_counter() - start)
        return sorted(times)[len(times) // 2]

    return batch_size / median_seconds(train_step, True), batch_size / median_seconds(eval_step, False)


@dataclass(frozen=True)
class Progress:
    """How far an interrupted run got: epochs in its log, and epochs since its best one."""
    epochs: int
    epochs_since_best: int


def read_progress(log: str | Path) -> Progress:
    """The progress of the run whose ``log.csv`` (rgbdvs.train's, one row per epoch) is ``log``."""
    import pandas as pd

    table = pd.read_csv(log)
    if "epochs_since_best" not in table.columns:
        raise ValueError(f"{log}: no 'epochs_since_best' column (columns: {', '.join(table.columns)}); "
                         "is it a training log.csv?")
    return Progress(len(table), int(table["epochs_since_best"].iloc[-1]) if len(table) else 0)


def committed_epochs(scale: Scale, model: str, *, results: Path = RESULTS) -> tuple[int, str]:
    """The most epochs any committed run of ``model`` took: on ``scale``, else on its baseline scale,
    else of any model on ``scale``; else the scale's epoch cap (200 where it has none)."""
    def most(scale_name: str, model_name: str | None) -> int | None:
        epochs = [len(log) for log in committed_logs(results / scale_name / "runs", model_name).values()]
        return max(epochs) if epochs else None

    for scale_name, model_name, source in ((scale.name, model, f"most of {model} on {scale.name}"),
                                           (scale.baseline, model, f"most of {model} on {scale.baseline}"),
                                           (scale.name, None, f"most of any model on {scale.name}")):
        if scale_name and (epochs := most(scale_name, model_name)):
            return epochs, source
    cap = scale.wnet_max_epochs if model == "W-Net" else scale.max_epochs
    return cap or 200, "the scale's cap"


def expected_run_minutes(scale: Scale, model: str, precision: str, *, results: Path = RESULTS,
                         steps: int = 2, progress: Progress | None = None) -> Pace:
    """The expected training-plus-test minutes of one run of ``model`` on ``scale`` here (no margin);
    with ``progress``, of the rest of that interrupted run: the epochs the committed runs needed less
    those done, but at least the early stop's patience less the epochs since its best, and within the
    epoch cap. The committed-run floor shrinks in the same proportion."""
    from rgbdvs.reproduce import Plan

    plan = Plan(scale=scale, seeds=(0,), wnet_seeds=(0,), models=(model,), sets=("A",), device="cpu", runs=None,
                out=None, precision=precision)
    config = plan.train_config(model, 0)
    train_speed, eval_speed = measure_speed(config.model, image_size=scale.image_size,
                                            batch_size=config.batch_size, precision=config.precision, steps=steps,
                                            model_options=config.model_options)
    total, source = committed_epochs(scale, model, results=results)
    epochs, done = total, 0
    if progress is not None:
        done = progress.epochs
        epochs = max(total - done, config.early_stop_patience - progress.epochs_since_best, 1)
        if config.max_epochs:
            epochs = max(min(epochs, config.max_epochs - done), 0)
    n_train, n_val, n_test = (scale.sizes[k] for k in ("train", "val", "test"))
    epoch_s = (n_train / train_speed + n_val / eval_speed) * DATA_OVERHEAD
    minutes = (epochs * epoch_s + n_test / eval_speed) / 60
    committed = longest_run_minutes(results / scale.name / "runs", model)
    floor = (committed or 0.0) * min(epochs / total, 1.0)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None  # other work slows the timed steps
    return Pace(max(minutes, floor), epochs, source, train_speed, eval_speed, committed, load, done)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rgbdvs.pace", description=__doc__.split("\n")[0])
    parser.add_argument("--scale", required=True)
    parser.add_argument("--model", required=True)
    parser.add_argument("--precision", default="fp32")
    parser.add_argument("--log", type=Path, help="log.csv of an interrupted run of this model: time only its rest")
    parser.add_argument("--set", help="with --seed: the run; if runs/ holds it half-done (the folder reproduce "
                                      "resumes it in) or results/<scale>/partial/ does, time only its rest")
    parser.add_argument("--seed", type=int)
    parser.add_argument("--verbose", action="store_true", help="say how the minutes were reached (on stderr)")
    args = parser.parse_args(argv)
    if (args.set is None) != (args.seed is None) or (args.set is not None and args.log is not None):
        parser.error("--set and --seed go together, and not with --log")
    log = args.log
    if args.set is not None:
        from rgbdvs import partial
        from rgbdvs.reproduce import resume_dir
        from rgbdvs.runs import RunTag

        tag = RunTag(args.set, args.model, args.seed)
        folder = resume_dir(args.scale, tag, precision=args.precision)
        saved = partial.saved_dir(RESULTS / args.scale, tag) / partial.LOG  # reproduce resumes from there
        log = (folder / "log.csv" if folder is not None and (folder / "log.csv").is_file()
               else saved if saved.is_file() else None)
    progress = read_progress(log) if log else None
    pace = expected_run_minutes(get_scale(args.scale), args.model, args.precision, progress=progress)
    if args.verbose:
        import sys

        rest = f" (the rest of {log})" if log else ""
        print(f"[pace] {args.scale} {args.model} ({args.precision}){rest}: {pace}", file=sys.stderr)
    print(math.ceil(pace.minutes))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

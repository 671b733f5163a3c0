"""Speed and size of the models: parameters, MACs, batch-1 FPS, training samples/s.

    python benchmarks/benchmark_models.py --threads 2
    python benchmarks/benchmark_models.py --device cuda --repeats 50

Models timed in one round are interleaved (A0, A1, W-Net, references, then again), so
load from other processes hits all of them alike; the median of the rounds is reported.
The per-view reference (``ReferenceMultiViewNet``, Python loops over the views) is the
baseline in float32 and in float64 (the authors trained and ran in float64).
Targets on CPU: A1 ≥ 2× reference float32 and ≥ 6× reference float64 at batch 1;
A1 training ≥ 1.5× reference float32 at batch 16.
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Callable

import torch
import torch.nn.functional as F
from torch import nn

from rgbdvs.models import ReferenceMultiViewNet, build_model, count_macs, count_parameters, load_from_fast


def make_inputs(batch: int, size: int, device: torch.device, dtype: torch.dtype) -> dict[str, torch.Tensor]:
    generator = torch.Generator().manual_seed(0)
    inputs = {
        "rgb": torch.rand(batch, 4, 3, size, size, generator=generator),
        "dvs": (torch.rand(batch, 4, 2, size, size, generator=generator) > 0.9).float(),
    }
    return {k: v.to(device=device, dtype=dtype) for k, v in inputs.items()}


def synchronize(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def interleaved_median(jobs: dict[str, Callable[[], object]], repeats: int, warmup: int, device) -> dict[str, float]:
    """Median seconds per call of each job, timing the jobs round-robin."""
    for job in jobs.values():
        for _ in range(warmup):
            job()
    synchronize(device)
    times: dict[str, list[float]] = {name: [] for name in jobs}
    for _ in range(repeats):
        for name, job in jobs.items():
            start = time.perf_counter()
            job()
            synchronize(device)
            times[name].append(time.perf_counter() - start)
    return {name: statistics.median(t) for name, t in times.items()}


def training_step(model: nn.Module, inputs: dict[str, torch.Tensor], targets: dict[str, torch.Tensor]):
    optimizer = torch.optim.SGD(model.parameters(), lr=0.01, momentum=0.9, weight_decay=1e-4)

    def step() -> None:
        out = model(inputs)
        loss = F.binary_cross_entropy(out["seg"], targets["seg"]) + F.smooth_l1_loss(
            out["depth"], targets["depth"], beta=0.5
        )
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    return step


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    parser.add_argument("--repeats", type=int, default=10, help="timed rounds for inference")
    parser.add_argument("--train-repeats", type=int, default=4, help="timed rounds for training steps")
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--device", default="cpu", help="cpu or cuda")
    parser.add_argument("--size", type=int, default=128, help="image height = width")
    parser.add_argument("--train-batch", type=int, default=16)
    parser.add_argument("--wnet-width", type=float, default=1.0, help="W-Net width multiplier")
    parser.add_argument("--skip-wnet", action="store_true")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    torch.manual_seed(0)
    print(
        f"torch {torch.__version__}, device {device}, threads {torch.get_num_threads()}, "
        f"size {args.size}×{args.size}, 4 views"
    )

    models: dict[str, nn.Module] = {
        "A0": build_model("A0", device=device),
        "A1": build_model("A1", device=device),
    }
    if not args.skip_wnet:
        models["W-Net"] = build_model("W-Net", device=device, width=args.wnet_width)
    reference = ReferenceMultiViewNet(modalities=("rgb", "dvs")).to(device)
    load_from_fast(reference, models["A1"])
    reference_a0 = ReferenceMultiViewNet(modalities=("rgb",)).to(device)
    load_from_fast(reference_a0, models["A0"])
    baselines = {
        "ref A0 f32": reference_a0,
        "ref A1 f32": reference,
        "ref A1 f64": ReferenceMultiViewNet(modalities=("rgb", "dvs")).to(device, torch.float64),
    }
    load_from_fast(baselines["ref A1 f64"], models["A1"])

    # --- size -----------------------------------------------------------------------------
    one = make_inputs(1, args.size, device, torch.float32)
    print(f"\n{'model':<12}{'parameters':>14}{'GMACs (convs)':>16}")
    for name, model in {**models, "ref A1": reference}.items():
        print(f"{name:<12}{count_parameters(model):>14,}{count_macs(model, one) / 1e9:>16.3f}")

    # --- batch-1 inference ----------------------------------------------------------------
    jobs = {}
    for name, model in {**models, **baselines}.items():
        model.eval()
        x = make_inputs(1, args.size, device, next(model.parameters()).dtype)
        jobs[name] = lambda model=model, x=x: model(x)
    with torch.inference_mode():
        seconds = interleaved_median(jobs, args.repeats, args.warmup, device)
    print(f"\nbatch-1 inference, median of {args.repeats} (eval, inference_mode)")
    print(f"{'model':<12}{'ms':>10}{'FPS':>10}")
    for name, s in seconds.items():
        print(f"{name:<12}{1e3 * s:>10.1f}{1 / s:>10.1f}")

    # --- training -------------------------------------------------------------------------
    batch = args.train_batch
    x = make_inputs(batch, args.size, device, torch.float32)
    targets = {
        "seg": (torch.rand(batch, 4, 6, args.size, args.size, device=device) > 0.5).float(),
        "depth": torch.rand(batch, 4, 1, args.size, args.size, device=device),
    }
    train_jobs = {
        "A1": training_step(models["A1"].train(), x, targets),
        "ref A1 f32": training_step(reference.train(), x, targets),
    }
    train_seconds = interleaved_median(train_jobs, args.train_repeats, 1, device)
    print(f"\ntraining, batch {batch} (forward + backward + SGD step), median of {args.train_repeats}")
    print(f"{'model':<12}{'s/step':>10}{'samples/s':>12}")
    for name, s in train_seconds.items():
        print(f"{name:<12}{s:>10.3f}{batch / s:>12.1f}")

    # --- against the targets --------------------------------------------------------------
    rows = [
        ("A1 vs ref A1 f32, inference", seconds["ref A1 f32"] / seconds["A1"], 2.0),
        ("A1 vs ref A1 f64, inference", seconds["ref A1 f64"] / seconds["A1"], 6.0),
        ("A0 vs ref A0 f32, inference", seconds["ref A0 f32"] / seconds["A0"], None),
        ("A1 vs ref A1 f32, training", train_seconds["ref A1 f32"] / train_seconds["A1"], 1.5),
    ]
    if "W-Net" in seconds:
        rows.append(("A1 vs 4 W-Nets, inference", seconds["W-Net"] / seconds["A1"], None))
    print(f"\n{'speed-up':<30}{'measured':>10}{'target':>8}  ")
    for label, ratio, target in rows:
        verdict = "" if target is None else ("met" if ratio >= target else "NOT met")
        target_text = "" if target is None else f"≥{target:g}×"
        print(f"{label:<30}{ratio:>9.2f}×{target_text:>8}  {verdict}")


if __name__ == "__main__":
    main()

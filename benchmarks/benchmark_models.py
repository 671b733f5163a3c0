"""Training and inference speed of A1: rgbdvs's grouped model against the per-view reference.

    python benchmarks/benchmark_models.py --threads 2 > results/benchmark_models.txt

One run, every variant timed round-robin (interleaved repeats, so load from other processes
hits all variants alike), median of the rounds. Per image size (64 and 128 px): training at
batch 16 (forward + backward + SGD step, samples/s) and inference at batch 1 (eval,
inference_mode, FPS), in fp32 and bf16 (``rgbdvs.precision.autocast``; bf16 twice: torch's own
kernels, "bf16", and float32 kernels on bf16-rounded operands, "bf16-emu"), each as a ratio to
the per-view reference in fp32 and as a fraction of the compute limit: 3.4 GFLOP per 4-view
A1 forward at 128 px (× (size/128)²), training 3× the forward, against matmul ceilings this
script measures (2048² matmuls at the same thread count). Then the share of a training
step spent waiting for data with the real DataLoader on a ci-sized set.

Variants: ``ref`` = ReferenceMultiViewNet (Python loops over views); ``nhwc``/``nchw`` = the
grouped MultiViewNet with channels-last or NCHW activations; ``fused`` = BatchNorm folded
into the convs (``fuse_for_inference``); ``compiled`` = torch.compile (``--compile``; falls
back to eager with a warning when it fails). ``--profile bf16 --sizes 64`` prints which
operators take the training time instead.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
import warnings
from pathlib import Path
from typing import Callable

import torch
import torch.nn.functional as F
from torch import nn

from rgbdvs.models import MultiViewNet, ReferenceMultiViewNet, load_from_fast
from rgbdvs.precision import autocast, bf16_kernels, has_fast_bf16

A1_FORWARD_GFLOP_128 = 3.4  # one 4-view A1 forward at 128 px (2 × 1.7 GMACs)
# A row's precision label → (autocast precision, bf16 kernels).
PRECISION_LABELS = {"fp32": ("fp32", None), "bf16": ("bf16", "native"), "bf16-emu": ("bf16", "fp32-emulated")}
TARGETS = {  # (mode, size, variant precision) → speed-up over the per-view fp32 reference
    ("train", 128, "bf16"): 4.0, ("train", 128, "fp32"): 1.5, ("train", 64, "bf16"): 4.0,
    ("infer", 128, "fp32"): 3.0, ("infer", 128, "bf16"): 6.0,
}


def make_inputs(batch: int, size: int, *, seed: int = 0) -> dict[str, torch.Tensor]:
    generator = torch.Generator().manual_seed(seed)
    return {"rgb": torch.rand(batch, 4, 3, size, size, generator=generator),
            "dvs": (torch.rand(batch, 4, 2, size, size, generator=generator) > 0.9).float()}


def make_targets(batch: int, size: int, *, seed: int = 1) -> dict[str, torch.Tensor]:
    generator = torch.Generator().manual_seed(seed)
    return {"seg": (torch.rand(batch, 4, 6, size, size, generator=generator) > 0.5).float(),
            "depth": torch.rand(batch, 4, 1, size, size, generator=generator)}


def interleaved_median(jobs: dict[str, Callable[[], object]], repeats: int, warmup: int) -> dict[str, float]:
    """Median seconds per call of each job, timing the jobs round-robin after ``warmup`` calls each."""
    for job in jobs.values():
        for _ in range(warmup):
            job()
    times: dict[str, list[float]] = {name: [] for name in jobs}
    for _ in range(repeats):
        for name, job in jobs.items():
            start = time.perf_counter()
            job()
            times[name].append(time.perf_counter() - start)
    return {name: statistics.median(t) for name, t in times.items()}


def matmul_ceiling(dtype: torch.dtype, n: int = 2048, repeats: int = 5) -> float:
    """Best GFLOP/s of an n×n matmul in ``dtype`` at the current thread count."""
    a, b = torch.rand(n, n, dtype=dtype), torch.rand(n, n, dtype=dtype)
    torch.mm(a, b)
    best = min(_timed(lambda: torch.mm(a, b)) for _ in range(repeats))
    return 2 * n**3 / best / 1e9


def _timed(fn: Callable[[], object]) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def training_step(model: nn.Module, inputs, targets, label: str) -> Callable[[], None]:
    optimizer = torch.optim.SGD(model.parameters(), lr=0.01, momentum=0.9, weight_decay=1e-4)
    precision, kernels = PRECISION_LABELS[label]

    def step() -> None:
        with autocast("cpu", precision, kernels=kernels):
            out = model(inputs)
        loss = F.binary_cross_entropy(out["seg"].float(), targets["seg"]) + F.smooth_l1_loss(
            out["depth"].float(), targets["depth"], beta=0.5)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    return step


def inference_call(model: nn.Module, inputs, label: str) -> Callable[[], object]:
    precision, kernels = PRECISION_LABELS[label]

    def call() -> object:
        with torch.inference_mode(), autocast("cpu", precision, kernels=kernels):
            return model(inputs)

    return call


def maybe_compile(model: nn.Module, inputs, precision: str) -> nn.Module | None:
    """torch.compile'd model, or None (with a warning) when compiling or its first call fails."""
    try:
        compiled = torch.compile(model)
        inference_call(compiled, inputs, precision)()
        return compiled
    except Exception as error:  # no compiler, unsupported op, …: eager it is
        warnings.warn(f"torch.compile failed ({type(error).__name__}: {str(error)[:120]}); using eager")
        return None


def models(seed: int = 0) -> tuple[dict[str, nn.Module], ReferenceMultiViewNet]:
    torch.manual_seed(seed)
    fast = MultiViewNet(modalities=("rgb", "dvs"))
    nchw = MultiViewNet(modalities=("rgb", "dvs"), channels_last=False)
    nchw.load_state_dict(fast.state_dict())
    reference = ReferenceMultiViewNet(modalities=("rgb", "dvs"))
    load_from_fast(reference, fast)
    return {"nhwc": fast, "nchw": nchw}, reference


def bench_size(size: int, args, ceilings: dict[str, float]) -> list[tuple]:
    """Rows (mode, size, variant, precision, seconds, per-second, fraction of the limit)."""
    grouped, reference = models()
    rows = []
    # --- training, batch 16 ---
    x, y = make_inputs(args.train_batch, size), make_targets(args.train_batch, size)
    jobs = {}
    for precision in args.precisions:
        jobs[("ref", precision)] = training_step(reference.train(), x, y, precision)
        for layout, model in grouped.items():
            jobs[(layout, precision)] = training_step(model.train(), x, y, precision)
    flop = 3 * A1_FORWARD_GFLOP_128 * (size / 128) ** 2 * args.train_batch
    for (variant, precision), s in interleaved_median(jobs, args.train_repeats, 1).items():
        rows.append(("train", size, variant, precision, s, args.train_batch / s, flop / s / ceilings[precision]))
    # --- inference, batch 1 ---
    x = make_inputs(1, size)
    eval_models = {"ref": reference.eval(), **{k: m.eval() for k, m in grouped.items()}}
    eval_models.update({f"{k} fused": m.fuse_for_inference() for k, m in grouped.items()})
    jobs = {}
    for precision in args.precisions:
        for variant, model in eval_models.items():
            jobs[(variant, precision)] = inference_call(model, x, precision)
        if args.compile:
            compiled = maybe_compile(eval_models["nhwc fused"], x, precision)
            if compiled is not None:
                jobs[("nhwc fused compiled", precision)] = inference_call(compiled, x, precision)
    flop = A1_FORWARD_GFLOP_128 * (size / 128) ** 2
    for (variant, precision), s in interleaved_median(jobs, args.repeats, args.warmup).items():
        rows.append(("infer", size, variant, precision, s, 1 / s, flop / s / ceilings[precision]))
    return rows


def print_rows(rows: list[tuple]) -> None:
    base = {(m, size): s for m, size, v, p, s, *_ in rows if v == "ref" and p == "fp32"}
    print(f"\n{'mode':<6}{'px':>4}  {'variant':<22}{'prec':<9}{'ms':>9}{'per s':>9}{'vs ref fp32':>13}{'of limit':>10}")
    for mode, size, variant, precision, s, rate, fraction in rows:
        print(f"{mode:<6}{size:>4}  {variant:<22}{precision:<9}{1e3 * s:>9.1f}{rate:>9.1f}"
              f"{base[(mode, size)] / s:>12.2f}×{100 * fraction:>9.1f}%", flush=True)


def print_targets(rows: list[tuple]) -> None:
    base = {(m, size): s for m, size, v, p, s, *_ in rows if v == "ref" and p == "fp32"}
    print(f"\n{'target (best variant)':<40}{'best variant':<24}{'measured':>9}{'target':>8}")
    for (mode, size, precision), target in TARGETS.items():
        candidates = [(base[(mode, sz)] / s, v) for m, sz, v, p, s, *_ in rows
                      if (m, sz, p) == (mode, size, precision) and v != "ref"]
        candidates += [(base[(mode, sz)] / s, f"{v} ({p})") for m, sz, v, p, s, *_ in rows
                       if (m, sz) == (mode, size) and p != precision and p.startswith(precision) and v != "ref"]
        if not candidates:
            continue
        ratio, variant = max(candidates)
        verdict = "met" if ratio >= target else "NOT met"
        print(f"{f'{mode} {size} px {precision}':<40}{variant:<24}{ratio:>8.2f}×{f'≥{target:g}×':>8}  {verdict}")


def data_wait_share(args) -> None:
    """Share of training-step time spent in the DataLoader (num_workers as in the scales: 0)."""
    from rgbdvs.data import AuthorsLayoutDataset, write_dataset
    from rgbdvs.train import collate, model_inputs

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.data_root) if args.data_root else Path(tmp)
        if not args.data_root:
            write_dataset(root, "A", sizes={"train": 48, "val": 16, "test": 16}, seed=0, image_size=64, workers=1,
                          progress=False)
        dataset = AuthorsLayoutDataset(root, ("A", "train"))
        model, _ = models()
        model = model["nhwc"].train()
        optimizer = torch.optim.SGD(model.parameters(), lr=0.01, momentum=0.9)
        for precision in args.precisions:
            loader = torch.utils.data.DataLoader(dataset, batch_size=args.train_batch, shuffle=True,
                                                 collate_fn=collate, num_workers=0,
                                                 generator=torch.Generator().manual_seed(0))
            waiting = 0.0
            start = last = time.perf_counter()
            for batch in loader:
                waiting += time.perf_counter() - last  # the step waits here for the next batch
                with autocast("cpu", PRECISION_LABELS[precision][0], kernels=PRECISION_LABELS[precision][1]):
                    out = model(model_inputs(batch))
                loss = F.binary_cross_entropy(out["seg"].float(), batch["seg"])
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
                last = time.perf_counter()
            total = last - start
            print(f"data wait, {len(dataset)} samples at {dataset[0]['rgb'].shape[-1]} px, {precision}: "
                  f"{100 * waiting / total:.1f}% of {total:.2f} s (DataLoader, num_workers=0)", flush=True)


def profile_training(size: int, precision: str, args) -> None:
    """torch.profiler table of two training steps of the grouped NHWC model: which ops take the time."""
    from torch.profiler import ProfilerActivity, profile

    model = models()[0]["nhwc"].train()
    step = training_step(model, make_inputs(args.train_batch, size), make_targets(args.train_batch, size), precision)
    step()
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        step()
        step()
    print(f"\nprofile: A1 nhwc training, batch {args.train_batch}, {size} px, {precision}, 2 steps")
    print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=15, max_name_column_width=40))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--sizes", type=int, nargs="+", default=[64, 128])
    parser.add_argument("--repeats", type=int, default=10, help="timed rounds for inference")
    parser.add_argument("--train-repeats", type=int, default=3, help="timed rounds for training steps")
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--train-batch", type=int, default=16)
    parser.add_argument("--compile", action="store_true", help="also time torch.compile'd inference")
    parser.add_argument("--data-root", default=None, help="an authors'-layout set A for the data-wait share "
                        "(default: write a ci-sized one to a temporary folder)")
    parser.add_argument("--skip-data", action="store_true")
    parser.add_argument("--precisions", nargs="+", choices=list(PRECISION_LABELS), default=list(PRECISION_LABELS),
                        help="bf16 = torch's kernels (oneDNN: AMX/AVX512-BF16 where present, else emulated and "
                             "slow), bf16-emu = float32 kernels on bf16-rounded operands (rgbdvs.precision)")
    parser.add_argument("--profile", choices=list(PRECISION_LABELS), default=None,
                        help="only print a torch.profiler table of training at the first size, in this precision")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    if args.profile:
        profile_training(args.sizes[0], args.profile, args)
        return
    ceilings = {"fp32": matmul_ceiling(torch.float32)}
    ceilings["bf16"] = matmul_ceiling(torch.bfloat16) if "bf16" in args.precisions else float("nan")
    ceilings["bf16-emu"] = ceilings["fp32"]  # float32 kernels
    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}, fast bf16: {has_fast_bf16('cpu')}, "
          f"cpu capability {torch.backends.cpu.get_cpu_capability()}, "
          f"rgbdvs trains bf16 here with kernels: {bf16_kernels('cpu')}")
    print(f"matmul ceilings measured now (2048²): fp32 {ceilings['fp32']:.0f} GFLOP/s, bf16 {ceilings['bf16']:.0f} "
          f"GFLOP/s (an idle AMX Xeon gave 284 and 1835)")
    print(f"compute limit: {A1_FORWARD_GFLOP_128} GFLOP per A1 forward at 128 px × (size/128)²; training 3× forward",
          flush=True)
    if not args.skip_data:
        data_wait_share(args)
    rows = []
    for size in args.sizes:  # printed per size, so that a run cut short still reports
        size_rows = bench_size(size, args, ceilings)
        print_rows(size_rows)
        rows += size_rows
    print_targets(rows)


if __name__ == "__main__":
    main()

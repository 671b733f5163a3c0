"""How close rgbdvs's bf16 on float32 kernels ("fp32-emulated") comes to torch's own bf16 kernels.

    python benchmarks/check_bf16_emulation.py > results/bf16_emulation.txt

Two parts, both printed as numbers:
1. One grouped convolution, forward and backward: the share of output / gradient elements equal to
   the exact result (float64 on the bf16-rounded operands, rounded once to bf16), and the largest
   relative departure from it, for each kernel implementation on this machine.
2. A committed converged-scale checkpoint (float16 weights) tested on the first ``--samples`` test
   samples of its set in fp32, in bf16 with torch's kernels and in bf16 emulated: per-sample TM,
   MAE and IoU differences between the three, and against the evaluation committed with the run
   (bf16 on an AMX Xeon, from its float32 weights). Needs the set under runs/converged/data/
   (``snakemake --cores 2 runs/converged/data/A.data_key.json``, or ``B``).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch
import torch.nn.functional as F

from rgbdvs.precision import BF16_KERNELS, BF16_KERNELS_ENV, autocast, has_fast_bf16

ROOT = Path(__file__).resolve().parents[1]


def convolution_check(seed: int = 0) -> None:
    g = torch.Generator().manual_seed(seed)
    x0 = torch.rand(2, 16, 24, 24, generator=g)
    weight = torch.randn(32, 4, 3, 3, generator=g) * 0.2  # 4 groups
    bias = torch.randn(32, generator=g)
    grad_out = torch.randn(2, 32, 24, 24, generator=g).to(torch.bfloat16)

    x64 = x0.to(torch.bfloat16).double().requires_grad_()
    w64 = weight.to(torch.bfloat16).double().requires_grad_()
    y64 = F.conv2d(x64, w64, bias.to(torch.bfloat16).double(), padding=1, groups=4)
    y64.backward(grad_out.double())
    exact = {"output": y64.detach(), "input grad": x64.grad, "weight grad": w64.grad}
    print("1. grouped conv2d 16→32 ch, 3×3, 4 groups, 2×24×24: "
          "agreement with the exact result rounded once to bf16")
    print(f"{'kernels':<16}{'tensor':<13}{'unequal':>16}{'max rel':>10}   (rel: to max(|exact|, 0.01))")
    for kernels in BF16_KERNELS:
        x = x0.clone().requires_grad_()
        w = weight.clone().requires_grad_()
        with autocast("cpu", "bf16", kernels=kernels):
            y = F.conv2d(x, w, bias, padding=1, groups=4)
        y.backward(grad_out)
        for name, got in (("output", y), ("input grad", x.grad), ("weight grad", w.grad)):
            ref = exact[name].to(torch.bfloat16).double()
            got = got.detach().to(torch.bfloat16).double()
            rel = ((got - ref).abs() / ref.abs().clamp_min(1e-2)).max().item()
            unequal = f"{int((got != ref).sum())} of {got.numel()}"
            print(f"{kernels:<16}{name:<13}{unequal:>16}{rel:>10.2e}")


def checkpoint_check(tag: str, samples: int) -> None:
    from rgbdvs.checkpoint import load_compact, model_from_checkpoint
    from rgbdvs.data import AuthorsLayoutDataset
    from rgbdvs.evaluate import evaluate

    run = ROOT / "results" / "converged" / "runs" / tag
    data = ROOT / "runs" / "converged" / "data" / tag[0]
    if not data.is_dir():
        raise SystemExit(f"{data} is missing: "
                         f"snakemake --cores 2 runs/converged/data/{tag[0]}.data_key.json")
    dataset = AuthorsLayoutDataset(data, (tag[0], "test"))
    model = model_from_checkpoint(load_compact(run / "best.compact.pt"))
    committed = pd.read_csv(run / "eval" / "per_sample.csv")[["tm", "mae", "iou"]].to_numpy()[:samples]
    scores = {}
    print(f"\n2. {tag} (float16 weights) on the first {samples} test samples of set {tag[0]}")
    for label, precision, kernels in (("fp32", "fp32", None), ("bf16 native", "bf16", "native"),
                                      ("bf16 emulated", "bf16", "fp32-emulated")):
        os.environ[BF16_KERNELS_ENV] = kernels or "auto"  # evaluate() asks precision.bf16_kernels
        start = time.perf_counter()
        result = evaluate(model, dataset, limit=samples, progress=False, precision=precision)
        scores[label] = result.per_sample[["tm", "mae", "iou"]].to_numpy()
        print(f"   {label:<14} test TM {result.summary['tm']:.5f} in {time.perf_counter() - start:5.1f} s")
    scores["committed (AMX bf16)"] = committed
    print(f"   {'pair':<38}{'TM mean |d|':>12}{'TM max':>10}{'MAE max':>10}{'IoU max':>10}")
    for a, b in (("bf16 emulated", "bf16 native"), ("fp32", "bf16 native"), ("fp32", "bf16 emulated"),
                 ("bf16 emulated", "committed (AMX bf16)"), ("bf16 native", "committed (AMX bf16)"),
                 ("fp32", "committed (AMX bf16)")):
        d = np.abs(scores[a] - scores[b])
        print(f"   {a + ' vs ' + b:<38}{d[:, 0].mean():>12.2e}{d[:, 0].max():>10.2e}{d[:, 1].max():>10.2e}"
              f"{d[:, 2].max():>10.2e}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--tag", default="A_A1_seed0")
    parser.add_argument("--samples", type=int, default=40)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    cpu = next((line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name")), "?")
    print(f"torch {torch.__version__}, {cpu}, threads {torch.get_num_threads()}, fast bf16: {has_fast_bf16('cpu')}, "
          f"cpu capability {torch.backends.cpu.get_cpu_capability()}\n")
    convolution_check()
    checkpoint_check(args.tag, args.samples)


if __name__ == "__main__":
    main()

"""Would two training runs side by side, one thread each, train more samples per second than one
run on every core? The question behind running a queue's runs two at a time on a small CPU.

    python benchmarks/benchmark_parallel_runs.py --model A0 --size 96 --batch 16 --steps 6

Each layout (``processes × threads``, their product the machine's cores) starts its processes
together; each times ``--steps`` training steps (forward, the paper's two losses, backward, SGD)
after two warm-up steps (benchmark_models.training_step), in the precision the converged queue
trains in. Printed: seconds a step in each process and the samples per second of all processes
together. Run it with nothing else on the machine (no training beside it).
"""
from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import time

import torch
from benchmark_models import make_inputs, make_targets, training_step  # this folder's model benchmark

from rgbdvs.models import build_model
from rgbdvs.precision import bf16_kernels


def _worker(model_name: str, size: int, batch: int, steps: int, threads: int, label: str,
            start: mp.Barrier, out: mp.Queue) -> None:
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    step = training_step(build_model(model_name), make_inputs(batch, size), make_targets(batch, size), label)
    for _ in range(2):
        step()
    start.wait()  # time the layout's processes over the same wall-clock span
    begin = time.perf_counter()
    for _ in range(steps):
        step()
    out.put(time.perf_counter() - begin)


def run_layout(processes: int, threads: int, args) -> tuple[list[float], float]:
    """Per-process seconds a step, and all processes' samples per second."""
    context = mp.get_context("spawn")
    start, out = context.Barrier(processes), context.Queue()
    # benchmark_models' precision label: bf16 with the kernels the queue trains with on this machine
    label = "fp32" if args.precision == "fp32" else {"native": "bf16", "fp32-emulated": "bf16-emu"}[bf16_kernels("cpu")]
    workers = [context.Process(target=_worker, args=(args.model, args.size, args.batch, args.steps, threads,
                                                     label, start, out)) for _ in range(processes)]
    for w in workers:
        w.start()
    seconds = [out.get() for _ in workers]
    for w in workers:
        w.join()
        if w.exitcode:
            raise RuntimeError(f"benchmark_parallel_runs: a worker of layout {processes}×{threads} exited "
                               f"with code {w.exitcode}")
    per_step = [s / args.steps for s in seconds]
    return per_step, sum(args.batch / s for s in per_step)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", default="A0", choices=("A0", "A1"))
    parser.add_argument("--size", type=int, default=96)
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--steps", type=int, default=6)
    parser.add_argument("--precision", default="bf16", choices=("fp32", "bf16"))
    args = parser.parse_args()
    cores = os.cpu_count() or 1
    layouts = [(p, cores // p) for p in range(1, cores + 1) if cores % p == 0]
    print(f"# {args.model} training at {args.size} px, batch {args.batch}, {args.precision} "
          f"(bf16 kernels: {bf16_kernels('cpu')}), {args.steps} timed steps; torch {torch.__version__}, {cores} cores")
    print(f"{'processes':>9} {'threads':>7} {'s/step each':>22} {'samples/s total':>16}")
    base = None
    for processes, threads in layouts:
        per_step, total = run_layout(processes, threads, args)
        base = base or total
        each = ", ".join(f"{s:.2f}" for s in per_step)
        print(f"{processes:>9} {threads:>7} {each:>22} {total:>16.2f}  ({total / base:.2f}× of 1 process)")


if __name__ == "__main__":
    main()

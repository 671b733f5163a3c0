"""Test-set evaluation (Table 1) and inference speed.

Table 1 reports, per model and test set, the mean over the 1000 test samples of TM, MAE and
IoU, each "±" the variance over the per-sample results, and FPS at batch size 1. Here every
sample is scored alone (batch size 1, as the authors' predict.py does), and the results are
also broken down per class and per condition (time of day, weather) from each sample's meta.
"""

from __future__ import annotations

import os
import platform
import statistics
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch
from torch.utils.data import DataLoader, Dataset
from tqdm.auto import tqdm

from rgbdvs.constants import CLASSES, METRICS, SEG_THRESHOLD
from rgbdvs.metrics import iou_counts, per_sample_metrics, total_metric
from rgbdvs.batching import collate, model_inputs, to_device
from rgbdvs.fileio import atomic_write
from rgbdvs.precision import autocast, full_precision

CONDITIONS = ("time_of_day", "weather")


@dataclass
class Evaluation:
    per_sample: pd.DataFrame  # one row per test sample: meta, mae, iou, tm, iou_/inter_/union_<class>
    per_class: pd.DataFrame  # one row per class: pooled IoU and the mean of per-sample IoUs
    by_condition: pd.DataFrame  # mean/var of the metrics per time of day and per weather
    summary: dict[str, float]  # mean and variance of mae, iou, tm over samples; n

    def save(self, directory: str | Path, *, prefix: str = "") -> dict[str, Path]:
        """Write the three tables as CSV (and the summary as a one-row CSV); return the paths."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        paths = {name: directory / f"{prefix}{name}.csv" for name in ("per_sample", "per_class", "by_condition", "summary")}
        tables = {"per_sample": self.per_sample, "per_class": self.per_class, "by_condition": self.by_condition,
                  "summary": pd.DataFrame([self.summary])}
        for name, table in tables.items():  # each atomically: a kill mid-write leaves no half CSV
            atomic_write(paths[name], lambda tmp, t=table: t.to_csv(tmp, index=False))
        return paths


def summarize(per_sample: pd.DataFrame) -> dict[str, float]:
    """Mean and (population) variance over the per-sample results, as Table 1's "±"."""
    out: dict[str, float] = {"n": int(len(per_sample))}
    for m in METRICS:
        out[m] = float(per_sample[m].mean())
        out[f"{m}_var"] = float(per_sample[m].var(ddof=0))
    return out


def by_condition(per_sample: pd.DataFrame) -> pd.DataFrame:
    """Mean and variance of each metric per value of each condition column present."""
    frames = []
    for cond in CONDITIONS:
        if cond not in per_sample:
            continue
        g = per_sample.groupby(cond, sort=True)[list(METRICS)]
        stats = g.mean().add_prefix("").join(g.var(ddof=0).add_suffix("_var")).join(g.size().rename("n"))
        frames.append(stats.reset_index().rename(columns={cond: "value"}).assign(condition=cond))
    if not frames:
        return pd.DataFrame(columns=["condition", "value", *METRICS, "n"])
    out = pd.concat(frames, ignore_index=True)
    return out[["condition", "value", *METRICS, *(f"{m}_var" for m in METRICS), "n"]]


def model_dtype(model: torch.nn.Module) -> torch.dtype:
    """The floating dtype of the model's parameters (float32 for a model without any)."""
    for p in model.parameters():
        if p.is_floating_point():
            return p.dtype
    return torch.float32


def cast_inputs(inputs: dict[str, torch.Tensor], dtype: torch.dtype) -> dict[str, torch.Tensor]:
    """Floating inputs in ``dtype``: the samples are float32, a model run in float64 needs float64 inputs."""
    return {k: v.to(dtype) if v.is_floating_point() else v for k, v in inputs.items()}


@torch.inference_mode()
def evaluate(
    model: torch.nn.Module,
    dataset: Dataset,
    *,
    device: str | torch.device = "cpu",
    limit: int | None = None,
    progress: bool = True,
    precision: str = "fp32",
) -> Evaluation:
    """Score every sample of ``dataset`` (the first ``limit`` when given) alone, at batch size 1.

    ``precision`` "bf16" runs the forward pass under bfloat16 autocast; metrics are float32."""
    device = torch.device(device)
    model = model.to(device).eval()
    dtype = model_dtype(model)
    n = len(dataset) if limit is None else min(limit, len(dataset))
    loader = DataLoader(torch.utils.data.Subset(dataset, range(n)), batch_size=1, shuffle=False, collate_fn=collate)
    rows: list[dict[str, Any]] = []
    inter = torch.zeros(len(CLASSES), dtype=torch.float64)
    union = torch.zeros(len(CLASSES), dtype=torch.float64)
    for batch in tqdm(loader, desc="evaluate", leave=False, disable=not progress):
        batch = to_device(batch, device)
        with autocast(device, precision):
            outputs = model(cast_inputs(model_inputs(batch), dtype))
        outputs = full_precision(outputs)  # metrics never in bf16
        scores = per_sample_metrics(outputs, batch)
        i_c, u_c = (c.double().cpu() for c in  # per class, (6,)
                    iou_counts(outputs["seg"], batch["seg"], threshold=SEG_THRESHOLD, dims=(0, 1, 3, 4)))
        inter += i_c
        union += u_c
        row = {k: v[0] for k, v in batch.get("meta", {}).items()}
        row.update({m: float(scores[m][0]) for m in METRICS})
        # Per-class IoU of this sample; NaN where the class is in neither prediction nor target.
        row.update({f"iou_{c}": float(i_c[j] / u_c[j]) if u_c[j] > 0 else float("nan") for j, c in enumerate(CLASSES)})
        # Pixel counts too, so that rgbdvs.analysis.stats can pool per-class IoU as a ratio of sums.
        row.update({f"{kind}_{c}": int(counts[j]) for kind, counts in (("inter", i_c), ("union", u_c))
                    for j, c in enumerate(CLASSES)})
        rows.append(row)
    per_sample = pd.DataFrame(rows)
    per_class = pd.DataFrame({
        "class": list(CLASSES),
        "iou_pooled": [float(inter[j] / union[j]) if union[j] > 0 else float("nan") for j in range(len(CLASSES))],
        "iou_sample_mean": [float(np.nanmean(per_sample[f"iou_{c}"])) if per_sample[f"iou_{c}"].notna().any()
                            else float("nan") for c in CLASSES],
        "samples_present": [int(per_sample[f"iou_{c}"].notna().sum()) for c in CLASSES],
    })
    summary = summarize(per_sample)
    # TM is linear in the per-sample values, so the identity holds for the means too.
    assert abs(summary["tm"] - total_metric(summary["mae"], summary["iou"])) < 1e-9
    return Evaluation(per_sample=per_sample, per_class=per_class, by_condition=by_condition(per_sample), summary=summary)


# --- speed ----------------------------------------------------------------------------------


@dataclass
class FPSResult:
    fps: float  # 1 / median seconds per 4-view forward pass at batch size 1
    median_s: float
    repeats: int
    warmup: int
    device: str  # CPU model string or GPU name
    threads: int
    synchronized: bool  # CUDA timings wait for the GPU (the authors' predict.py did not)
    precision: str = "fp32"  # rgbdvs.precision: "fp32" or "bf16" autocast

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def cpu_description() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def device_description(device: str | torch.device) -> str:
    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.get_device_name(device)
    return f"{cpu_description()} ({os.cpu_count()} logical CPUs)"


@torch.inference_mode()
def measure_fps(
    model: torch.nn.Module,
    sample: dict[str, Any],
    *,
    device: str | torch.device = "cpu",
    warmup: int = 10,
    repeats: int = 50,
    precision: str = "fp32",
) -> FPSResult:
    """Frames (4-view samples) per second at batch size 1: median of ``repeats`` timed forward
    passes after ``warmup`` untimed ones, eval mode, inference mode."""
    if repeats < 1:
        raise ValueError(f"measure_fps: repeats must be ≥ 1, got {repeats}")
    device = torch.device(device)
    model = model.to(device).eval()
    inputs = cast_inputs(to_device(model_inputs(collate([sample])), device), model_dtype(model))
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    with autocast(device, precision):
        for _ in range(warmup):
            model(inputs)
        sync()
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            model(inputs)
            sync()
            times.append(time.perf_counter() - start)
    median = statistics.median(times)
    return FPSResult(fps=1.0 / median, median_s=median, repeats=repeats, warmup=warmup,
                     device=device_description(device), threads=torch.get_num_threads(),
                     synchronized=device.type == "cuda", precision=precision)

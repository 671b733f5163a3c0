"""fp32 vs bf16 test results of the paired runs of bf16_run_ci_pairs.sh → results/bf16_check/runs.csv and
comparison.csv (and a printout).

    python benchmarks/bf16_compare_ci.py [runs/bf16_check]
"""

from __future__ import annotations

import sys
from pathlib import Path

import pandas as pd

runs = Path(sys.argv[1] if len(sys.argv) > 1 else "runs/bf16_check")
rows = []
for precision in ("fp32", "bf16"):
    for path in sorted((runs / f"out_{precision}" / "ci" / "eval").glob("A_*_seed*_summary.csv")):
        _, model, seed = path.name.removesuffix("_summary.csv").split("_")
        summary = pd.read_csv(path).iloc[0]
        rows.append({"precision": precision, "model": model, "seed": int(seed.removeprefix("seed")),
                     **{m: summary[m] for m in ("tm", "mae", "iou", "n")}})
runs_table = pd.DataFrame(rows)
paired = runs_table.pivot_table(index=["model", "seed"], columns="precision", values="tm").dropna()
paired["bf16_minus_fp32"] = paired["bf16"] - paired["fp32"]
summary = paired.groupby("model").agg(
    seeds=("fp32", "size"), fp32_mean=("fp32", "mean"), fp32_sd=("fp32", "std"), bf16_mean=("bf16", "mean"),
    bf16_sd=("bf16", "std"), mean_difference=("bf16_minus_fp32", "mean"),
    sd_of_difference=("bf16_minus_fp32", "std"))
summary["difference_over_fp32_sd"] = summary["mean_difference"] / summary["fp32_sd"]
out = Path(__file__).resolve().parents[1] / "results" / "bf16_check"
runs_table.sort_values(["model", "seed", "precision"]).to_csv(out / "runs.csv", index=False)
summary.reset_index().to_csv(out / "comparison.csv", index=False)
pd.set_option("display.width", 160)
print(paired.round(4).to_string())
print()
print(summary.round(4).to_string())

"""bf16 against fp32 at the medium scale: test TM of A0 and A1 on set A, 3 training seeds each.

    python benchmarks/bf16_compare_medium.py [results/medium] [results/bf16/medium]

fp32: the committed medium runs (results/medium); bf16: the medium scale's set-A runs trained in bf16
(`snakemake --cores 2 medium --config results=results/bf16 "precision={medium: bf16, default: fp32}"`, set A's
runs; results/bf16/medium). Same data (data seed 0 of the same generator),
same seeds and schedule; only the precision differs. Writes results/bf16_check/medium.csv:
per model, each precision's mean ± seed sd of test TM, and the bf16 − fp32 difference with a 95 % CI
from rgbdvs.analysis.stats' hierarchical bootstrap (training seeds resampled per precision, the 200 test
samples shared), to set against the seed spread.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pandas as pd

from rgbdvs.analysis import stats

fp32_dir = Path(sys.argv[1] if len(sys.argv) > 1 else "results/medium")
bf16_dir = Path(sys.argv[2] if len(sys.argv) > 2 else "results/bf16/medium")


def per_sample(results: Path, precision: str) -> pd.DataFrame:
    table = stats.load_per_sample(results / "eval")
    table = table[(table["set"] == "A") & table["model"].isin(["A0", "A1"])]
    # the committed fp32 tables lack the per-class pixel counts: compare like with like
    table = table.drop(columns=[c for c in table if c.startswith(("inter_", "union_"))])
    return table.assign(model=table["model"] + "-" + precision)


table = pd.concat([per_sample(fp32_dir, "fp32"), per_sample(bf16_dir, "bf16")], ignore_index=True)
rows = []
for model in ("A0", "A1"):
    gap = stats.paired_bootstrap(table, set_name="A", model_a=f"{model}-bf16", model_b=f"{model}-fp32",
                                 conditions=(), claim_a_better=False)
    tm = gap[gap["metric"] == "tm"].iloc[0]
    seeds = table[table["model"].str.startswith(model)].groupby(["model", "run_seed"])["tm"].mean()
    fp32, bf16 = seeds[f"{model}-fp32"], seeds[f"{model}-bf16"]
    rows.append({"model": model, "seeds": len(fp32), "fp32_mean": fp32.mean(), "fp32_seed_sd": fp32.std(),
                 "bf16_mean": bf16.mean(), "bf16_seed_sd": bf16.std(), "bf16_minus_fp32": tm["difference"],
                 "ci_low": tm["ci_low"], "ci_high": tm["ci_high"],
                 "difference_over_fp32_seed_sd": tm["difference"] / fp32.std()})
summary = pd.DataFrame(rows)
summary.to_csv(Path(__file__).resolve().parents[1] / "results" / "bf16_check" / "medium.csv", index=False)
pd.set_option("display.width", 200)
print(summary.round(4).to_string(index=False))

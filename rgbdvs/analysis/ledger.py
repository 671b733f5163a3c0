"""The ledger of a scale's committed runs: one row a run, read from its committed folder.

Each finished run is committed as ``results/<scale>/runs/<tag>/`` (``manifest.json``, ``log.csv``,
``eval/fps.json``). The ledger puts what a reader needs to judge a run's training beside its tag:
epochs, best epoch and its validation TM, what ended the training (the early stop or the epoch cap),
minutes spent in epochs, the machine that evaluated it, the precision and, for bf16, which kernels
computed it. ``python -m rgbdvs.analysis.ledger results/converged`` writes ``results/converged/ledger.csv``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any, Mapping

import pandas as pd

from rgbdvs.runs import RunTag, committed_runs
from rgbdvs.train import STOP_LABELS, stop_reason

COLUMNS = ("run", "set", "model", "seed", "loss", "epochs", "best_epoch", "best_val_tm", "ended_by", "max_epochs",
           "minutes_of_epochs", "s_per_epoch_median", "evaluated_on", "fps", "precision", "bf16_kernels")


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: missing; a committed run folder needs it for the ledger") from None
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not valid JSON ({err})") from None


def ended_by(manifest: Mapping[str, Any]) -> str:
    """"early stop", "epoch cap" or "unfinished", from the manifest's epochs, best epoch and the
    training key's patience and cap (the rule ``train.Schedule`` stopped by)."""
    train = manifest["key"]["train"]
    epochs, best = int(manifest["epochs"]), int(manifest["best_epoch"])
    return STOP_LABELS[stop_reason(epochs, epochs - best, patience=train["early_stop_patience"],
                                 max_epochs=train["max_epochs"])]


def bf16_kernels(manifest: Mapping[str, Any]) -> str:
    """Which kernels computed a bf16 run ("native", "fp32-emulated"), "not recorded" for a bf16 run
    whose manifest lacks that field, and "" for a run in another precision."""
    if manifest["key"]["train"]["precision"] != "bf16":
        return ""
    return (manifest.get("committed_on") or {}).get("bf16_kernels") or "not recorded"


def ledger_row(run_dir: str | Path) -> dict[str, Any]:
    """One committed run folder (``results/<scale>/runs/<tag>``) as a ledger row."""
    run_dir = Path(run_dir)
    manifest = _read_json(run_dir / "manifest.json")
    fps = _read_json(run_dir / "eval" / "fps.json")
    log = pd.read_csv(run_dir / "log.csv")
    if "seconds" not in log or log.empty:
        raise ValueError(f"{run_dir / 'log.csv'}: needs a 'seconds' column and one row an epoch; "
                         f"columns {list(log.columns)}, {len(log)} rows")
    if len(log) != int(manifest["epochs"]):
        raise ValueError(f"{run_dir}: log.csv has {len(log)} epochs, manifest.json says {manifest['epochs']}")
    train, tag = manifest["key"]["train"], RunTag.parse(manifest["tag"])  # the tag names the arm: A1-classmean
    return {"run": str(tag), "set": tag.set, "model": tag.model, "seed": tag.seed, "loss": train["loss"],
            "epochs": int(manifest["epochs"]), "best_epoch": int(manifest["best_epoch"]),
            "best_val_tm": round(float(manifest["best_val_tm"]), 4), "ended_by": ended_by(manifest),
            "max_epochs": int(train["max_epochs"]),
            "minutes_of_epochs": round(float(log["seconds"].sum()) / 60, 1),
            "s_per_epoch_median": round(float(log["seconds"].median()), 1),
            "evaluated_on": fps["device"], "fps": round(float(fps["fps"]), 1),
            "precision": train["precision"], "bf16_kernels": bf16_kernels(manifest)}


def run_ledger(runs_dir: str | Path) -> pd.DataFrame:
    """The ledger of every committed run under ``runs_dir`` (``results/<scale>/runs``), in tag order."""
    tags = committed_runs(runs_dir)
    if not tags:
        raise FileNotFoundError(f"{runs_dir}: no committed run (no <tag>/manifest.json)")
    return pd.DataFrame([ledger_row(Path(runs_dir) / str(tag)) for tag in tags], columns=list(COLUMNS))


def write_ledger(scale_dir: str | Path) -> Path:
    """Write ``<scale_dir>/ledger.csv`` from ``<scale_dir>/runs``; returns its path."""
    path = Path(scale_dir) / "ledger.csv"
    run_ledger(Path(scale_dir) / "runs").to_csv(path, index=False, lineterminator="\n")
    return path


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m rgbdvs.analysis.ledger", description=__doc__.split("\n")[0])
    parser.add_argument("scale_dirs", nargs="+", help="results/<scale> folders with committed runs/")
    for scale_dir in parser.parse_args(argv).scale_dirs:
        print(write_ledger(scale_dir))


if __name__ == "__main__":
    main()

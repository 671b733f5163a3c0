"""rgbdvs.analysis.ledger: one row a committed run, read from its manifest, log and FPS record."""

import json
from pathlib import Path

import pandas as pd
import pytest

from rgbdvs.analysis.ledger import COLUMNS, run_ledger, write_ledger

ROOT = Path(__file__).resolve().parents[1]


def _run(runs_dir: Path, tag: str, *, model: str, seconds: list[float], best_epoch: int, max_epochs: int,
         precision: str = "bf16", committed_on: dict | None = None, patience: int = 35) -> None:
    """A committed run folder with just the fields the ledger reads."""
    folder = runs_dir / tag
    (folder / "eval").mkdir(parents=True)
    pd.DataFrame({"epoch": range(1, len(seconds) + 1), "seconds": seconds}).to_csv(folder / "log.csv", index=False)
    (folder / "eval" / "fps.json").write_text(json.dumps({"fps": 41.26, "device": "CPU X"}))
    manifest = {"tag": tag, "epochs": len(seconds), "best_epoch": best_epoch, "best_val_tm": 0.123456,
                "key": {"train": {"model": model, "seed": int(tag[-1]), "loss": "paper", "precision": precision,
                                  "early_stop_patience": patience, "max_epochs": max_epochs}}}
    if committed_on is not None:
        manifest["committed_on"] = committed_on
    (folder / "manifest.json").write_text(json.dumps(manifest))


def test_ledger_reads_each_run_and_says_what_ended_it(tmp_path):
    runs = tmp_path / "runs"
    # 4 epochs, best at 1, patience 3: the early stop; 5 epochs at a cap of 5, best at 4: the cap
    _run(runs, "A_A1_seed0", model="A1", seconds=[30, 60, 90, 120], best_epoch=1, max_epochs=10, patience=3)
    _run(runs, "B_A0-classmean_seed1", model="A0", seconds=[6] * 5, best_epoch=4, max_epochs=5, precision="fp32",
         committed_on={"device": "CPU X", "precision": "fp32", "bf16_kernels": None})
    _run(runs, "A_A0_seed2", model="A0", seconds=[10, 20], best_epoch=2, max_epochs=10,
         committed_on={"bf16_kernels": "fp32-emulated"})
    ledger = run_ledger(runs).set_index("run")
    assert list(ledger.reset_index().columns) == list(COLUMNS)
    assert list(ledger.index) == ["A_A0_seed2", "A_A1_seed0", "B_A0-classmean_seed1"]  # tag order
    a1 = ledger.loc["A_A1_seed0"]
    assert (a1.ended_by, a1.minutes_of_epochs, a1.s_per_epoch_median) == ("early stop", 5.0, 75.0)
    assert (a1.best_val_tm, a1.fps, a1.evaluated_on, a1.bf16_kernels) == (0.1235, 41.3, "CPU X", "not recorded")
    arm = ledger.loc["B_A0-classmean_seed1"]
    assert (arm.model, arm.set, arm.seed, arm.ended_by, arm.bf16_kernels) == ("A0-classmean", "B", 1, "epoch cap", "")
    assert ledger.loc["A_A0_seed2", "ended_by"] == "unfinished"  # neither rule met: not a finished training
    assert ledger.loc["A_A0_seed2", "bf16_kernels"] == "fp32-emulated"


def test_ledger_names_the_file_that_disagrees(tmp_path):
    runs = tmp_path / "runs"
    _run(runs, "A_A1_seed0", model="A1", seconds=[1, 2, 3], best_epoch=1, max_epochs=10)
    manifest = runs / "A_A1_seed0" / "manifest.json"
    manifest.write_text(manifest.read_text().replace('"epochs": 3', '"epochs": 4'))
    with pytest.raises(ValueError, match="log.csv has 3 epochs, manifest.json says 4"):
        run_ledger(runs)
    (runs / "A_A1_seed0" / "eval" / "fps.json").unlink()
    with pytest.raises(FileNotFoundError, match="fps.json"):
        run_ledger(runs)
    with pytest.raises(FileNotFoundError, match="no committed run"):
        run_ledger(tmp_path / "empty")


@pytest.mark.parametrize("scale", ["converged", "converged_night3", "converged_night10"])
def test_committed_ledger_is_the_one_its_runs_give(scale, tmp_path):
    # results/<scale>/ledger.csv is written by write_ledger from the committed runs: rewrite and compare
    committed = ROOT / "results" / scale
    fresh = tmp_path / scale
    fresh.mkdir()
    (fresh / "runs").symlink_to(committed / "runs")
    assert write_ledger(fresh).read_text() == (committed / "ledger.csv").read_text(), \
        f"results/{scale}/ledger.csv is stale: python -m rgbdvs.analysis.ledger results/{scale}"

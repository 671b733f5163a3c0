"""rgbdvs.partial: an unfinished run saved under results/ on one machine finishes on a fresh one.

Stand-ins of test_faults (a fake data module, a 1×1-conv A0); three epochs, so that a run can be
cut after its first. "A fresh machine" is a new folder that receives only ``results/``, as a
fresh clone receives what was committed.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import torch
from test_faults import MINI, install_stand_ins

import rgbdvs.train
from rgbdvs import partial, reproduce
from rgbdvs.checkpoint import load_checkpoint
from rgbdvs.runs import RunTag

THREE = dataclasses.replace(MINI, name="mini3", max_epochs=3)
TAG = RunTag("A", "A0", 0)
ROOT = Path(__file__).resolve().parents[1]


class Interrupted(Exception):
    pass


@pytest.fixture
def epochs(monkeypatch):
    """The epochs run, one entry each; ``cut`` (a list, set by a test) ends training after that many."""
    count, cut = [], []
    real = rgbdvs.train._train_epoch

    def counting(*args, **kwargs):
        if cut and len(count) == cut[0]:
            raise Interrupted(f"killed after {cut[0]} epochs")
        count.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(rgbdvs.train, "_train_epoch", counting)
    return count, cut


@pytest.fixture(autouse=True)
def stand_ins(monkeypatch):
    return install_stand_ins(monkeypatch.setitem)


def _run(root: Path, **kwargs):
    return reproduce.run(THREE, out=root / "results", runs=root / "runs", device="cpu", progress=False,
                         verbose=True, command=["test"], models=("A0",), sets=("A",), stages=["evaluate"], **kwargs)


def _save(root: Path, **kwargs) -> list[Path]:
    return partial.save(THREE, device="cpu", runs=root / "runs", out=root / "results", **kwargs)


def _train_dir(root: Path) -> Path:
    (folder,) = (root / "runs" / "mini3" / "train" / "A" / "A0").iterdir()
    return folder


def _fresh_machine(source: Path, dest: Path) -> Path:
    shutil.copytree(source / "results", dest / "results")
    return dest


def _cut_after_one(root: Path, epochs) -> None:
    count, cut = epochs
    cut[:] = [1]
    with pytest.raises(Interrupted):
        _run(root)
    cut.clear()
    count.clear()


def _log(folder: Path) -> pd.DataFrame:
    return pd.read_csv(folder / "log.csv").drop(columns="seconds")


def test_a_saved_run_finishes_on_a_fresh_machine_as_it_would_have_uninterrupted(tmp_path, epochs):
    count, _ = epochs
    _run(tmp_path / "whole")
    assert len(count) == 3
    count.clear()

    _cut_after_one(tmp_path / "one", epochs)
    (saved,) = _save(tmp_path / "one")
    record = json.loads((saved / "partial.json").read_text())
    assert saved == tmp_path / "one" / "results" / "mini3" / "partial" / str(TAG)
    assert record["epochs"] == 1 and record["best_epoch"] == 1 and [s["epochs"] for s in record["segments"]] == [[1, 1]]
    assert len(pd.read_csv(saved / "log.csv")) == 1

    two = _fresh_machine(tmp_path / "one", tmp_path / "two")
    _run(two)
    assert len(count) == 2  # epochs 2 and 3 only
    pd.testing.assert_frame_equal(_log(_train_dir(two)), _log(_train_dir(tmp_path / "whole")))
    ours, theirs = (load_checkpoint(_train_dir(r) / "best.pt")["model"] for r in (two, tmp_path / "whole"))
    assert all(torch.equal(ours[k], theirs[k]) for k in theirs)
    manifest = json.loads((two / "results" / "mini3" / "runs" / str(TAG) / "manifest.json").read_text())
    assert [s["epochs"] for s in manifest["segments"]] == [[1, 1], [2, 3]] and manifest["epochs"] == 3
    assert not (two / "results" / "mini3" / "partial" / str(TAG)).exists()  # landed: the partial state is gone


def test_a_run_saved_twice_keeps_every_segment(tmp_path, epochs):
    _cut_after_one(tmp_path / "one", epochs)
    _save(tmp_path / "one")
    two = _fresh_machine(tmp_path / "one", tmp_path / "two")
    epochs[1][:] = [1]  # one more epoch there, then cut again
    with pytest.raises(Interrupted):
        _run(two)
    epochs[1].clear()
    (saved,) = _save(two)
    record = json.loads((saved / "partial.json").read_text())
    assert record["epochs"] == 2 and [s["epochs"] for s in record["segments"]] == [[1, 1], [2, 2]]


def test_nothing_to_save_where_no_run_is_unfinished(tmp_path, epochs):
    assert _save(tmp_path) == []  # no runs/ at all
    _run(tmp_path)
    assert _save(tmp_path) == []  # finished and committed
    assert not (tmp_path / "results" / "mini3" / "partial").exists()


@pytest.mark.parametrize("damage, message", [
    (lambda folder: (folder / "partial.json").write_text(
        json.dumps({**json.loads((folder / "partial.json").read_text()), "key_hash": "0" * 16})),
     "was saved under another configuration or data"),
    (lambda folder: (folder / "last.pt").write_bytes((folder / "last.pt").read_bytes()[:-10]),
     "does not match"),
])
def test_a_partial_state_of_another_key_or_damaged_is_not_adopted(tmp_path, epochs, capsys, damage, message):
    _cut_after_one(tmp_path / "one", epochs)
    (saved,) = _save(tmp_path / "one")
    two = _fresh_machine(tmp_path / "one", tmp_path / "two")
    damage(two / "results" / "mini3" / "partial" / str(TAG))
    capsys.readouterr()
    _run(two)
    assert len(epochs[0]) == 3  # from scratch
    out = capsys.readouterr().out
    assert message in out and f"training {TAG} from scratch" in out


def test_a_run_with_its_own_last_pt_ignores_the_partial_state(tmp_path, epochs, capsys):
    _cut_after_one(tmp_path, epochs)
    _save(tmp_path)
    capsys.readouterr()
    _run(tmp_path)
    assert len(epochs[0]) == 2 and "resuming from the partial run" not in capsys.readouterr().out


def test_force_train_discards_the_partial_state(tmp_path, epochs):
    _cut_after_one(tmp_path, epochs)
    (saved,) = _save(tmp_path)
    _run(tmp_path, force=["train"])
    assert len(epochs[0]) == 3 and not saved.exists()


def test_the_cli_says_when_there_is_nothing_to_save(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "rgbdvs", "save-partial", "--scale", "ci", "--runs",
                           str(tmp_path / "runs"), "--out", str(tmp_path / "results")],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert "no unfinished run of scale ci (fp32)" in proc.stdout

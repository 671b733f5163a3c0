"""rgbdvs.partial: an unfinished run saved under results/ on one machine finishes on a fresh one.

The run trains through ``python -m rgbdvs train`` (in this process) as the workflow's train rule
calls it: its folder named by its key (``partial.run_folder``), ``--partial`` at its saved state.
A generated set of 4 + 2 + 2 samples of 16 px, a 1×1-conv stand-in under A0's name, three epochs,
so that a run can be cut after its first. "A fresh machine" is a new folder that receives only
``results/``, as a fresh clone receives what was committed.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import torch
from standins import TinyNet

import rgbdvs.train
from rgbdvs import partial
from rgbdvs.checkpoint import load_checkpoint
from rgbdvs.cli import commit as commit_verb
from rgbdvs.cli import data as data_verb
from rgbdvs.cli import evaluate as evaluate_verb
from rgbdvs.cli import train as train_verb
from rgbdvs.models import MODEL_REGISTRY
from rgbdvs.runs import RunTag
from rgbdvs.scales import SCALES, Scale

THREE = Scale(name="mini3", image_size=16, sizes={"train": 4, "val": 2, "test": 2}, max_epochs=3, seeds=(0,),
              wnet_width=0.1, wnet_max_epochs=1, batch_size=2, fps_warmup=1, fps_repeats=1)
TAG = RunTag("A", "A0", 0)
ROOT = Path(__file__).resolve().parents[1]


class Interrupted(Exception):
    pass


def install_stand_ins(setitem) -> None:
    """The tiny scale among the named ones, and the 1×1-conv stand-in under A0's name."""
    setitem(SCALES, THREE.name, THREE)
    setitem(MODEL_REGISTRY, "A0", lambda: TinyNet(use_dvs=False))


@pytest.fixture(scope="module")
def data_set(tmp_path_factory) -> Path:
    """Set A of the tiny scale, generated once (each machine would generate the same samples)."""
    root = tmp_path_factory.mktemp("data") / "A"
    data_verb.write_set(THREE, "A", root)
    return root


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
    install_stand_ins(monkeypatch.setitem)


def _verb(module, argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    return module.run(module.add_parser(parser.add_subparsers()).parse_args(argv))


def _results(root: Path) -> Path:
    return root / "results" / THREE.name


def _train_dir(root: Path) -> Path:
    return partial.run_folder(root / "runs", THREE, TAG, "fp32")


def _train(root: Path, data: Path) -> None:
    """The workflow's train job for TAG on machine ``root``."""
    _verb(train_verb, ["--scale", THREE.name, "--model", TAG.model, "--set", TAG.set, "--seed", str(TAG.seed),
                       "--device", "cpu", "--data", str(data), "--out", str(_train_dir(root)),
                       "--partial", str(partial.saved_dir(_results(root), TAG)), "--quiet"])


def _commit(root: Path, data: Path) -> dict:
    """Its evaluate and commit jobs; returns the committed manifest."""
    eval_dir = root / "runs" / THREE.name / "eval" / str(TAG)
    _verb(evaluate_verb, ["--scale", THREE.name, "--run", str(TAG), "--checkpoint", str(_train_dir(root) / "best.pt"),
                          "--data", str(data), "--out", str(eval_dir), "--device", "cpu", "--quiet"])
    _verb(commit_verb, ["--scale", THREE.name, "--run", str(TAG), "--train-dir", str(_train_dir(root)),
                        "--eval-dir", str(eval_dir), "--results", str(_results(root)), "--device", "cpu"])
    return json.loads((_results(root) / "runs" / str(TAG) / "manifest.json").read_text())


def _save(root: Path) -> list[Path]:
    return partial.save(THREE, precision="fp32", device="cpu", runs=root / "runs", out=root / "results")


def _fresh_machine(source: Path, dest: Path) -> Path:
    shutil.copytree(source / "results", dest / "results")
    return dest


def _cut_after_one(root: Path, data: Path, epochs) -> None:
    count, cut = epochs
    cut[:] = [1]
    with pytest.raises(Interrupted):
        _train(root, data)
    cut.clear()
    count.clear()


def _log(folder: Path) -> pd.DataFrame:
    return pd.read_csv(folder / "log.csv").drop(columns="seconds")


def test_a_saved_run_finishes_on_a_fresh_machine_as_it_would_have_uninterrupted(tmp_path, data_set, epochs):
    count, _ = epochs
    _train(tmp_path / "whole", data_set)
    assert len(count) == 3
    count.clear()

    _cut_after_one(tmp_path / "one", data_set, epochs)
    (saved,) = _save(tmp_path / "one")
    record = json.loads((saved / "partial.json").read_text())
    assert saved == tmp_path / "one" / "results" / "mini3" / "partial" / str(TAG)
    assert record["epochs"] == 1 and record["best_epoch"] == 1 and [s["epochs"] for s in record["segments"]] == [[1, 1]]
    assert len(pd.read_csv(saved / "log.csv")) == 1

    two = _fresh_machine(tmp_path / "one", tmp_path / "two")
    _train(two, data_set)
    assert len(count) == 2  # epochs 2 and 3 only
    pd.testing.assert_frame_equal(_log(_train_dir(two)), _log(_train_dir(tmp_path / "whole")))
    ours, theirs = (load_checkpoint(_train_dir(r) / "best.pt")["model"] for r in (two, tmp_path / "whole"))
    assert all(torch.equal(ours[k], theirs[k]) for k in theirs)
    manifest = _commit(two, data_set)
    assert [s["epochs"] for s in manifest["segments"]] == [[1, 1], [2, 3]] and manifest["epochs"] == 3
    assert not (two / "results" / "mini3" / "partial" / str(TAG)).exists()  # landed: the partial state is gone


def test_a_run_saved_twice_keeps_every_segment(tmp_path, data_set, epochs):
    _cut_after_one(tmp_path / "one", data_set, epochs)
    _save(tmp_path / "one")
    two = _fresh_machine(tmp_path / "one", tmp_path / "two")
    epochs[1][:] = [1]  # one more epoch there, then cut again
    with pytest.raises(Interrupted):
        _train(two, data_set)
    epochs[1].clear()
    (saved,) = _save(two)
    record = json.loads((saved / "partial.json").read_text())
    assert record["epochs"] == 2 and [s["epochs"] for s in record["segments"]] == [[1, 1], [2, 2]]


def test_nothing_to_save_where_no_run_is_unfinished(tmp_path, data_set, epochs):
    assert _save(tmp_path) == []  # no runs/ at all
    _train(tmp_path, data_set)
    assert _save(tmp_path) == []  # finished (finished.json)
    (_train_dir(tmp_path) / "finished.json").unlink()
    _commit(tmp_path, data_set)
    assert _save(tmp_path) == []  # committed
    assert not (_results(tmp_path) / "partial").exists()


def test_a_run_of_other_settings_is_not_saved_as_this_one(tmp_path, data_set, epochs):
    _cut_after_one(tmp_path, data_set, epochs)
    other = _train_dir(tmp_path).with_name(f"seed{TAG.seed}-{'0' * 8}")  # its folder under another key
    _train_dir(tmp_path).rename(other)
    assert _save(tmp_path) == []


@pytest.mark.parametrize("damage, message", [
    (lambda folder: (folder / "partial.json").write_text(
        json.dumps({**json.loads((folder / "partial.json").read_text()), "key_hash": "0" * 16})),
     "was saved under another configuration"),
    (lambda folder: (folder / "last.pt").write_bytes((folder / "last.pt").read_bytes()[:-10]),
     "does not match"),
])
def test_a_partial_state_of_another_key_or_damaged_is_not_adopted(tmp_path, data_set, epochs, capsys, damage, message):
    _cut_after_one(tmp_path / "one", data_set, epochs)
    _save(tmp_path / "one")
    two = _fresh_machine(tmp_path / "one", tmp_path / "two")
    damage(two / "results" / "mini3" / "partial" / str(TAG))
    capsys.readouterr()
    _train(two, data_set)
    assert len(epochs[0]) == 3  # from scratch
    out = capsys.readouterr().out
    assert message in out and "training from scratch" in out


def test_a_state_is_not_adopted_into_a_run_on_another_set(tmp_path, data_set, epochs, capsys):
    _cut_after_one(tmp_path / "one", data_set, epochs)
    _save(tmp_path / "one")
    two = _fresh_machine(tmp_path / "one", tmp_path / "two")
    given = shutil.copytree(data_set, tmp_path / "given" / "A")
    (given / "reproduce_key.json").unlink()  # a set in the authors' layout, not one the scale generated
    capsys.readouterr()
    _train(two, given)
    assert len(epochs[0]) == 3 and f"{given} is not set A as scale mini3 generates it" in capsys.readouterr().out


def test_a_run_with_its_own_last_pt_ignores_the_partial_state(tmp_path, data_set, epochs, capsys):
    _cut_after_one(tmp_path, data_set, epochs)
    _save(tmp_path)
    capsys.readouterr()
    _train(tmp_path, data_set)
    assert len(epochs[0]) == 2 and "resuming from the partial run" not in capsys.readouterr().out


def test_the_cli_says_when_there_is_nothing_to_save(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "rgbdvs", "save-partial", "--scale", "ci", "--runs",
                           str(tmp_path / "runs"), "--out", str(tmp_path / "results")],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert "no unfinished run of scale ci (fp32)" in proc.stdout

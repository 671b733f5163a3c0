"""rgbdvs.partial: an unfinished run saved under results/ on one machine finishes on a fresh one.

The run trains through ``python -m rgbdvs train`` (in this process) as the workflow's train rule
calls it: its folder named by its key (``partial.run_folder``), ``--partial`` at its saved state.
A generated set of 4 + 2 + 2 samples of 16 px, a 1×1-conv stand-in under A0's name, three epochs,
so that a run can be cut after its first. "A fresh machine" is a new folder (``pipeline.Machine``)
that receives only ``results/``, as a fresh clone receives what was committed, and the same set.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import torch
from pipeline import Machine
from standins import install_models, install_scales

import rgbdvs.train
from rgbdvs import partial
from rgbdvs.checkpoint import load_checkpoint
from rgbdvs.cli import data as data_verb
from rgbdvs.runs import RunTag
from rgbdvs.scales import SET_MARKER, Scale

THREE = Scale(name="mini3", image_size=16, sizes={"train": 4, "val": 2, "test": 2}, max_epochs=3, seeds=(0,),
              wnet_width=0.1, wnet_max_epochs=1, batch_size=2, fps_warmup=1, fps_repeats=1)
TAG = RunTag("A", "A0", 0)
ROOT = Path(__file__).resolve().parents[1]


class Interrupted(Exception):
    pass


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
def three_stand_ins(monkeypatch):
    """The tiny scale among the named ones, and the 1×1-conv stand-ins under the models' names."""
    install_models(monkeypatch)
    install_scales(monkeypatch, THREE)


def machine(root: Path, data: Path, *, results_of: Machine | None = None) -> Machine:
    """Machine ``root`` with set A as ``data`` where its jobs read it, and the ``results/`` that
    ``results_of`` committed (as a fresh clone receives them), if given."""
    new = Machine(root, THREE)
    shutil.copytree(data, new.data("A"))
    if results_of is not None:
        shutil.copytree(results_of.results, new.results)
    return new


def _commit(m: Machine) -> dict:
    """Its evaluate and commit jobs; returns the committed manifest."""
    m.evaluate(TAG)
    return json.loads((m.commit(TAG) / "manifest.json").read_text())


def _save(m: Machine) -> list[Path]:
    return partial.save(THREE, precision="fp32", device="cpu", runs=m.root / "runs", out=m.root / "results")


def _cut_after_one(m: Machine, epochs) -> None:
    count, cut = epochs
    cut[:] = [1]
    with pytest.raises(Interrupted):
        m.train(TAG)
    cut.clear()
    count.clear()


def _log(folder: Path) -> pd.DataFrame:
    return pd.read_csv(folder / "log.csv").drop(columns="seconds")


def test_a_saved_run_finishes_on_a_fresh_machine_as_it_would_have_uninterrupted(tmp_path, data_set, epochs):
    count, _ = epochs
    whole = machine(tmp_path / "whole", data_set)
    whole.train(TAG)
    assert len(count) == 3
    count.clear()

    one = machine(tmp_path / "one", data_set)
    _cut_after_one(one, epochs)
    (saved,) = _save(one)
    record = json.loads((saved / "partial.json").read_text())
    assert saved == tmp_path / "one" / "results" / "mini3" / "partial" / str(TAG)
    assert record["epochs"] == 1 and record["best_epoch"] == 1 and [s["epochs"] for s in record["segments"]] == [[1, 1]]
    assert len(pd.read_csv(saved / "log.csv")) == 1

    two = machine(tmp_path / "two", data_set, results_of=one)
    two.train(TAG)
    assert len(count) == 2  # epochs 2 and 3 only
    pd.testing.assert_frame_equal(_log(two.train_dir(TAG)), _log(whole.train_dir(TAG)))
    ours, theirs = (load_checkpoint(m.train_dir(TAG) / "best.pt")["model"] for m in (two, whole))
    assert all(torch.equal(ours[k], theirs[k]) for k in theirs)
    manifest = _commit(two)
    assert [s["epochs"] for s in manifest["segments"]] == [[1, 1], [2, 3]] and manifest["epochs"] == 3
    assert not partial.saved_dir(two.results, TAG).exists()  # landed: the partial state is gone


def test_a_run_saved_twice_keeps_every_segment(tmp_path, data_set, epochs):
    one = machine(tmp_path / "one", data_set)
    _cut_after_one(one, epochs)
    _save(one)
    two = machine(tmp_path / "two", data_set, results_of=one)
    epochs[1][:] = [1]  # one more epoch there, then cut again
    with pytest.raises(Interrupted):
        two.train(TAG)
    epochs[1].clear()
    (saved,) = _save(two)
    record = json.loads((saved / "partial.json").read_text())
    assert record["epochs"] == 2 and [s["epochs"] for s in record["segments"]] == [[1, 1], [2, 2]]


def test_nothing_to_save_where_no_run_is_unfinished(tmp_path, data_set, epochs):
    m = machine(tmp_path, data_set)
    assert _save(m) == []  # no runs/ at all
    m.train(TAG)
    assert _save(m) == []  # finished (finished.json)
    (m.train_dir(TAG) / "finished.json").unlink()
    _commit(m)
    assert _save(m) == []  # committed
    assert not (m.results / "partial").exists()


def test_a_run_of_other_settings_is_not_saved_as_this_one(tmp_path, data_set, epochs):
    m = machine(tmp_path, data_set)
    _cut_after_one(m, epochs)
    other = m.train_dir(TAG).with_name(f"seed{TAG.seed}-{'0' * 8}")  # its folder under another key
    m.train_dir(TAG).rename(other)
    assert _save(m) == []


@pytest.mark.parametrize("damage, message", [
    (lambda folder: (folder / "partial.json").write_text(
        json.dumps({**json.loads((folder / "partial.json").read_text()), "key_hash": "0" * 16})),
     "was saved under another configuration"),
    (lambda folder: (folder / "last.pt").write_bytes((folder / "last.pt").read_bytes()[:-10]),
     "does not match"),
])
def test_a_partial_state_of_another_key_or_damaged_is_not_adopted(tmp_path, data_set, epochs, capsys, damage, message):
    one = machine(tmp_path / "one", data_set)
    _cut_after_one(one, epochs)
    _save(one)
    two = machine(tmp_path / "two", data_set, results_of=one)
    damage(partial.saved_dir(two.results, TAG))
    capsys.readouterr()
    two.train(TAG)
    assert len(epochs[0]) == 3  # from scratch
    out = capsys.readouterr().out
    assert message in out and "training from scratch" in out


def test_a_state_is_not_adopted_into_a_run_on_another_set(tmp_path, data_set, epochs, capsys):
    one = machine(tmp_path / "one", data_set)
    _cut_after_one(one, epochs)
    _save(one)
    given = shutil.copytree(data_set, tmp_path / "given" / "A")
    (given / SET_MARKER).unlink()  # a set in the authors' layout, not one the scale generated
    two = machine(tmp_path / "two", given, results_of=one)
    capsys.readouterr()
    two.train(TAG)
    out = capsys.readouterr().out
    assert len(epochs[0]) == 3 and f"{two.data('A')} is not set A as scale mini3 generates it" in out


def test_a_run_with_its_own_last_pt_ignores_the_partial_state(tmp_path, data_set, epochs, capsys):
    m = machine(tmp_path, data_set)
    _cut_after_one(m, epochs)
    _save(m)
    capsys.readouterr()
    m.train(TAG)
    assert len(epochs[0]) == 2 and "resuming from the partial run" not in capsys.readouterr().out


def test_the_cli_says_when_there_is_nothing_to_save(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "rgbdvs", "save-partial", "--scale", "ci", "--runs",
                           str(tmp_path / "runs"), "--out", str(tmp_path / "results")],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert "no unfinished run of scale ci (fp32)" in proc.stdout

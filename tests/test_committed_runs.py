"""Committed runs as the workflow reads them (``committed.check``): a run counts as done only under
the key it was committed with, each refusal naming the key field or the file that does not match; a
committed run folder without a readable manifest is an error naming it; and ``predict`` warns when
a committed checkpoint is not the file its manifest records.

The committed runs are those of set A's A0 and A1 of the TINY scale, made once by the workflow's
jobs (``pipeline.Machine``); a test that damages one works on a copy.
"""

from __future__ import annotations

import re
import shutil
from dataclasses import replace

import pytest
from pipeline import Machine
from standins import TINY, install_models, install_scales

from rgbdvs import committed
from rgbdvs.__main__ import main
from rgbdvs.checkpoint import load_checkpoint, save_compact
from rgbdvs.cli.train import FINISHED
from rgbdvs.runs import RunTag

TAG = RunTag("A", "A1", 0)


@pytest.fixture(scope="module")
def made(tmp_path_factory) -> Machine:
    """A machine that made and committed set A's A0 and A1 of seed 0 (runs/ and results/)."""
    machine = Machine(tmp_path_factory.mktemp("machine"), TINY)
    with pytest.MonkeyPatch.context() as patch:
        install_models(patch)
        install_scales(patch)
        machine.write_data("A")
        for tag in (RunTag("A", "A0", 0), TAG):
            machine.train(tag)
            machine.evaluate(tag)
            machine.commit(tag)
    return machine


@pytest.fixture
def machine(made, tmp_path, tiny_models) -> Machine:
    """A copy of ``made``'s folders, to damage."""
    shutil.copytree(made.root, tmp_path, dirs_exist_ok=True)
    return Machine(tmp_path, TINY)


def _folder(machine: Machine):
    return machine.results / "runs" / str(TAG)


@pytest.mark.parametrize("scale, precision, field", [
    (TINY, "bf16", "train.precision: committed 'fp32', here 'bf16'"),
    (replace(TINY, max_epochs=3), "fp32", "train.max_epochs: committed 2, here 3"),
    (replace(TINY, data_seed=1), "fp32", "data.seed: committed 0, here 1"),
], ids=["precision", "epochs", "data"])
def test_a_run_committed_under_another_setting_is_not_done_and_the_field_is_named(made, scale, precision, field):
    folder = _folder(made)
    manifest, why = committed.check(folder, committed.run_key(TINY, TAG, "fp32"))
    assert (manifest["tag"], why) == (str(TAG), None)
    assert committed.check(folder, committed.run_key(scale, TAG, precision)) == (
        None, f"{folder} is of another configuration: {field}")


@pytest.mark.parametrize("name, damage", [
    ("log.csv", lambda f: f.write_text(f.read_text().replace("0.", "1.", 1))),  # one edited number
    ("eval/summary.csv", lambda f: f.unlink()),
    (committed.COMPACT_NAME, lambda f: f.write_bytes(f.read_bytes()[:-10])),
], ids=["edited", "deleted", "truncated"])
def test_a_committed_file_that_does_not_match_its_manifest_is_named(machine, name, damage):
    folder = _folder(machine)
    damage(folder / name)
    assert committed.check(folder, committed.run_key(TINY, TAG, "fp32")) == (
        None, f"{folder / name} is missing or does not match {folder / committed.MANIFEST}")


@pytest.mark.parametrize("damage, problem", [
    (lambda f: f.unlink(), "has no manifest.json"),
    (lambda f: f.write_text(f.read_text()[:40]), "manifest.json is unreadable"),
], ids=["deleted", "truncated"])
def test_a_committed_run_folder_without_a_readable_manifest_is_named(machine, capsys, damage, problem):
    folder = _folder(machine)
    damage(folder / committed.MANIFEST)
    with pytest.raises(committed.CommittedRunError, match=f"committed run folder {re.escape(str(folder))}.*{problem}"):
        committed.check(folder, committed.run_key(TINY, TAG, "fp32"))
    # save-partial checks the committed folder of each unfinished run it would save: it stops there
    (machine.train_dir(TAG) / FINISHED).unlink()
    argv = ["save-partial", "--scale", TINY.name, "--runs", str(machine.root / "runs"),
            "--out", str(machine.root / "results")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"python -m rgbdvs save-partial: committed run folder {folder}") and problem in err
    assert not (machine.results / "partial").exists()


def test_predict_warns_when_a_committed_checkpoint_is_not_the_file_its_manifest_records(machine, capsys):
    compact = _folder(machine) / committed.COMPACT_NAME
    argv = ["predict", "--checkpoint", str(compact), "--data", str(machine.data("A")), "--out",
            str(machine.root / "predictions"), "--quiet"]
    assert main(argv) == 0 and "warning" not in capsys.readouterr().err  # the committed file
    save_compact(load_checkpoint(machine.train_dir(TAG) / "best.pt"), compact, metadata={"tag": "saved again"})
    assert main(argv) == 0
    assert f"warning: {compact} is not the file its run committed" in capsys.readouterr().err

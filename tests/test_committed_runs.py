"""Committed runs as the pipeline reads them: ``--committed-only`` trains nothing and generates no
data (it refuses, naming the run and the key field or file that does not match), a committed run
folder without a readable manifest is an error naming it, and ``predict`` warns when a committed
checkpoint is not the file its manifest records.
"""

from __future__ import annotations

import json
import shutil

import pytest
import torch
from test_reproduce import _run, stand_ins  # noqa: F401 (fixture)

from rgbdvs import reproduce
from rgbdvs.__main__ import main


@pytest.fixture
def clone(tmp_path, stand_ins):  # noqa: F811
    """A fresh clone holding set A's committed A0 and A1 of seed 0 (results/ only)."""
    _run(tmp_path, models=("A0", "A1"), sets=("A",), stages=("table1",))
    shutil.rmtree(tmp_path / "runs")
    stand_ins.clear()
    return tmp_path


def _nothing_ran(root, stand_ins) -> bool:  # noqa: F811
    return stand_ins == [] and not (root / "runs" / "tiny" / "train").exists()


def test_committed_only_refuses_a_run_committed_under_another_setting_naming_the_field(clone, stand_ins):  # noqa: F811
    with pytest.raises(reproduce.PlanError, match=r"A_A0_seed0: .*A_A0_seed0 is of another configuration: "
                                                  r"train\.precision: committed 'fp32', here 'bf16'") as caught:
        _run(clone, committed_only=True, stages=("table1",), precision="bf16")
    assert "A_A1_seed0" in str(caught.value) and _nothing_ran(clone, stand_ins)


def test_committed_only_refuses_a_run_whose_file_does_not_match_naming_it(clone, stand_ins):  # noqa: F811
    log = clone / "results" / "tiny" / "runs" / "A_A1_seed0" / "log.csv"
    log.write_text(log.read_text().replace("0.", "1.", 1))  # one edited number
    with pytest.raises(reproduce.PlanError, match=f"A_A1_seed0: {log} is missing or does not match"):
        _run(clone, committed_only=True, stages=("table1",))
    assert _nothing_ran(clone, stand_ins)


def test_committed_only_generates_no_data_for_a_stage_that_would_read_it(clone, stand_ins):  # noqa: F811
    with pytest.raises(reproduce.PlanError, match="generates no data, but set A would be read by ablation"):
        _run(clone, committed_only=True, stages=("ablation",))
    assert _nothing_ran(clone, stand_ins)
    result = _run(clone, committed_only=True, stages=("table1",))  # what reads only runs goes on
    assert {r.source for r in result.stages if r.name.startswith(("train/", "evaluate/"))} == {"committed"}
    assert _nothing_ran(clone, stand_ins)


@pytest.mark.parametrize("damage", ["delete", "truncate"])
@pytest.mark.parametrize("committed_only", [True, False])
def test_a_committed_run_folder_without_a_readable_manifest_is_named(clone, stand_ins, damage, committed_only):  # noqa: F811
    folder = clone / "results" / "tiny" / "runs" / "A_A1_seed0"
    manifest = folder / "manifest.json"
    manifest.unlink() if damage == "delete" else manifest.write_text(manifest.read_text()[:40])
    table = (clone / "results" / "tiny" / "table1.csv").read_bytes()
    with pytest.raises(reproduce.CommittedRunError, match=f"committed run folder {folder}"):
        _run(clone, committed_only=committed_only, models=("A0", "A1"), sets=("A",), stages=("table1",))
    assert (clone / "results" / "tiny" / "table1.csv").read_bytes() == table and _nothing_ran(clone, stand_ins)


def test_the_cli_names_a_committed_folder_without_manifest_and_exits_2(tmp_path, capsys):
    folder = tmp_path / "out" / "ci" / "runs" / "A_A1_seed0"
    folder.mkdir(parents=True)
    (folder / "log.csv").write_text("epoch\n1\n")
    code = main(["reproduce", "--scale", "ci", "--committed-only", "--out", str(tmp_path / "out"),
                 "--runs", str(tmp_path / "runs"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith(f"python -m rgbdvs reproduce: committed run folder {folder} has no manifest.json")


def test_predict_warns_when_a_committed_checkpoint_is_not_the_file_its_manifest_records(tmp_path, capsys):
    from test_predict import STUB, rgbdvs_checkpoint

    from rgbdvs.checkpoint import load_checkpoint, save_compact

    rgbdvs_checkpoint(tmp_path / "best.pt")
    run = tmp_path / "runs" / "A_A1_seed0"
    digest = save_compact(load_checkpoint(tmp_path / "best.pt"), run / "best.compact.pt")
    argv = ["predict", "--checkpoint", str(run / "best.compact.pt"), "--data", str(STUB), "--out",
            str(tmp_path / "pred"), "--quiet"]
    for recorded, warned in ((digest, False), ("0" * 64, True)):
        (run / "manifest.json").write_text(json.dumps({"files": {"best.compact.pt": {"sha256": recorded}}}))
        assert main(argv) == 0
        err = capsys.readouterr().err
        assert (f"warning: {run / 'best.compact.pt'} is not the file its run committed" in err) == warned, err
    assert torch.load(run / "best.compact.pt", weights_only=True)["format"] == "rgbdvs-compact-1"

"""The reproduce pipeline on stand-ins: outputs, stage cache, provenance, CLI parsing."""

from __future__ import annotations

import json
from pathlib import Path
import re
import shutil
import sys
import types

import pandas as pd
import pytest
import torch
from standins import RandomSamples, TinyNet

from rgbdvs import data as real_data
from rgbdvs import reproduce
from rgbdvs.__main__ import parser
from rgbdvs.scales import SCALES, Scale, get_scale
from rgbdvs.models import MODEL_REGISTRY
from rgbdvs.runs import RunTag, load_results

SEEDS = {(s, split): i for i, (s, split) in enumerate((s, p) for s in "AB" for p in ("train", "val", "test"))}
TINY = Scale(name="tiny", image_size=8, sizes={"train": 6, "val": 4, "test": 4}, max_epochs=2, seeds=(0,),
             wnet_width=0.1, wnet_max_epochs=1, batch_size=3, fps_warmup=1, fps_repeats=2)


@pytest.fixture
def stand_ins(monkeypatch):
    """Fake rgbdvs.data (counts the sets it writes) and tiny models under the real names."""
    written = []

    def write_dataset(root, set_name, *, sizes, seed, image_size, workers, progress):
        root.mkdir(parents=True, exist_ok=True)  # reproduce creates it for its key file
        (root / "sizes.json").write_text(json.dumps({"sizes": sizes, "image_size": image_size}))
        written.append(set_name)

    class AuthorsLayoutDataset(RandomSamples):
        def __init__(self, root, folder):
            set_name, split = folder
            info = json.loads((root / "sizes.json").read_text())
            super().__init__(info["sizes"][split], size=info["image_size"], seed=SEEDS[set_name, split])

    fake = types.ModuleType("rgbdvs.data")
    fake.write_dataset, fake.AuthorsLayoutDataset = write_dataset, AuthorsLayoutDataset
    fake.journal_path = real_data.journal_path
    fake.dataset_meta = real_data.dataset_meta  # reads the stand-ins' metadata alike
    monkeypatch.setitem(sys.modules, "rgbdvs.data", fake)
    monkeypatch.setitem(MODEL_REGISTRY, "A0", lambda: TinyNet(use_dvs=False))
    monkeypatch.setitem(MODEL_REGISTRY, "A1", lambda: TinyNet())
    monkeypatch.setitem(MODEL_REGISTRY, "W-Net", lambda width: TinyNet(hidden=2))
    return written


def _run(tmp_path, scale=TINY, command=("test",), **kwargs):
    return reproduce.run(scale, out=tmp_path / "results", runs=tmp_path / "runs", device="cpu",
                         progress=False, verbose=False, command=list(command), **kwargs)


@pytest.fixture
def first_run(tmp_path, stand_ins):
    """One full run on the stand-ins; later runs in the same tmp_path find its cache."""
    return _run(tmp_path)


def test_a_run_writes_every_output_and_a_valid_table(tmp_path, first_run, stand_ins):
    out = tmp_path / "results" / "tiny"
    for name in ("table1.csv", "table1.md", "test_results.csv", "figure3.png", "figure4.png",
                 "figure4_samples.json", "provenance.json", "logs/A_A1_seed0.csv", "eval/B_W-Net_seed0_per_sample.csv"):
        assert (out / name).exists(), name
    assert stand_ins == ["A", "B"]
    assert not any(r.cached for r in first_run.stages)
    table = pd.read_csv(out / "table1.csv")
    assert len(table) == 6
    assert ((table.tm - (table.depth_mae + 1 - table.seg_iou)).abs() < 1e-9).all()


def test_provenance_names_command_scale_git_environment_and_stages(tmp_path, first_run):
    prov = json.loads((tmp_path / "results" / "tiny" / "provenance.json").read_text())
    for key in ("command", "scale", "seeds", "git", "environment", "stages", "total_seconds", "train_configs"):
        assert key in prov, key
    assert prov["scale"]["name"] == "tiny" and prov["command"] == ["test"]
    assert {"commit", "dirty"} <= set(prov["git"])
    assert {"torch", "numpy", "pandas"} <= set(prov["environment"]["packages"])
    assert prov["environment"]["cpu"] and prov["environment"]["torch_threads"] >= 1
    assert [s["name"] for s in prov["stages"]] == [r.name for r in first_run.stages]
    assert prov["stage_seconds"] == pytest.approx(sum(r.seconds for r in first_run.stages))


def test_provenance_keeps_the_records_of_stages_a_later_invocation_did_not_run(tmp_path, first_run):
    path = tmp_path / "results" / "tiny" / "provenance.json"
    _run(tmp_path, stages=("table1",), force=["table1"], command=["table1 only"])
    prov = json.loads(path.read_text())
    assert prov["command"] == ["table1 only"]
    assert [s["name"] for s in prov["stages"]].count("table1") == 1
    by_name = {s["name"]: s for s in prov["stages"]}
    assert set(by_name) == {r.name for r in first_run.stages}  # figure3 and the rest: still described
    assert "recorded_by" not in by_name["table1"] and not by_name["table1"]["cached"]
    assert by_name["figure3"]["recorded_by"] == ["test"]
    _run(tmp_path, stages=("table1",), force=["table1"], command=["again"])  # carried twice: the first recorder
    assert {s["name"]: s.get("recorded_by") for s in json.loads(path.read_text())["stages"]}["figure3"] == ["test"]


def test_same_configuration_is_cached_and_regenerates_nothing(tmp_path, first_run, stand_ins):
    again = _run(tmp_path)
    assert all(r.cached for r in again.stages) and stand_ins == ["A", "B"]
    assert [r.hash for r in again.stages] == [r.hash for r in first_run.stages]


def test_force_reruns_only_the_forced_stage(tmp_path, first_run):
    # After a code change the hash cannot see.
    forced = _run(tmp_path, force=["figure3"])
    assert [r.name for r in forced.stages if not r.cached] == ["figure3"]


def test_edited_sources_are_flagged_not_rerun(tmp_path, first_run, monkeypatch):
    # Edited sources do not invalidate the cache (hours of training) but are flagged.
    monkeypatch.setattr(reproduce, "code_fingerprint", lambda stage: {"models/edited.py": "new"})
    flagged = _run(tmp_path)
    assert all(r.cached and "models/edited.py" in r.code_changed for r in flagged.stages)


def test_a_longer_schedule_retrains_only_what_depends_on_it(tmp_path, first_run):
    # A longer schedule retrains A0/A1 (not W-Net, not the data) and redoes what reads them.
    longer = _run(tmp_path, Scale(**{**TINY.to_dict(), "max_epochs": 3, "seeds": (0,), "wnet_seeds": (0,)}))
    rerun = {r.name for r in longer.stages if not r.cached}
    assert {"train/A/A0/seed0", "train/B/A1/seed0", "evaluate/A_A1_seed0", "table1", "figure3", "figure4"} <= rerun
    assert not {"data/A", "data/B", "train/A/W-Net/seed0", "evaluate/A_W-Net_seed0"} & rerun
    assert len(pd.read_csv(tmp_path / "results" / "tiny" / "logs" / "A_A1_seed0.csv")) == 3


def test_resume_dir_finds_the_folder_the_train_stage_used(tmp_path, first_run):
    where = dict(device="cpu", runs=tmp_path / "runs", out=tmp_path / "results")
    stamp = json.loads((tmp_path / "runs" / "tiny" / "stages" / "train__A__A1__seed0.json").read_text())
    used = {Path(p).parent for p in stamp["outputs"]}  # best.pt and log.csv, as the stage recorded them
    assert len(used) == 1
    assert reproduce.resume_dir(TINY, RunTag("A", "A1", 0), **where) == used.pop()
    assert reproduce.resume_dir(TINY, RunTag("A", "A1", 5), **where) is None  # never started
    assert reproduce.resume_dir(TINY, RunTag("A", "A1", 0), precision="bf16", **where) is None  # other settings
    other_data = Scale(**{**TINY.to_dict(), "data_seed": TINY.data_seed + 1})
    assert reproduce.resume_dir(other_data, RunTag("A", "A1", 0), **where) is None  # the set's stamp is of other data


def test_stage_records_list_each_stage_once_in_dependency_order():
    names = [stage.name for stage in reproduce.STAGES_LIST]
    assert names == list(reproduce.STAGES) and len(set(names)) == len(names)
    for i, stage in enumerate(reproduce.STAGES_LIST):
        assert set(stage.needs) <= set(names[:i]), stage.name  # a stage only needs earlier ones


def test_load_results_reads_back_a_scale(tmp_path, stand_ins, monkeypatch):
    monkeypatch.setitem(SCALES, "tiny", TINY)
    _run(tmp_path, "tiny", models=("A0", "A1"), sets=("A",), stages=("figure3",))
    results = load_results("tiny", out=tmp_path / "results")
    assert set(results.logs) == {RunTag("A", "A0", 0), RunTag("A", "A1", 0)}
    assert results.table1 is None and results.provenance["models"] == ["A0", "A1"]
    assert (tmp_path / "results" / "tiny" / "figure3.png").exists()


def test_scales_registry_and_env_var(monkeypatch):
    assert set(SCALES) == {"ci", "medium", "converged", "paper", "converged_night3", "converged_night10"}
    assert get_scale("paper").image_size == 128 and get_scale("paper").max_epochs is None
    monkeypatch.setenv("RGBDVS_SCALE", "medium")
    assert get_scale().name == "medium"
    with pytest.raises(KeyError, match="ci, medium, converged, paper"):
        get_scale("huge")


def test_cli_parses_the_documented_options():
    args = parser().parse_args(["reproduce", "--scale", "ci", "--seeds", "0", "1", "--only", "A0,A1", "--sets", "B",
                                "--device", "cpu"])
    assert (args.scale, args.seeds, args.only, args.sets, args.device) == ("ci", [0, 1], ["A0", "A1"], ["B"], "cpu")


def test_an_existing_authors_layout_set_is_used_as_it_is(tmp_path):
    """--data: data_stub (both sets in one root, as in the authors' release) is trained on, not regenerated."""
    from rgbdvs import reproduce as rp

    stub = Path(__file__).resolve().parents[1] / "data_stub"
    result = rp.run(TINY, models=("A0",), sets=("A", "B"), stages=["train"], data_root=stub,
                    out=tmp_path / "results", runs=tmp_path / "runs", progress=False, verbose=False)
    assert result.paths["data"] == {"A": stub, "B": stub}
    assert not (tmp_path / "runs" / TINY.name / "data").exists()
    logs = list((tmp_path / "runs").rglob("log.csv"))
    assert len(logs) == 2  # A0 on set A and on set B


@pytest.mark.parametrize("argv, message", [
    (["--only", ","], "empty list of models; allowed: A0, A1, W-Net"),
    (["--only", "A2"], r"unknown models \['A2'\]; allowed: A0, A1, W-Net"),
    (["--sets", "A,C"], r"unknown sets \['C'\]; allowed: A, B"),
    (["--stages", "tabel1"], "unknown stages .*allowed: data, train, evaluate"),
    (["--force", "train,trian"], "unknown stages to force"),
    (["--seeds", "0", "0", "1"], r"seeds \[0\] given more than once"),
    (["--seeds", "-1"], "integers ≥ 0, got \\[-1\\]"),
    (["--device", "cuda"] if not torch.cuda.is_available() else ["--device", "tpu"], "device"),
])
def test_cli_refuses_bad_arguments_as_usage_errors(argv, message, capsys, monkeypatch):
    from rgbdvs.__main__ import main

    def no_work(*args, **kwargs):
        raise AssertionError("reproduce.run was called")

    monkeypatch.setattr(reproduce, "run", no_work)
    with pytest.raises(SystemExit) as exit_:
        main(["reproduce", "--scale", "ci", *argv])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and "usage: python -m rgbdvs reproduce" in err
    assert re.search(message, err), err


def test_a_committed_finished_run_is_taken_as_done(tmp_path, stand_ins, monkeypatch):
    from rgbdvs.checkpoint import sha256_of

    import rgbdvs.train

    trained, real_train = [], rgbdvs.train.train
    monkeypatch.setattr(rgbdvs.train, "train", lambda *a, **k: (trained.append(a[3]), real_train(*a, **k))[1])
    only = dict(models=("A0",), sets=("A",), stages=("table1",))
    _run(tmp_path, **only)
    out, tag_dir = tmp_path / "results" / "tiny", tmp_path / "results" / "tiny" / "runs" / "A_A0_seed0"
    manifest = json.loads((tag_dir / "manifest.json").read_text())
    assert manifest["finished"] and set(manifest["files"]) == {
        "log.csv", "best.compact.pt", "eval/per_sample.csv", "eval/per_class.csv", "eval/by_condition.csv",
        "eval/summary.csv", "eval/fps.json"}
    assert manifest["committed_on"]["precision"] == "fp32" and manifest["committed_on"]["bf16_kernels"] is None
    assert manifest["committed_on"]["device"]  # the CPU's name
    table = (out / "table1.csv").read_bytes()
    first = json.loads((out / "provenance.json").read_text())["committed_runs"]["A_A0_seed0"]
    assert first["best_compact_sha256"] == sha256_of(tag_dir / "best.compact.pt") and not first["taken_as_done"]

    shutil.rmtree(tmp_path / "runs")  # a fresh clone: what is committed under results/ only
    clone = _run(tmp_path, force=["table1"], **only)  # Table 1 made again from the committed runs
    source = {r.name: r.source for r in clone.stages}
    assert source["train/A/A0/seed0"] == source["evaluate/A_A0_seed0"] == "committed"
    assert len(trained) == 1 and not (tmp_path / "runs" / "tiny" / "train").exists()
    assert (out / "table1.csv").read_bytes() == table
    prov = json.loads((out / "provenance.json").read_text())
    assert prov["committed_runs"]["A_A0_seed0"]["best_compact_sha256"] == sha256_of(tag_dir / "best.compact.pt")
    assert prov["committed_runs"]["A_A0_seed0"]["taken_as_done"]

    shutil.rmtree(tmp_path / "runs")  # a committed file that does not match its manifest: trained again
    (tag_dir / "log.csv").write_text((tag_dir / "log.csv").read_text() + "\n")
    again = _run(tmp_path, **only)
    assert {r.name: r.source for r in again.stages}["train/A/A0/seed0"] == "stamp" and len(trained) == 2


def test_compact_checkpoint_rebuilds_a_float32_model_close_to_the_full_one(tmp_path):
    from rgbdvs.checkpoint import (build_checkpoint, load_compact, model_from_checkpoint, save_checkpoint,
                                   save_compact, sha256_of)

    torch.manual_seed(0)
    model = TinyNet(hidden=64).eval()
    MODEL_REGISTRY["tiny-compact"] = lambda: TinyNet(hidden=64)
    try:
        full = build_checkpoint(model, {"model": "tiny-compact"}, epoch=3, val_tm=0.5)
        save_checkpoint(full, tmp_path / "best.pt")
        digest = save_compact(full, tmp_path / "best.compact.pt", metadata={"tag": "A_A1_seed0"})
        assert digest == sha256_of(tmp_path / "best.compact.pt")
        compact = load_compact(tmp_path / "best.compact.pt")
        rebuilt = model_from_checkpoint(compact)
    finally:
        del MODEL_REGISTRY["tiny-compact"]
    assert compact["epoch"] == 3 and compact["metadata"] == {"tag": "A_A1_seed0"}
    assert all(p.dtype == torch.float32 for p in rebuilt.parameters())
    for k, v in model.state_dict().items():  # float16 rounding: relative error ≤ 2^-11
        assert torch.allclose(compact["model"][k], v, rtol=2 ** -10, atol=1e-7), k
    sample = RandomSamples(1)[0]
    inputs = {k: sample[k][None] for k in ("rgb", "dvs")}
    with torch.no_grad():
        assert torch.allclose(rebuilt(inputs)["seg"], model(inputs)["seg"], atol=1e-2)
    assert (tmp_path / "best.compact.pt").stat().st_size < (tmp_path / "best.pt").stat().st_size
    (tmp_path / "best.compact.pt").write_bytes(b"")
    with pytest.raises(ValueError, match=str(tmp_path / "best.compact.pt")):
        load_compact(tmp_path / "best.compact.pt")


def test_a_fresh_clone_of_a_finished_scale_takes_every_stage_as_committed(tmp_path, stand_ins):
    first = _run(tmp_path)
    out = tmp_path / "results" / "tiny"
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert {r.source for r in first.stages} == {"stamp"} and (out / "stages" / "table1.json").is_file()

    shutil.rmtree(tmp_path / "runs")  # a fresh clone: results/ only
    clone = _run(tmp_path)
    assert {r.name: r.source for r in clone.stages} == {r.name: "committed" for r in first.stages}
    assert stand_ins == ["A", "B"]  # no set generated again: nothing that reads one had to run
    assert not (tmp_path / "runs" / "tiny" / "train").exists()
    after = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert after == before  # provenance.json included: nothing ran, so nothing was rewritten

    # An output that no longer matches its record is made again, and only its stage (and its sets) run.
    (out / "gaps.csv").write_text("tampered\n")
    again = _run(tmp_path)
    ran = {r.name for r in again.stages if r.source != "committed"}
    assert ran == {"gaps"} and (out / "gaps.csv").read_bytes() == before[Path("gaps.csv")]


def test_a_committed_stage_record_is_not_used_for_other_runs(tmp_path, stand_ins):
    _run(tmp_path, models=("A0", "A1"), sets=("A",))
    shutil.rmtree(tmp_path / "runs")
    other = _run(tmp_path, models=("A0", "A1"), sets=("A",), seeds=(0, 1), stages=("table1",))
    source = {r.name: r.source for r in other.stages}
    assert source["table1"] == "stamp" and source["train/A/A0/seed1"] == "stamp"
    assert source["train/A/A0/seed0"] == "committed" and source["data/A"] == "stamp"
    assert len(pd.read_csv(tmp_path / "results" / "tiny" / "test_results.csv")) == 4


def test_committed_only_aggregates_the_committed_runs_and_trains_nothing(tmp_path, stand_ins):
    _run(tmp_path, models=("A0", "A1"), sets=("A",), stages=("evaluate",))
    shutil.rmtree(tmp_path / "runs")
    # the plan names seeds 0-1 of A0, A1 and W-Net on both sets; only set A's seed 0 of A0 and A1 is committed;
    # the stages that read only runs (figure 4 and the ablation would read a set, which is never generated)
    result = _run(tmp_path, seeds=(0, 1), committed_only=True, stages=("table1", "figure3", "gaps", "claims"))
    assert {r.name for r in result.stages if r.name.startswith("train/")} == {"train/A/A0/seed0", "train/A/A1/seed0"}
    assert {r.source for r in result.stages if r.name.startswith(("train/", "evaluate/"))} == {"committed"}
    table = pd.read_csv(tmp_path / "results" / "tiny" / "test_results.csv")
    assert sorted(table["model"]) == ["A0", "A1"] and set(table["dataset"]) == {"test_A"}
    assert json.loads((tmp_path / "results" / "tiny" / "provenance.json").read_text())["runs"] == [
        "A_A0_seed0", "A_A1_seed0"]


def test_committed_only_without_committed_runs_is_a_usage_error(tmp_path, capsys):
    from rgbdvs.__main__ import main

    empty = tmp_path / "empty"
    with pytest.raises(SystemExit) as exit_:
        main(["reproduce", "--scale", "ci", "--out", str(empty), "--runs", str(tmp_path / "r"), "--committed-only"])
    assert exit_.value.code == 2 and "no committed run under" in capsys.readouterr().err


def test_a_committed_stage_record_keeps_the_sources_its_outputs_were_made_with(tmp_path, stand_ins, monkeypatch):
    _run(tmp_path, models=("A0", "A1"), sets=("A",))
    record = tmp_path / "results" / "tiny" / "stages" / "table1.json"
    made_with = json.loads(record.read_text())["code"]
    assert made_with == reproduce.code_fingerprint("table1")
    edited = {**made_with, "tables.py": "edited"}
    monkeypatch.setattr(reproduce, "code_fingerprint", lambda stage: edited)
    _run(tmp_path, models=("A0", "A1"), sets=("A",))  # table1 cached: made with the old sources
    assert json.loads(record.read_text())["code"] == made_with
    shutil.rmtree(tmp_path / "runs")
    clone = _run(tmp_path, models=("A0", "A1"), sets=("A",))
    assert {r.name: r.code_changed for r in clone.stages}["table1"] == ["tables.py"]

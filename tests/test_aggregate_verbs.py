"""The verbs that read a scale's committed runs: ``aggregate`` (Table 1, Figures 3 and 4, the gaps,
the claims) and ``ablate``, on a whole TINY scale trained once (``pipeline.Machine``, the
workflow's jobs in this process). "A copy holding only results/" is a fresh clone: what is
committed, no scratch folder.
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing
import os
import shutil
import signal
from pathlib import Path

import pandas as pd
import pytest
import torch
from pipeline import Machine, planned
from standins import TINY, install_models, install_scales

import rgbdvs.analysis.tables
import rgbdvs.checkpoint
from rgbdvs import committed
from rgbdvs.__main__ import main
from rgbdvs.analysis.aggregate import CLAIMS_BOOT, CLAIMS_SEED
from rgbdvs.analysis.tables import check_identity
from rgbdvs.checkpoint import load_compact, sha256_of
from rgbdvs.fileio import atomic_write
from rgbdvs.runs import RunTag, load_results

TAGS = planned(TINY)  # A0, A1 and W-Net on sets A and B, seed 0
A1_RUNS = [t for t in TAGS if t.model == "A1"]
OUTPUTS = {"table1": ("table1.csv", "table1.md", "test_results.csv"), "figure3": ("figure3.png",),
           "figure4": ("figure4.png", "figure4_samples.json"), "gaps": ("gaps.csv", "gaps.png"),
           "claims": ("claims.csv", "claims.md")}
EVAL_FILES = [f"eval/{name}.csv" for name in committed.EVAL_TABLES]
CTX = multiprocessing.get_context("fork")


@pytest.fixture(scope="module")
def machine(tmp_path_factory):
    """Every job of the TINY scale on one machine, the stand-in models under the real names."""
    with pytest.MonkeyPatch.context() as mp:
        install_models(mp)
        install_scales(mp)
        one = Machine(tmp_path_factory.mktemp("one"), TINY)
        one.run_scale(TAGS)
        yield one


@pytest.fixture(scope="module")
def ablated(machine):
    """A1's runs ablated on ``machine``; the names of the checkpoint files the ablation loaded."""
    loaded = []

    def recording(load):
        return lambda path, **kwargs: (loaded.append(Path(path).name), load(path, **kwargs))[1]

    with pytest.MonkeyPatch.context() as mp:
        for name in ("load_compact", "load_checkpoint"):
            mp.setattr(rgbdvs.checkpoint, name, recording(getattr(rgbdvs.checkpoint, name)))
        machine.ablate(A1_RUNS)
    return loaded


def clone_of(m: Machine, root: Path) -> Machine:
    """A second machine holding only ``m``'s results/ folder."""
    shutil.copytree(m.results, root / "results" / m.scale.name)
    return Machine(root, m.scale)


@pytest.fixture(scope="module")
def remade(machine, ablated, tmp_path_factory):
    """A copy of ``machine`` holding only its results/, on which every aggregate and the ablation
    are made again (Figure 4 generates the test sets it picks from; the ablation reads them)."""
    clone = clone_of(machine, tmp_path_factory.mktemp("clone"))
    shutil.rmtree(clone.results / "ablation")
    for name in OUTPUTS:
        for f in OUTPUTS[name]:
            (clone.results / f).unlink()
        clone.aggregate(name, TAGS)
    clone.ablate(A1_RUNS)
    return clone


def files_of(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


# --- what a scale's aggregates hold ----------------------------------------------------------


def test_a_scale_writes_every_aggregate_and_a_table1_whose_tm_is_mae_plus_one_minus_iou(machine):
    out = machine.results
    for name in (*(f for files in OUTPUTS.values() for f in files), "logs/A_A1_seed0.csv",
                 "eval/B_W-Net_seed0_per_sample.csv"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    table = pd.read_csv(out / "table1.csv")
    assert list(zip(table["dataset"], table["model"])) == [
        (d, m) for d in ("test_A", "test_B") for m in ("A0", "A1", "W-Net")]
    assert ((table.tm - (table.depth_mae + 1 - table.seg_iou)).abs() < 1e-9).all()
    check_identity(table)
    with pytest.raises(AssertionError, match="TM ≠ MAE"):
        check_identity(table.assign(tm=table.tm + 1e-6))


def test_table1_holds_each_runs_committed_test_means(machine):
    table = pd.read_csv(machine.results / "table1.csv").set_index(["dataset", "model"])
    for tag in TAGS:
        summary = pd.read_csv(machine.results / "runs" / str(tag) / "eval" / "summary.csv").iloc[0]
        row = table.loc[(tag.dataset, tag.model)]
        assert row["n_seeds"] == 1
        assert (row["tm"], row["depth_mae"], row["seg_iou"]) == pytest.approx(
            (summary["tm"], summary["mae"], summary["iou"]), rel=1e-12)


def test_a_committed_run_lists_its_files_and_where_it_was_finished(machine):
    folder = machine.results / "runs" / "A_A0_seed0"
    manifest = json.loads((folder / committed.MANIFEST).read_text())
    assert manifest["finished"] and set(manifest["files"]) == set(committed.committed_files()) == {
        "log.csv", "best.compact.pt", *EVAL_FILES, "eval/fps.json"}
    assert all(manifest["files"][name]["sha256"] == sha256_of(folder / name) for name in manifest["files"])
    assert manifest["committed_on"]["precision"] == "fp32" and manifest["committed_on"]["bf16_kernels"] is None
    assert manifest["committed_on"]["device"]  # the CPU's name
    assert manifest["key_hash"] == committed.key_hash(committed.run_key(TINY, RunTag("A", "A0", 0), "fp32"))


def test_load_results_reads_back_a_scale(machine, tmp_path):
    results = load_results("tiny", out=machine.root / "results")
    assert set(results.logs) == set(TAGS) and len(results.table1) == len(results.test_results) == 6
    assert list(results.eval_tables("per_sample", set_name="A")) == [t for t in sorted(TAGS) if t.set == "A"]
    pd.testing.assert_frame_equal(results.logs[RunTag("B", "A1", 0)],
                                  pd.read_csv(machine.results / "runs" / "B_A1_seed0" / "log.csv"))
    with pytest.raises(FileNotFoundError, match="no results for scale 'tiny'.*snakemake --cores 2 tiny"):
        load_results("tiny", out=tmp_path)


def test_the_gaps_pair_a1_with_a0_and_w_net_on_each_set_with_no_verdict(machine):
    gaps = pd.read_csv(machine.results / "gaps.csv")
    assert set(zip(gaps["model_a"], gaps["model_b"])) == {("A1", "A0"), ("A1", "W-Net")}
    assert set(gaps["set"].astype(str)) == {"A", "B"} and "verdict" not in gaps
    overall = gaps[(gaps["model_b"] == "A0") & (gaps["metric"] == "tm") & (gaps["condition"] == "all")]
    assert len(overall) == 2 and (overall["ci_low"] <= overall["ci_high"]).all()
    assert (overall["family"].isna() | (overall["family"] == "")).all() and overall["p_holm"].isna().all()
    subsets = gaps[gaps["condition"] != "all"]  # Holm's families: one a set, pair and metric
    assert len(subsets) and (subsets["family"] == subsets["set"].astype(str) + "/A1−" + subsets["model_b"]
                             + "/" + subsets["metric"]).all()
    assert gaps["p_welch"].isna().all() and gaps["p_holm"].isna().all()  # one seed a model: no seed-level test


# --- the same runs give the same bytes --------------------------------------------------------


def test_every_aggregate_is_the_same_bytes_when_made_again_on_a_copy_holding_only_results(machine, remade):
    assert all(remade.data(s).is_dir() for s in ("A", "B"))  # figure 4 generated the test sets it picks from
    for f in (f for files in OUTPUTS.values() for f in files):
        assert (remade.results / f).read_bytes() == (machine.results / f).read_bytes(), f


def test_two_machines_with_the_same_seeds_train_and_test_the_same_runs(machine, tmp_path):
    tags = [t for t in TAGS if t.set == "A"]
    two = Machine(tmp_path, TINY)
    two.run_scale(tags, aggregates=("table1",))
    for tag in tags:
        ours, theirs = (json.loads((m.results / "runs" / str(tag) / committed.MANIFEST).read_text())
                        for m in (two, machine))
        assert ours["key_hash"] == theirs["key_hash"]
        assert {f: ours["files"][f]["sha256"] for f in EVAL_FILES} == {f: theirs["files"][f]["sha256"]
                                                                        for f in EVAL_FILES}, tag
        logs = [pd.read_csv(m.results / "logs" / f"{tag}.csv").drop(columns="seconds") for m in (two, machine)]
        pd.testing.assert_frame_equal(*logs, check_exact=True)
        weights = [load_compact(m.results / "runs" / str(tag) / committed.COMPACT_NAME)["model"]
                   for m in (two, machine)]
        assert all(torch.equal(weights[0][k], weights[1][k]) for k in weights[1])
    metrics = [pd.read_csv(m.results / "table1.csv").filter(regex="^(?!fps)").query("dataset == 'test_A'")
               for m in (two, machine)]
    pd.testing.assert_frame_equal(*metrics, check_exact=True)  # the FPS columns are timings: left out


# --- the claims -------------------------------------------------------------------------------


def test_claims_decide_exactly_the_given_runs(machine, tmp_path):
    from rgbdvs.analysis.claims import claim_rows, fit_table, training_ledger
    from rgbdvs.analysis.stats import load_per_sample

    stops = {t: (35, TINY.wnet_max_epochs if t.model == "W-Net" else TINY.max_epochs) for t in TAGS}
    logs = {t: pd.read_csv(machine.results / "logs" / f"{t}.csv") for t in TAGS}
    expected = claim_rows(load_per_sample(machine.results / "eval"), n_boot=CLAIMS_BOOT, seed=CLAIMS_SEED,
                          train_tm=fit_table(training_ledger(logs, stops)))
    claims = pd.read_csv(machine.results / "claims.csv")
    comparative = claims[claims["quantity"] != "FPS"].reset_index(drop=True)
    columns = ["claim", "estimate", "ci_low", "ci_high", "verdict"]
    pd.testing.assert_frame_equal(comparative[columns], expected[columns], check_dtype=False)
    speed = claims[claims["quantity"] == "FPS"]
    assert set(speed["set"]) == {"A", "B"} and set(speed["verdict"]) <= {"held", "did not hold"}
    assert set(claims["basis"]) == {"A0/A1: 0 of 4 early-stopped, 4 at the 2-epoch cap; "
                                    "W-Net: 0 of 2 early-stopped, 2 at the 1-epoch cap"}
    table = (machine.results / "claims.md").read_text().splitlines()
    assert table[0] == f"Training: {claims['basis'].iloc[0]}." and len(table) == 4 + len(claims) + 2
    assert all(line.count(" | ") == 7 for line in table[2:-2])

    # a per-sample table of a run not among the given ones (another seed) enters no verdict
    clone = clone_of(machine, tmp_path)
    stale = pd.read_csv(clone.results / "eval" / "A_A0_seed0_per_sample.csv").assign(tm=9.0)
    stale.to_csv(clone.results / "eval" / "A_A0_seed7_per_sample.csv", index=False)
    (clone.results / "claims.csv").unlink()
    clone.aggregate("claims", TAGS)
    assert (clone.results / "claims.csv").read_bytes() == (machine.results / "claims.csv").read_bytes()


# --- the DVS ablation -------------------------------------------------------------------------


def test_the_ablation_tables_hold_every_mode_and_each_change_inside_its_ci(machine, ablated):
    ablation = pd.read_csv(machine.results / "ablation.csv")
    assert set(ablation["mode"]) == {"zero", "swap", "swap_matched"} and set(ablation["set"]) == {"A", "B"}
    assert set(ablation["model"]) == {"A1"}
    tm = ablation[(ablation["metric"] == "tm") & (ablation["subset"] == "all")]
    assert len(tm) == 6 and ((tm["ablated"] - tm["intact"] - tm["change"]).abs() < 1e-9).all()
    assert ((tm["ci_low"] <= tm["change"] + 1e-12) & (tm["change"] <= tm["ci_high"] + 1e-12)).all()
    assert set(pd.read_csv(machine.results / "ablation_ci.csv")["seeds"]) == {1}  # A1's one seed a set


def test_the_ablation_scores_the_committed_weights_as_a_copy_holding_only_results_does(machine, ablated, remade):
    """The ablation reads a run's committed float16 weights even where runs/ holds its full best.pt,
    so that here and on a fresh clone it scores the same weights."""
    assert (machine.train_dir(A1_RUNS[0]) / "best.pt").is_file()
    assert ablated == ["best.compact.pt"] * len(A1_RUNS)
    assert not (remade.root / "runs" / TINY.name / "train").exists()
    for name in ("ablation.csv", "ablation_ci.csv"):
        assert (remade.results / name).read_bytes() == (machine.results / name).read_bytes(), name


def test_the_ablation_ci_averages_a1s_seeds_and_covers_their_mean(tmp_path, monkeypatch):
    two = dataclasses.replace(TINY, name="tiny-two", seeds=(0, 1))
    install_models(monkeypatch)
    install_scales(monkeypatch, two)
    m, tags = Machine(tmp_path, two), [RunTag("A", "A1", 0), RunTag("A", "A1", 1)]
    m.run_scale(tags, aggregates=())
    m.ablate(tags)
    ci = pd.read_csv(m.results / "ablation_ci.csv")
    assert set(ci["mode"]) == {"zero", "swap", "swap_matched"} and set(ci["model_a"]) == {f"A1-{x}" for x in ci["mode"]}
    assert set(ci["metric"]) == {"tm", "mae", "iou"} and set(ci["seeds"]) == {2} and "verdict" not in ci
    assert {"time_of_day", "weather"} <= set(ci["condition"])
    changes = pd.read_csv(m.results / "ablation.csv")
    tm = changes[(changes["metric"] == "tm") & (changes["subset"] == "all")]
    seed_mean = tm.groupby("mode")["change"].mean()  # the mean over seeds of each seed's change
    overall = ci[(ci["condition"] == "all") & (ci["metric"] == "tm")].set_index("mode")
    assert len(seed_mean) == 3
    for mode, change in seed_mean.items():
        assert overall.loc[mode, "difference"] == pytest.approx(change)
        assert overall.loc[mode, "ci_low"] <= change <= overall.loc[mode, "ci_high"]


# --- refusals and interrupted writes ----------------------------------------------------------


@pytest.mark.parametrize("argv, message", [
    (["aggregate", "figure4", "--runs", "A_A0_seed0", "B_A1_seed0", "--data", "A=x"],
     "no --data SET=ROOT for set(s) B"),
    (["aggregate", "table1", "--runs", "A_A0_seed0", "A_A1"], "'A_A1' is not <set>_<model>_seed<n>"),
    (["ablate", "run", "--run", "A_A1_seed0"], "ablate run: give --run and --data"),
])
def test_bad_arguments_are_refused_before_any_output_is_written(machine, tmp_path, capsys, argv, message):
    clone = clone_of(machine, tmp_path)
    before = files_of(clone.root)
    assert main([*argv[:2], "--scale", "tiny", "--results", str(clone.results), *argv[2:]]) == 2
    assert message in capsys.readouterr().err
    assert files_of(clone.root) == before


def half_written(path, text):
    """table1.csv's writer that fails halfway, as on a full disk."""
    def write(tmp):
        tmp.write_text(text[: len(text) // 2])
        raise OSError("disk full (injected)")
    return atomic_write(path, write)


def test_a_failed_write_of_table1_leaves_the_previous_table_whole(machine, tmp_path, monkeypatch):
    clone = clone_of(machine, tmp_path)
    monkeypatch.setattr(rgbdvs.analysis.tables, "write_text", half_written)
    with pytest.raises(OSError, match="injected"):
        clone.aggregate("table1", TAGS)
    assert (clone.results / "table1.csv").read_bytes() == (machine.results / "table1.csv").read_bytes()
    assert not list(clone.results.glob(".table1.csv.*"))  # its temporary file removed


def _killed_mid_write(clone: Machine) -> None:
    """In a child: the table1 job, killed by SIGKILL while table1.csv is half written."""
    def killed(path, text):
        def write(tmp):
            tmp.write_text(text[: len(text) // 2])
            os.kill(os.getpid(), signal.SIGKILL)
        return atomic_write(path, write)

    rgbdvs.analysis.tables.write_text = killed
    clone.aggregate("table1", TAGS)


@pytest.mark.parametrize("previous", [True, False])
def test_a_table1_job_killed_mid_write_leaves_the_previous_table_or_none(machine, tmp_path, previous):
    clone = clone_of(machine, tmp_path)
    table = clone.results / "table1.csv"
    if not previous:
        table.unlink()
    child = CTX.Process(target=_killed_mid_write, args=(clone,))
    child.start()
    child.join(60)
    assert child.exitcode == -signal.SIGKILL
    assert list(clone.results.glob(".table1.csv.*.tmp"))  # the half-written temporary file, under another name
    if previous:
        assert table.read_bytes() == (machine.results / "table1.csv").read_bytes()
    else:
        assert not table.exists()

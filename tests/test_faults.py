"""Fault injection on the reproduce pipeline: kills mid-write, truncated checkpoints,
corrupt stamps, concurrent runs, --force, --data and bad arguments, on tiny stand-ins.

Every pipeline here is the smallest one that shows the fault: one set, A0 only (a 1×1-conv
stand-in), one epoch on 4 samples of 8 px, stages up to table1.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import shutil
import signal
import subprocess
import sys
import time
import types
from pathlib import Path

import pandas as pd
import pytest
import torch
from standins import RandomSamples, TinyNet, tiny_config
from torch import nn

import rgbdvs.train
from rgbdvs import data as real_data
from rgbdvs import reproduce
from rgbdvs.checkpoint import load_checkpoint
from rgbdvs.locking import RunsLock, RunsLocked
from rgbdvs.models import MODEL_REGISTRY
from rgbdvs.scales import Scale

TESTS = Path(__file__).resolve().parent
STUB = TESTS.parent / "data_stub"
MINI = Scale(name="mini", image_size=8, sizes={"train": 4, "val": 2, "test": 2}, max_epochs=1, seeds=(0,),
             wnet_width=0.1, wnet_max_epochs=1, batch_size=2, fps_warmup=1, fps_repeats=1)
RUN = dict(models=("A0",), sets=("A",), stages=["table1"])
CTX = multiprocessing.get_context("fork")


def install_stand_ins(setitem) -> list[str]:
    """A fake rgbdvs.data (records the sets it writes) and the tiny model under A0's name.
    ``setitem(mapping, key, value)``: pytest's monkeypatch in tests, a plain assignment in a child."""
    written: list[str] = []

    def write_dataset(root, set_name, *, sizes, seed, image_size, workers, progress):
        (root / "sizes.json").write_text(json.dumps({"sizes": sizes, "image_size": image_size}))
        written.append(set_name)

    class AuthorsLayoutDataset(RandomSamples):
        def __init__(self, root, folder):
            info = json.loads((root / "sizes.json").read_text())
            super().__init__(info["sizes"][folder[1]], size=info["image_size"], seed=len(folder[1]))

    fake = types.ModuleType("rgbdvs.data")
    fake.write_dataset, fake.AuthorsLayoutDataset = write_dataset, AuthorsLayoutDataset
    fake.journal_path = real_data.journal_path
    setitem(sys.modules, "rgbdvs.data", fake)
    setitem(MODEL_REGISTRY, "A0", lambda: TinyNet(use_dvs=False))
    return written


def _set(mapping, key, value):
    mapping[key] = value


@pytest.fixture
def written(monkeypatch):
    return install_stand_ins(monkeypatch.setitem)


@pytest.fixture
def epochs(monkeypatch):
    """Counts the training epochs actually run (a resumed finished run runs none)."""
    count = []
    real = rgbdvs.train._train_epoch

    def counting(*args, **kwargs):
        count.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(rgbdvs.train, "_train_epoch", counting)
    return count


def _run(root: Path, verbose: bool = False, **kwargs):
    settings = {**RUN, **kwargs}
    return reproduce.run(MINI, out=root / "results", runs=root / "runs", device="cpu", progress=False,
                         verbose=verbose, command=["test"], **settings)


def _ran(result) -> set[str]:
    return {r.name for r in result.stages if not r.cached}


def _out(root: Path) -> Path:
    return root / "results" / "mini"


def _train_dir(root: Path) -> Path:
    (folder,) = (root / "runs" / "mini" / "train" / "A" / "A0").iterdir()
    return folder


# --- no stamp outlives a failed or killed rerun; result files are written atomically ---------


def test_a_failed_table1_leaves_no_stamp_and_the_next_run_redoes_it(tmp_path, written, monkeypatch):
    _run(tmp_path)
    before = (_out(tmp_path) / "table1.csv").read_bytes()
    import rgbdvs.analysis.tables

    def half_written(path, text):  # the writer dies halfway through table1.csv
        def write(tmp):
            tmp.write_text(text[: len(text) // 2])
            raise OSError("disk full (injected)")
        return rgbdvs.fileio.atomic_write(path, write)

    monkeypatch.setattr(rgbdvs.analysis.tables, "write_text", half_written)
    with pytest.raises(OSError, match="injected"):
        _run(tmp_path, force=["table1"])
    assert (_out(tmp_path) / "table1.csv").read_bytes() == before  # atomic: the old file, whole
    assert not reproduce.StageCache(tmp_path / "runs" / "mini" / "stages").stamp_path("table1").exists()
    monkeypatch.undo()
    install_stand_ins(monkeypatch.setitem)
    again = _run(tmp_path)
    assert _ran(again) == {"table1"}  # not "table1: cached"
    assert len(pd.read_csv(_out(tmp_path) / "table1.csv")) > 0


def _child_killed_mid_write(root: str) -> None:
    """Child process: the reproducer `--force table1` killed by SIGKILL while table1.csv is half written."""
    import rgbdvs.fileio
    import rgbdvs.analysis.tables

    install_stand_ins(_set)

    def killed(path, text):
        def write(tmp):
            tmp.write_text(text[: len(text) // 2])
            os.kill(os.getpid(), signal.SIGKILL)
        return rgbdvs.fileio.atomic_write(path, write)

    rgbdvs.analysis.tables.write_text = killed
    _run(Path(root), force=["table1"])


def test_sigkill_mid_write_of_table1_is_rerun_not_trusted(tmp_path, written):
    _run(tmp_path)
    before = (_out(tmp_path) / "table1.csv").read_bytes()
    child = CTX.Process(target=_child_killed_mid_write, args=(str(tmp_path),))
    child.start()
    child.join(60)
    assert child.exitcode == -signal.SIGKILL
    assert (_out(tmp_path) / "table1.csv").read_bytes() == before
    assert list(_out(tmp_path).glob(".table1.csv.*.tmp"))  # the kill left its half-written temp file
    again = _run(tmp_path)
    assert _ran(again) == {"table1"}
    assert (_out(tmp_path) / "table1.csv").read_bytes() == before  # same inputs, same table


def test_an_output_changed_after_its_stamp_is_not_trusted(tmp_path, written):
    # The reproducer: an empty test_results.csv reported as cached for good.
    _run(tmp_path)
    (_out(tmp_path) / "test_results.csv").write_text("")
    summary = tmp_path / "runs" / "mini" / "eval" / "A_A0_seed0" / "summary.csv"
    summary.write_text(summary.read_text()[:10])
    again = _run(tmp_path)
    assert {"evaluate/A_A0_seed0", "table1"} <= _ran(again)
    assert len(pd.read_csv(_out(tmp_path) / "test_results.csv")) == 1


@pytest.mark.parametrize("damage", ["", "{\"hash\": ", "[1, 2]"])
def test_an_empty_or_corrupt_stamp_is_not_cached_and_is_named(tmp_path, written, capsys, damage):
    _run(tmp_path)
    stamp = reproduce.StageCache(tmp_path / "runs" / "mini" / "stages").stamp_path("table1")
    stamp.write_text(damage)
    (_out(tmp_path) / "stages" / "table1.json").unlink()  # and no committed record to vouch for it
    again = _run(tmp_path, verbose=True)
    assert _ran(again) == {"table1"}
    assert f"stamp {stamp} is empty or corrupt" in capsys.readouterr().out
    assert json.loads(stamp.read_text())["name"] == "table1"  # rewritten whole


# --- --force recomputes from scratch and invalidates what depends on it -----------------------


def test_force_train_trains_afresh_and_reruns_what_reads_it(tmp_path, written, epochs):
    _run(tmp_path)
    assert len(epochs) == 1
    assert _ran(_run(tmp_path)) == set() and len(epochs) == 1  # plain rerun: nothing
    forced = _run(tmp_path, force=["train"])
    assert len(epochs) == 2  # a fresh epoch, not "done in 1.0 s" from the finished last.pt
    assert _ran(forced) == {"train/A/A0/seed0", "evaluate/A_A0_seed0", "table1"}


def test_force_data_deletes_and_regenerates_the_set_and_retrains(tmp_path, written, epochs):
    _run(tmp_path)
    stale = tmp_path / "runs" / "mini" / "data" / "A" / "stale_sample.png"
    stale.write_bytes(b"from an older renderer")
    forced = _run(tmp_path, force=["data"])
    assert written == ["A", "A"] and not stale.exists()
    assert {"data/A", "train/A/A0/seed0", "evaluate/A_A0_seed0", "table1"} <= _ran(forced)


def test_with_dependents_walks_needs():
    assert reproduce.with_dependents(["figure3"]) == {"figure3"}
    assert {"train", "evaluate", "table1", "figure3", "figure4"} <= reproduce.with_dependents(["train"])
    assert "data" not in reproduce.with_dependents(["evaluate"])


# --- --data is keyed by content and validated before any training -----------------------------


@pytest.fixture
def stub(tmp_path, monkeypatch):
    monkeypatch.setitem(MODEL_REGISTRY, "A0", lambda: TinyNet(use_dvs=False))
    copy = tmp_path / "stub"
    shutil.copytree(STUB, copy)
    return copy


def test_a_replaced_file_in_data_root_invalidates_data_and_training(tmp_path, stub, epochs):
    first = _run(tmp_path, data_root=stub, stages=["train"])
    assert len(epochs) == 1 and _ran(first) == {"data/A", "train/A/A0/seed0"}
    assert _ran(_run(tmp_path, data_root=stub, stages=["train"])) == set()
    depth = stub / "TrSet" / "depth_f"
    shutil.copyfile(depth / "1000001.png", depth / "1000000.png")  # a valid file, other content
    again = _run(tmp_path, data_root=stub, stages=["train"])
    assert _ran(again) == {"data/A", "train/A/A0/seed0"} and len(epochs) == 2


def test_a_bad_test_file_in_data_root_stops_before_any_training(tmp_path, stub, epochs):
    from rgbdvs.validate import DatasetProblems

    bad = stub / "TeSet" / "rgb_f" / "2000000.png"  # set A's test split (Te2)
    bad.write_bytes(bad.read_bytes()[:100])
    with pytest.raises(DatasetProblems, match=str(bad)):
        _run(tmp_path, data_root=stub)
    assert epochs == [] and not (tmp_path / "runs" / "mini" / "train").exists()


# --- bad arguments are refused before any work -------------------------------------------------


@pytest.mark.parametrize("kwargs, message", [
    (dict(seeds=(0, 0, 1)), r"seeds \[0\] given more than once"),
    (dict(seeds=(-1,)), "integers ≥ 0"),
    (dict(models=()), "empty list of models; allowed: A0, A1, W-Net"),
    (dict(sets=("C",)), r"unknown sets \['C'\]; allowed: A, B"),
    (dict(force=["trian"]), "unknown stages to force"),
])
def test_bad_arguments_are_refused_before_any_work(tmp_path, written, kwargs, message):
    with pytest.raises(ValueError, match=message):
        _run(tmp_path, **kwargs)
    assert written == [] and not (tmp_path / "runs").exists()


# --- one run per runs folder ------------------------------------------------------------------


def _hold(runs_dir, held, release):
    with RunsLock(runs_dir):
        held.set()
        release.wait(30)


def test_a_second_concurrent_run_stops_naming_the_first_or_waits(tmp_path, written):
    held, release = CTX.Event(), CTX.Event()
    holder = CTX.Process(target=_hold, args=(tmp_path / "runs" / "mini", held, release))
    holder.start()
    try:
        assert held.wait(20)
        with pytest.raises(RunsLocked, match=f"pid {holder.pid}"):
            _run(tmp_path)
        assert written == []  # refused before the data stage
        releaser = CTX.Process(target=_release_after, args=(release, 1.0))
        releaser.start()
        start = time.monotonic()
        _run(tmp_path, wait=True)
        assert time.monotonic() - start >= 0.9 and written == ["A"]
        releaser.join(10)
    finally:
        release.set()
        holder.join(20)


def _release_after(release, seconds):
    time.sleep(seconds)
    release.set()


def test_the_cli_reports_a_held_runs_folder_without_a_traceback(tmp_path):
    held, release = CTX.Event(), CTX.Event()
    holder = CTX.Process(target=_hold, args=(tmp_path / "runs" / "ci", held, release))
    holder.start()
    try:
        assert held.wait(20)
        proc = subprocess.run([sys.executable, "-m", "rgbdvs", "reproduce", "--scale", "ci", "--quiet",
                               "--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "results")],
                              capture_output=True, text=True, timeout=120,
                              env={**os.environ, "PYTHONPATH": str(TESTS.parent)})
    finally:
        release.set()
        holder.join(20)
    assert proc.returncode == 3 and "Traceback" not in proc.stderr
    assert f"held by another run: pid {holder.pid}" in proc.stderr


# --- checkpoints and the non-finite check -----------------------------------------------------


def test_a_deleted_best_pt_is_rebuilt_from_last_pt(tmp_path, written, epochs):
    _run(tmp_path)
    best = _train_dir(tmp_path) / "best.pt"
    weights = load_checkpoint(best)["model"]
    best.unlink()
    again = _run(tmp_path)
    assert "train/A/A0/seed0" in _ran(again) and len(epochs) == 1  # rebuilt, not retrained
    rebuilt = load_checkpoint(best)["model"]
    assert all(torch.equal(weights[k], rebuilt[k]) for k in weights)


def test_a_truncated_best_pt_is_rebuilt_and_a_truncated_last_pt_is_named(tmp_path, written, epochs):
    _run(tmp_path)
    folder = _train_dir(tmp_path)
    (folder / "best.pt").write_bytes((folder / "best.pt").read_bytes()[:200])
    _run(tmp_path)
    assert load_checkpoint(folder / "best.pt")["epoch"] == 1 and len(epochs) == 1
    (folder / "last.pt").write_bytes((folder / "last.pt").read_bytes()[:200])
    plan = reproduce.make_plan(MINI, seeds=None, models=("A0",), sets=("A",), device="cpu", out=tmp_path,
                               runs=tmp_path, data_root=None, progress=False)
    with pytest.raises(ValueError, match=f"could not read checkpoint {folder / 'last.pt'}"):
        rgbdvs.train.train(plan.train_config("A0", 0), RandomSamples(4), RandomSamples(2), folder)
    (folder / "best.pt").write_bytes(b"")
    with pytest.raises(ValueError, match=f"{folder / 'best.pt'}"):
        load_checkpoint(folder / "best.pt")


class DeepLinear(nn.Module):
    """Six 1×1 convs with no activation between: at lr=1000 the weights overflow within two epochs."""

    def __init__(self) -> None:
        super().__init__()
        self.body = nn.Sequential(*[nn.Conv2d(5 if i == 0 else 4, 4, 1) for i in range(6)])
        self.depth, self.seg = nn.Conv2d(4, 1, 1), nn.Conv2d(4, 6, 1)

    def forward(self, inputs):
        x = torch.cat([inputs["rgb"], inputs["dvs"]], dim=2)
        b, v = x.shape[:2]
        h = self.body(x.flatten(0, 1))  # (B·V, 4, H, W)
        return {"depth": torch.relu(self.depth(h)).unflatten(0, (b, v)),
                "seg": torch.sigmoid(self.seg(h)).unflatten(0, (b, v))}


def test_lr_1000_stops_on_the_non_finite_output_not_on_torchs_bce_range_error(tmp_path, monkeypatch):
    monkeypatch.setitem(MODEL_REGISTRY, "deep", DeepLinear)
    config = tiny_config(model="deep", lr=1000.0, max_epochs=3)
    with pytest.raises(RuntimeError, match=r"non-finite model output '(depth|seg)'.* at epoch \d+, batch \d+, "
                                           r"lr=1000;") as caught:
        rgbdvs.train.train(config, RandomSamples(8), RandomSamples(4), tmp_path)
    assert "between 0 and 1" not in str(caught.value)
    assert load_checkpoint(tmp_path / "last.pt")["epoch"] >= 1  # the last good epoch is kept

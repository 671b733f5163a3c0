"""A training run and its checkpoints under faults, through the train verb as the workflow's train
rule calls it (``pipeline.Machine``): a deleted or truncated best.pt is rebuilt from last.pt
without an epoch, a truncated last.pt is named, a diverging run stops on its non-finite output;
the float16 checkpoint a run is committed with; and a given data root in the authors' layout
(``python -m rgbdvs data --given``) checked and keyed by its content before anything trains on it.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest
import torch
from pipeline import Machine, verb
from standins import TINY, RandomSamples, TinyNet, install_models, install_scales, tiny_config
from torch import nn

import rgbdvs.train
from rgbdvs import committed
from rgbdvs.__main__ import main
from rgbdvs.checkpoint import (build_checkpoint, load_checkpoint, load_compact, model_from_checkpoint,
                               save_checkpoint, save_compact, sha256_of)
from rgbdvs.cli import commit as commit_verb
from rgbdvs.cli import data as data_verb
from rgbdvs.cli import evaluate as evaluate_verb
from rgbdvs.cli import train as train_verb
from rgbdvs.models import MODEL_REGISTRY
from rgbdvs.runs import RunTag

STUB = Path(__file__).resolve().parents[1] / "data_stub"
TAG = RunTag("A", "A0", 0)


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    """A machine's folder holding set A of TINY and TAG trained on it to the end (2 epochs)."""
    with pytest.MonkeyPatch.context() as mp:
        install_models(mp)
        install_scales(mp)
        one = Machine(tmp_path_factory.mktemp("trained"), TINY)
        one.write_data(TAG.set)
        one.train(TAG)
    return one.root


@pytest.fixture
def machine(trained, tmp_path, tiny_models) -> Machine:
    """A copy of ``trained`` to damage."""
    shutil.copytree(trained / "runs", tmp_path / "runs")
    return Machine(tmp_path, TINY)


@pytest.fixture
def epochs(monkeypatch) -> list:
    """One entry per training epoch run."""
    count, real = [], rgbdvs.train._train_epoch
    monkeypatch.setattr(rgbdvs.train, "_train_epoch", lambda *a, **k: (count.append(1), real(*a, **k))[1])
    return count


# --- best.pt and last.pt ----------------------------------------------------------------------


@pytest.mark.parametrize("damage", ["delete", "truncate"])
def test_a_lost_best_pt_is_rebuilt_from_last_pt_without_an_epoch(machine, epochs, damage):
    best = machine.train_dir(TAG) / "best.pt"
    kept = load_checkpoint(best)
    best.unlink() if damage == "delete" else best.write_bytes(best.read_bytes()[:200])
    machine.train(TAG)
    assert epochs == []  # the finished run resumed: rebuilt, not retrained
    rebuilt = load_checkpoint(best)
    assert (rebuilt["epoch"], rebuilt["val_tm"]) == (kept["epoch"], kept["val_tm"])
    assert all(torch.equal(kept["model"][k], rebuilt["model"][k]) for k in kept["model"])


def test_a_truncated_last_pt_or_best_pt_is_named(machine, epochs):
    folder = machine.train_dir(TAG)
    (folder / "last.pt").write_bytes((folder / "last.pt").read_bytes()[:200])
    with pytest.raises(ValueError, match=re.escape(f"could not read checkpoint {folder / 'last.pt'}")):
        machine.train(TAG)
    assert epochs == []
    (folder / "best.pt").write_bytes(b"")
    with pytest.raises(ValueError, match=re.escape(str(folder / "best.pt"))):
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


def test_a_compact_checkpoint_rebuilds_a_float32_model_close_to_the_full_one(tmp_path, monkeypatch):
    torch.manual_seed(0)
    model = TinyNet(hidden=64).eval()
    monkeypatch.setitem(MODEL_REGISTRY, "tiny-compact", lambda: TinyNet(hidden=64))
    full = build_checkpoint(model, {"model": "tiny-compact"}, epoch=3, val_tm=0.5)
    save_checkpoint(full, tmp_path / "best.pt")
    digest = save_compact(full, tmp_path / "best.compact.pt", metadata={"tag": "A_A1_seed0"})
    assert digest == sha256_of(tmp_path / "best.compact.pt")
    compact = load_compact(tmp_path / "best.compact.pt")
    rebuilt = model_from_checkpoint(compact)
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
    with pytest.raises(ValueError, match=re.escape(str(tmp_path / "best.compact.pt"))):
        load_compact(tmp_path / "best.compact.pt")


# --- a given data root in the authors' layout --------------------------------------------------


def given(root: Path, set_name: str, out: Path) -> dict:
    """The workflow's data job for a given root: the set checked, its key written beside ``out``."""
    verb(data_verb, ["--scale", TINY.name, "--set", set_name, "--given", str(root), "--out", str(out)])
    return json.loads(data_verb.key_path(out).read_text())


def test_one_root_holding_both_sets_is_keyed_by_content_and_trained_on_as_it_is(tmp_path, tiny_models):
    """Both sets in one root, as in the authors' release: each keyed by its own files, nothing
    generated; a run on set B trains, tests and commits with its set's key."""
    data = tmp_path / "runs" / "tiny" / "data"
    keys = {s: given(STUB, s, data / s) for s in ("A", "B")}
    assert {s: set(k) for s, k in keys.items()} == {"A": {"set", "fingerprint"}, "B": {"set", "fingerprint"}}
    assert keys["A"]["fingerprint"] != keys["B"]["fingerprint"] and not data.joinpath("A").exists()
    tag, run, evals, results = RunTag("B", "A0", 0), tmp_path / "run", tmp_path / "eval", tmp_path / "results"
    verb(train_verb, ["--scale", "tiny", "--model", "A0", "--set", "B", "--device", "cpu", "--data", str(STUB),
                      "--out", str(run), "--quiet"])
    verb(evaluate_verb, ["--scale", "tiny", "--run", str(tag), "--checkpoint", str(run / "best.pt"),
                         "--data", str(STUB), "--out", str(evals), "--device", "cpu", "--quiet"])
    verb(commit_verb, ["--scale", "tiny", "--run", str(tag), "--train-dir", str(run), "--eval-dir", str(evals),
                       "--results", str(results), "--device", "cpu", "--data-key", str(data_verb.key_path(data / "B"))])
    manifest = json.loads((results / "runs" / str(tag) / committed.MANIFEST).read_text())
    assert manifest["key"]["data"] == keys["B"] and manifest["epochs"] == TINY.max_epochs
    assert not data.joinpath("B").exists()


def test_a_key_of_another_set_is_refused_by_commit(tmp_path, tiny_models, capsys):
    key = data_verb.key_path(tmp_path / "A")
    given(STUB, "A", tmp_path / "A")
    assert main(["commit", "--scale", "tiny", "--run", "B_A0_seed0", "--train-dir", str(tmp_path / "none"),
                 "--eval-dir", str(tmp_path / "none"), "--results", str(tmp_path / "results"),
                 "--data-key", str(key)]) == 2
    assert f"--data-key {key} is not a given set B's key (set 'A'" in capsys.readouterr().err
    assert not (tmp_path / "results").exists()


def test_a_bad_test_file_in_a_given_root_stops_the_data_job_naming_it(tmp_path, tiny_models, capsys):
    stub = shutil.copytree(STUB, tmp_path / "stub")
    bad = stub / "TeSet" / "rgb_f" / "2000000.png"  # set A's test split (Te2)
    bad.write_bytes(bad.read_bytes()[:100])
    out = tmp_path / "runs" / "tiny" / "data" / "A"
    assert main(["data", "--scale", "tiny", "--set", "A", "--given", str(stub), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "1 bad dataset file(s)" in err and f"{bad}: truncated PNG" in err
    assert not data_verb.key_path(out).exists()  # no key: no job that reads the set can start


def test_a_replaced_file_in_a_given_root_changes_its_key_and_the_runs(tmp_path, tiny_models):
    stub = shutil.copytree(STUB, tmp_path / "stub")
    before = given(stub, "A", tmp_path / "A")
    depth = stub / "TrSet" / "depth_f"
    shutil.copyfile(depth / "1000001.png", depth / "1000000.png")  # a valid file of set A, other content
    after = given(stub, "A", tmp_path / "A")
    assert after["fingerprint"] != before["fingerprint"]
    run_keys = [committed.key_hash(committed.run_key(TINY, TAG, "fp32", fingerprint=key["fingerprint"]))
                for key in (before, after)]
    assert run_keys[0] != run_keys[1]

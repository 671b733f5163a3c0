"""No loader runs code from a file: a crafted pickle (an object whose ``__reduce__`` calls
``os.system``) is refused by every reader of weights, resume states and per-run scores, nothing in
it runs, and a reader of weights or states names the file. What the package saves reads back with
``weights_only=True``, the committed checkpoints under results/ included.
"""

from __future__ import annotations

import json
import os
import pickle
from pathlib import Path

import numpy as np
import pytest
import torch
from pipeline import Machine
from standins import TINY, RandomSamples, install_models, install_scales, tiny_config
from test_authors import WIDTHS, AuthorsNet, randomized

from rgbdvs.__main__ import main
from rgbdvs.checkpoint import load_checkpoint, load_compact, read_torch_file
from rgbdvs.models.authors import load_authors_checkpoint
from rgbdvs.runs import RunTag

ROOT = Path(__file__).resolve().parents[1]
STUB = ROOT / "data_stub"


class Payload:
    """Unpickled by a plain ``pickle``/``torch.load(weights_only=False)``, it creates ``marker``."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def crafted(path: Path, marker: Path, *, authors: bool = False) -> Path:
    """A checkpoint-shaped file with the payload inside: the authors' keys, or an rgbdvs checkpoint."""
    if authors:
        obj = {"conv0_0_bgr_f.conv1.weight": Payload(marker), "conv_neck.conv1.weight": torch.zeros(1)}
    else:
        obj = {"model": {"w": Payload(marker)}, "config": {"model": "A0"}, "epoch": 1, "val_tm": 0.5,
               "format": "rgbdvs-compact-1"}
    torch.save(obj, path)
    return path


def test_the_payload_does_run_under_a_plain_load(tmp_path):
    """The check of the checks: this file runs its payload under a plain torch.load (weights_only=False)."""
    marker = tmp_path / "PWNED"
    torch.load(crafted(tmp_path / "e.pt", marker), weights_only=False)
    assert marker.exists()


LOADERS = {
    "read_torch_file": lambda path: read_torch_file(path),
    "load_checkpoint": lambda path: load_checkpoint(path),
    "load_compact": lambda path: load_compact(path),
    "authors": lambda path: load_authors_checkpoint(path),
}


@pytest.mark.parametrize("authors", [False, True], ids=["rgbdvs-keys", "authors-keys"])
@pytest.mark.parametrize("loader", sorted(LOADERS))
def test_every_loader_refuses_a_crafted_file_naming_it(tmp_path, loader, authors):
    marker = tmp_path / "PWNED"
    path = crafted(tmp_path / "weights.pt", marker, authors=authors)
    with pytest.raises(ValueError, match=f"refused .*{path}.*nothing in it was run"):
        LOADERS[loader](path)
    assert not marker.exists()


@pytest.mark.parametrize("authors", [False, True], ids=["rgbdvs-keys", "authors-keys"])
def test_predict_refuses_a_crafted_checkpoint_without_a_traceback(tmp_path, capsys, authors):
    marker = tmp_path / "PWNED"
    path = crafted(tmp_path / "e.pth", marker, authors=authors)
    assert main(["predict", "--checkpoint", str(path), "--data", str(STUB), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"python -m rgbdvs predict: refused checkpoint {path}") and "posix.system" in err
    assert not marker.exists() and not (tmp_path / "o").exists()


def test_train_refuses_to_resume_from_a_crafted_last_pt(tmp_path, tiny_model):
    marker = tmp_path / "PWNED"
    crafted(tmp_path / "last.pt", marker)
    with pytest.raises(ValueError, match=f"refused checkpoint {tmp_path / 'last.pt'}"):
        import rgbdvs.train

        rgbdvs.train.train(tiny_config(max_epochs=1), RandomSamples(4), RandomSamples(2), tmp_path)
    assert not marker.exists()


def test_a_resume_state_holds_only_plain_types_and_resumes_bit_exact(tmp_path, tiny_model):
    import rgbdvs.train

    config = tiny_config(max_epochs=2)
    rgbdvs.train.train(tiny_config(max_epochs=1), RandomSamples(8), RandomSamples(4), tmp_path / "cut")
    state = torch.load(tmp_path / "cut" / "last.pt", weights_only=True)  # no global allowed at all
    assert isinstance(state["rng"]["numpy"][1], list) and len(state["rng"]["numpy"][1]) == 624
    cut = rgbdvs.train.train(config, RandomSamples(8), RandomSamples(4), tmp_path / "cut")
    whole = rgbdvs.train.train(config, RandomSamples(8), RandomSamples(4), tmp_path / "whole")
    ours, theirs = (load_checkpoint(r.best_checkpoint)["model"] for r in (cut, whole))
    assert all(torch.equal(ours[k], theirs[k]) for k in theirs)


def test_a_resume_state_with_numpys_array_resumes(tmp_path, tiny_model):
    """A resume state that holds numpy's MT19937 key as a uint32 array resumes, and the resumed run
    equals one resumed from the plain-number state (the same random state)."""
    import rgbdvs.train

    config = tiny_config(max_epochs=2)
    for name in ("old", "new"):
        rgbdvs.train.train(tiny_config(max_epochs=1), RandomSamples(8), RandomSamples(4), tmp_path / name)
    old = torch.load(tmp_path / "old" / "last.pt", weights_only=True)
    key_name, key, *rest = old["rng"]["numpy"]
    old["rng"]["numpy"] = (key_name, np.asarray(key, dtype=np.uint32), *rest)
    torch.save(old, tmp_path / "old" / "last.pt")
    with pytest.raises(pickle.UnpicklingError):  # it does need the allowance
        torch.load(tmp_path / "old" / "last.pt", weights_only=True)
    results = [rgbdvs.train.train(config, RandomSamples(8), RandomSamples(4), tmp_path / n) for n in ("old", "new")]
    ours, theirs = (load_checkpoint(r.best_checkpoint)["model"] for r in results)
    assert all(torch.equal(ours[k], theirs[k]) for k in theirs)


def test_every_committed_checkpoint_loads_with_weights_only_unchanged():
    paths = sorted((ROOT / "results").rglob("*.pt"))
    assert paths, "no committed checkpoint found under results/"
    for path in paths:
        if path.parent.parent.name == "partial":  # an unfinished run's resume state (rgbdvs.partial)
            from rgbdvs.checkpoint import safe_torch_load, sha256_of

            state = safe_torch_load(path, path, "partial state")
            assert state["log"] and sha256_of(path) == json.loads((path.parent / "partial.json").read_text())["sha256"]
            continue
        compact = torch.load(path, map_location="cpu", weights_only=True)  # plain torch, no allowance
        assert compact["format"] == "rgbdvs-compact-1" and compact["model"], path
        manifest = path.parent / "manifest.json"
        if manifest.is_file():
            from rgbdvs.checkpoint import sha256_of

            assert sha256_of(path) == json.loads(manifest.read_text())["files"][path.name]["sha256"], path


def test_the_notebooks_figure4_loader_refuses_a_crafted_compact_file(tmp_path):
    from rgbdvs.analysis.figures import figure4_from_committed

    results = tmp_path / "ci"
    run = results / "runs" / "A_A0_seed0"
    run.mkdir(parents=True)
    (run / "manifest.json").write_text("{}")
    marker = tmp_path / "PWNED"
    crafted(run / "best.compact.pt", marker)
    (results / "figure4_samples.json").write_text(json.dumps({"test A": {"set": "A", "index": 0}}))
    with pytest.raises(ValueError, match=f"refused compact checkpoint {run / 'best.compact.pt'}"):
        figure4_from_committed(results)
    assert not marker.exists()


def test_the_authors_loader_refuses_wrong_rank_and_nan_weights_naming_the_file(tmp_path):
    state = randomized(AuthorsNet(dvs=False, widths=WIDTHS), seed=3).state_dict()
    path = tmp_path / "model_weights.pth"
    flat = dict(state, **{"conv1_0_bgr_l.conv2.weight": state["conv1_0_bgr_l.conv2.weight"].flatten()})
    torch.save(flat, path)
    with pytest.raises(ValueError, match=rf"{path}: conv1_0_bgr_l\.conv2\.weight has shape \(\d+,\) \(1-D\), "
                                         r"expected a 4-D tensor"):
        load_authors_checkpoint(path)
    nan = dict(state)
    nan["conv_neck.bn2.running_var"] = nan["conv_neck.bn2.running_var"].clone()
    nan["conv_neck.bn2.running_var"][0] = float("nan")
    torch.save(nan, path)
    with pytest.raises(ValueError, match=rf"{path}: conv_neck\.bn2\.running_var holds 1 non-finite value"):
        load_authors_checkpoint(path)
    torch.save(state, path)
    assert load_authors_checkpoint(path).modalities == ("rgb",)  # the same file, intact, loads


# --- states handed between machines, and per-run scores -----------------------------------------

def _cut_after_one_epoch(root: Path, monkeypatch, data: Path):
    """test_partial's set-up: its stand-ins, and a run cut after its first epoch on machine ``root``;
    returns the machine, the epochs counter and the cut (clear both to let a run finish)."""
    import test_partial as tp

    install_models(monkeypatch)
    install_scales(monkeypatch, tp.THREE)
    count, cut = [], [1]
    real = tp.rgbdvs.train._train_epoch

    def counting(*args, **kwargs):
        if cut and len(count) == cut[0]:
            raise tp.Interrupted("cut")
        count.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(tp.rgbdvs.train, "_train_epoch", counting)
    one = tp.machine(root, data)
    with pytest.raises(tp.Interrupted):
        one.train(tp.TAG)
    return one, count, cut


@pytest.fixture(scope="module")
def partial_data(tmp_path_factory) -> Path:
    import test_partial as tp

    root = tmp_path_factory.mktemp("data") / "A"
    tp.data_verb.write_set(tp.THREE, "A", root)
    return root


def test_a_crafted_partial_state_is_refused_by_save_and_by_adopt(tmp_path, monkeypatch, capsys, partial_data):
    import test_partial as tp

    one, count, cut = _cut_after_one_epoch(tmp_path / "one", monkeypatch, partial_data)
    (saved,) = tp._save(one)
    marker = tmp_path / "PWNED"
    # save-partial reads the run's last.pt: refused
    state = one.train_dir(tp.TAG) / "last.pt"
    good = state.read_bytes()
    crafted(state, marker)
    with pytest.raises(ValueError, match=f"refused resume state {state}"):
        tp._save(one)
    state.write_bytes(good)
    # a committed partial state with a matching sha256 is named and not adopted
    two = tp.machine(tmp_path / "two", partial_data, results_of=one)
    folder = two.results / "partial" / str(tp.TAG)
    crafted(folder / "last.pt", marker)
    record = json.loads((folder / "partial.json").read_text())
    from rgbdvs.checkpoint import sha256_of

    record["sha256"] = sha256_of(folder / "last.pt")
    (folder / "partial.json").write_text(json.dumps(record))
    cut.clear()
    count.clear()
    capsys.readouterr()
    two.train(tp.TAG)
    out = capsys.readouterr().out
    assert f"refused partial state {folder / 'last.pt'}" in out and "training from scratch" in out
    assert len(count) == 3 and not marker.exists()


def test_an_unreadable_partial_json_is_named_and_not_used(tmp_path, monkeypatch, capsys, partial_data):
    import test_partial as tp

    one, count, cut = _cut_after_one_epoch(tmp_path / "one", monkeypatch, partial_data)
    (saved,) = tp._save(one)
    two = tp.machine(tmp_path / "two", partial_data, results_of=one)
    record = two.results / "partial" / str(tp.TAG) / "partial.json"
    record.write_text('{"format": "rgbdvs-partial-run-2", "epochs": ')
    cut.clear()
    count.clear()
    capsys.readouterr()
    two.train(tp.TAG)
    out = capsys.readouterr().out
    assert f"{record} is unreadable" in out and "training from scratch" in out and len(count) == 3


def test_a_crafted_per_run_scores_file_is_not_loaded(tmp_path, tiny_models, capsys):
    """A run's DVS ablation is kept as CSV files (``ablation_outputs``), read as text: a pickle put
    in their place is an error, and nothing in it runs."""
    tag = RunTag("A", "A1", 0)
    machine = Machine(tmp_path, TINY)
    machine.run_scale([tag], aggregates=())
    results = str(machine.results)
    table = ["ablate", "table", "--scale", TINY.name, "--results", results, "--runs", str(tag)]
    assert main(["ablate", "run", "--scale", TINY.name, "--results", results, "--run", str(tag),
                 "--data", str(machine.data("A")), "--quiet"]) == 0
    assert main(table) == 0
    scores = machine.results / "ablation" / str(tag) / "intact_per_sample.csv"
    intact, ablation = scores.read_bytes(), (machine.results / "ablation.csv").read_bytes()
    marker = tmp_path / "PWNED"
    scores.write_bytes(pickle.dumps(Payload(marker)))
    capsys.readouterr()
    assert main(table) == 2
    assert capsys.readouterr().err.startswith("python -m rgbdvs ablate: ")
    assert not marker.exists() and (machine.results / "ablation.csv").read_bytes() == ablation
    scores.write_bytes(intact)
    assert main(table) == 0 and (machine.results / "ablation.csv").read_bytes() == ablation


def test_a_crafted_sweep_scores_file_is_not_loaded(tmp_path, capsys):
    """A run's sweep scores are one CSV file, read as text: a pickle in its place is an error."""
    marker, runs = tmp_path / "PWNED", ["A_A0_seed0", "A_A1_seed0"]
    (tmp_path / "sweep" / "eval").mkdir(parents=True)
    for tag in runs:
        (tmp_path / "sweep" / "eval" / f"{tag}_per_sample.csv").write_bytes(pickle.dumps(Payload(marker)))
    assert main(["sweep", "pair", "--scale", "ci", "--set", "A", "--results", str(tmp_path), "--runs", *runs]) == 2
    assert capsys.readouterr().err.startswith("python -m rgbdvs sweep: ")
    assert not marker.exists() and not list((tmp_path / "sweep").glob("*.*"))  # no table written

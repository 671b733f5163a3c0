"""No loader runs code from a file: a crafted pickle (an object whose ``__reduce__`` calls
``os.system``) is refused by every reader of weights, resume states and caches, nothing in it runs,
and the refusal names the file. What the package saves reads back with ``weights_only=True``, the
committed checkpoints under results/ included.
"""

from __future__ import annotations

import json
import os
import pickle
from pathlib import Path

import numpy as np
import pytest
import torch
from standins import RandomSamples, tiny_config
from test_authors import WIDTHS, AuthorsNet, randomized

from test_reproduce import stand_ins  # noqa: F401 (fixture)

from rgbdvs.__main__ import main
from rgbdvs.checkpoint import load_checkpoint, load_compact, read_torch_file
from rgbdvs.models.authors import load_authors_checkpoint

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


# --- states handed between machines, and the per-run scores cache --------------------------------

def _cut_after_one_epoch(root: Path, monkeypatch, data: Path) -> tuple[list, list]:
    """test_partial's set-up: its stand-ins, and a run cut after its first epoch under ``root``;
    returns the epochs counter and the cut (clear both to let a run finish)."""
    import test_partial as tp

    tp.install_stand_ins(monkeypatch.setitem)
    count, cut = [], [1]
    real = tp.rgbdvs.train._train_epoch

    def counting(*args, **kwargs):
        if cut and len(count) == cut[0]:
            raise tp.Interrupted("cut")
        count.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(tp.rgbdvs.train, "_train_epoch", counting)
    with pytest.raises(tp.Interrupted):
        tp._train(root, data)
    return count, cut


@pytest.fixture(scope="module")
def partial_data(tmp_path_factory) -> Path:
    import test_partial as tp

    root = tmp_path_factory.mktemp("data") / "A"
    tp.data_verb.write_set(tp.THREE, "A", root)
    return root


def test_a_crafted_partial_state_is_refused_by_save_and_by_adopt(tmp_path, monkeypatch, capsys, partial_data):
    import test_partial as tp

    one = tmp_path / "one"
    count, cut = _cut_after_one_epoch(one, monkeypatch, partial_data)
    (saved,) = tp._save(one)
    marker = tmp_path / "PWNED"
    # save-partial reads the run's last.pt: refused
    state = tp._train_dir(one) / "last.pt"
    good = state.read_bytes()
    crafted(state, marker)
    with pytest.raises(ValueError, match=f"refused resume state {state}"):
        tp._save(one)
    state.write_bytes(good)
    # a committed partial state with a matching sha256 is named and not adopted
    two = tp._fresh_machine(one, tmp_path / "two")
    folder = two / "results" / "mini3" / "partial" / str(tp.TAG)
    crafted(folder / "last.pt", marker)
    record = json.loads((folder / "partial.json").read_text())
    from rgbdvs.checkpoint import sha256_of

    record["sha256"] = sha256_of(folder / "last.pt")
    (folder / "partial.json").write_text(json.dumps(record))
    cut.clear()
    count.clear()
    capsys.readouterr()
    tp._train(two, partial_data)
    out = capsys.readouterr().out
    assert f"refused partial state {folder / 'last.pt'}" in out and "training from scratch" in out
    assert len(count) == 3 and not marker.exists()


def test_an_unreadable_partial_json_is_named_and_not_used(tmp_path, monkeypatch, capsys, partial_data):
    import test_partial as tp

    count, cut = _cut_after_one_epoch(tmp_path / "one", monkeypatch, partial_data)
    (saved,) = tp._save(tmp_path / "one")
    two = tp._fresh_machine(tmp_path / "one", tmp_path / "two")
    record = two / "results" / "mini3" / "partial" / str(tp.TAG) / "partial.json"
    record.write_text('{"format": "rgbdvs-partial-run-2", "epochs": ')
    cut.clear()
    count.clear()
    capsys.readouterr()
    tp._train(two, partial_data)
    out = capsys.readouterr().out
    assert f"{record} is unreadable" in out and "training from scratch" in out and len(count) == 3


def _ablation(root: Path):
    from rgbdvs import reproduce
    from test_reproduce import TINY

    return reproduce.run(TINY, out=root / "results", runs=root / "runs", device="cpu", progress=False, verbose=True,
                         command=["test"], models=("A1",), sets=("A",), stages=["ablation"])


def test_a_crafted_per_run_scores_file_is_not_loaded_and_is_computed_again(tmp_path, stand_ins, capsys):
    _ablation(tmp_path)
    out, runs = tmp_path / "results" / "tiny", tmp_path / "runs" / "tiny"
    (scores,) = (runs / "per_run" / "ablation").glob("*.pkl")
    intact = (out / "ablation.csv").read_bytes()

    def rerun() -> str:  # the stage runs again (no stamp, no record, no output) and meets the cache
        for stale in (out / "ablation.csv", out / "stages" / "ablation.json", runs / "stages" / "ablation.json"):
            stale.unlink(missing_ok=True)
        capsys.readouterr()
        _ablation(tmp_path)
        return capsys.readouterr().out

    marker = tmp_path / "PWNED"
    scores.write_bytes(pickle.dumps(Payload(marker)))
    said = rerun()
    assert f"{scores} names posix.system" in said and "computing A_A1_seed0's scores again" in said
    assert not marker.exists() and (out / "ablation.csv").read_bytes() == intact
    assert "A_A1_seed0's scores from per_run" in rerun()  # the file written again is one the cache reads
    assert (out / "ablation.csv").read_bytes() == intact

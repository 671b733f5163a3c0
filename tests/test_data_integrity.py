"""What the data verb vouches for, and what a reader of a data set refuses.

A generated set with a sample that does not match its journal has that sample alone regenerated before
its key is written again; the index reader refuses YAML aliases and quotes only a bounded prefix of
a bad value; an unreadable file (a symlink loop) is a named problem, not a crash; a ``--data`` (or
``--given``) that is not a folder is an input error naming it.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from pipeline import Machine
from standins import install_scales

from rgbdvs.__main__ import main
from rgbdvs.cli.data import key_path
from rgbdvs.committed import data_key
from rgbdvs.data import DataFileError, read_index
from rgbdvs.scales import Scale
from rgbdvs.validate import fingerprint_dataset, validate_dataset

ROOT = Path(__file__).resolve().parents[1]
STUB = ROOT / "data_stub"
# The real generator, as small as it goes: one set, 2 + 1 + 1 samples of 8 px.
SMALL = Scale(name="small", image_size=8, sizes={"train": 2, "val": 1, "test": 1}, max_epochs=1, seeds=(0,),
              wnet_width=0.1, wnet_max_epochs=1, batch_size=2, fps_warmup=1, fps_repeats=1, data_workers=0)


def _flip_one_cell(path: Path) -> None:
    """A mask stays a valid 0/1 mask with one cell flipped; size and mtime restored (only ctime shows)."""
    st = path.stat()
    mask = np.load(path)
    mask[0, 0, 0] = 1 - mask[0, 0, 0]
    with open(path, "wb") as f:
        np.save(f, mask)
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert path.stat().st_size == st.st_size


def test_a_damaged_sample_is_regenerated_before_the_set_is_keyed_again(tmp_path, monkeypatch):
    install_scales(monkeypatch, SMALL)
    machine = Machine(tmp_path, SMALL)
    root = machine.write_data("A")
    mask = root / "TrSet" / "segmentation_l_min" / "1000001_8.npy"
    kept = root / "VaSet" / "depth_ri" / "2000000.png"  # another sample's file
    good, kept_time = mask.read_bytes(), kept.stat().st_mtime_ns
    _flip_one_cell(mask)
    assert validate_dataset(root, sets=("A",)) == []  # no check of the file itself can see it
    key_path(root).unlink()
    machine.write_data("A")
    assert mask.read_bytes() == good  # rewritten, not vouched for as it was
    assert kept.stat().st_mtime_ns == kept_time  # the intact samples are kept
    assert json.loads(key_path(root).read_text()) == data_key(SMALL, "A")
    assert key_path(root).stat().st_mtime_ns >= mask.stat().st_mtime_ns  # keyed once the sample is regenerated


def test_write_dataset_keeps_only_samples_that_match_its_journal(tmp_path):
    from rgbdvs.data import journal_path, write_dataset

    root = tmp_path / "set"
    kwargs = dict(sizes={"train": 2, "val": 1, "test": 1}, image_size=8, workers=0, progress=False)
    assert write_dataset(root, "A", **kwargs) == {"train": 2, "val": 1, "test": 1}
    assert journal_path(root).is_file() and not any(p.name.endswith(".jsonl") for p in root.rglob("*"))
    assert write_dataset(root, "A", **kwargs) == {"train": 0, "val": 0, "test": 0}  # all verified: none again
    depth = root / "VaSet" / "depth_ri" / "2000000.png"  # set A validates on town 2
    depth.write_bytes(depth.read_bytes()[:-1] + b"\0")
    assert write_dataset(root, "A", **kwargs) == {"train": 0, "val": 1, "test": 0}  # that sample alone
    journal_path(root).unlink()  # a set without a journal: nothing is taken on trust
    assert write_dataset(root, "A", **kwargs) == {"train": 2, "val": 1, "test": 1}


ALIAS_BOMB = """a0: &a0 ["1000000.png", "1000000.png", "1000000.png", "1000000.png", "1000000.png"]
a1: &a1 [*a0, *a0, *a0, *a0, *a0, *a0, *a0, *a0, *a0]
a2: &a2 [*a1, *a1, *a1, *a1, *a1, *a1, *a1, *a1, *a1]
a3: &a3 [*a2, *a2, *a2, *a2, *a2, *a2, *a2, *a2, *a2]
a4: &a4 [*a3, *a3, *a3, *a3, *a3, *a3, *a3, *a3, *a3]
a5: &a5 [*a4, *a4, *a4, *a4, *a4, *a4, *a4, *a4, *a4]
a6: &a6 [*a5, *a5, *a5, *a5, *a5, *a5, *a5, *a5, *a5]
a7: &a7 [*a6, *a6, *a6, *a6, *a6, *a6, *a6, *a6, *a6]
a8: &a8 [*a7, *a7, *a7, *a7, *a7, *a7, *a7, *a7, *a7]
test_idx: *a8
"""


@pytest.fixture
def stub(tmp_path):
    copy = tmp_path / "stub"
    shutil.copytree(STUB, copy)
    return copy


def test_a_yaml_alias_bomb_is_refused_in_a_short_message(stub):
    yml = stub / "Te2" / "data_infon.yml"
    yml.write_text(ALIAS_BOMB)
    with pytest.raises(DataFileError, match=f"{yml}: uses a YAML anchor 'a0' at line 1") as caught:
        read_index(stub, "Te2")
    assert len(str(caught.value)) < 400
    yml.write_text("test_idx: [&x '1000000.png']\n")  # an anchor alone is refused too
    with pytest.raises(DataFileError, match="anchor 'x'"):
        read_index(stub, "Te2")


@pytest.mark.parametrize("value", ["'" + "x" * 100_000 + "'", "[" + "1, " * 50_000 + "1]"],
                         ids=["long-string", "long-list"])
def test_a_bad_value_is_quoted_by_a_bounded_prefix(stub, value):
    yml = stub / "Te2" / "data_infon.yml"
    yml.write_text(f"test_idx: {value}\n" if value.startswith("'") else f"test_idx: [{value}]\n")
    with pytest.raises(DataFileError) as caught:
        read_index(stub, "Te2")
    message = str(caught.value)
    assert str(yml) in message and "characters)" in message and len(message) < 400


def test_a_symlink_loop_in_a_data_set_is_a_named_problem(stub, tmp_path, capsys):
    looped = stub / "TeSet" / "rgb_f" / "2000000.png"  # set A's test split
    looped.unlink()
    os.symlink(looped, looped)  # a link to itself: ELOOP on every open
    fingerprint_dataset(stub, sets=("A",), cache_dir=tmp_path)  # no raw OSError
    problems = validate_dataset(stub, sets=("A",))
    assert [p.path for p in problems] == [looped] and "Too many levels of symbolic links" in problems[0].what
    out = tmp_path / "given" / "A"
    assert main(["data", "--scale", "ci", "--set", "A", "--given", str(stub), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"python -m rgbdvs data: 1 bad dataset file(s) in {stub}") and not key_path(out).exists()
    assert f"{looped}: could not read image file: Too many levels of symbolic links" in err


RUN = ["--scale", "ci", "--run", "A_A1_seed0", "--checkpoint", "best.pt"]


@pytest.mark.parametrize("verb, argv, problem", [
    ("train", ["--scale", "ci", "--set", "A", "--data", "{path}"], "{path}: dataset root is not a folder"),
    ("evaluate", [*RUN, "--data", "{path}"], "{path}/Te2/data_infon.yml: missing dataset YAML"),
    ("data", ["--scale", "ci", "--set", "A", "--given", "{path}"], "{path}: dataset root is not a folder"),
])
@pytest.mark.parametrize("what", ["missing", "a file"])
def test_data_that_is_not_a_folder_is_an_input_error_naming_it(tmp_path, capsys, verb, argv, problem, what):
    path = tmp_path / "set"
    if what == "a file":
        path.write_text("not a set")
    assert main([verb, *(a.format(path=path) for a in argv), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"python -m rgbdvs {verb}: ") and problem.format(path=path) in err
    assert list(tmp_path.iterdir()) == ([path] if what == "a file" else [])  # nothing written

"""What the data stage vouches for, and what a reader of a data set refuses.

A generated set that fails its stamp's check is regenerated sample by sample before a new stamp is
written; the index reader refuses YAML aliases and quotes only a bounded prefix of a bad value; an
unreadable file (a symlink loop) is a named problem, not a crash; ``--data`` that is not a folder is
a usage error.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rgbdvs import reproduce
from rgbdvs.data import DataFileError, read_index
from rgbdvs.scales import Scale
from rgbdvs.validate import fingerprint_dataset, validate_dataset

ROOT = Path(__file__).resolve().parents[1]
STUB = ROOT / "data_stub"
# The real generator, as small as it goes: one set, 2 + 1 + 1 samples of 8 px.
SMALL = Scale(name="small", image_size=8, sizes={"train": 2, "val": 1, "test": 1}, max_epochs=1, seeds=(0,),
              wnet_width=0.1, wnet_max_epochs=1, batch_size=2, fps_warmup=1, fps_repeats=1, data_workers=0)


def _data_stage(root: Path):
    return reproduce.run(SMALL, out=root / "results", runs=root / "runs", device="cpu", progress=False,
                         verbose=True, command=["test"], models=("A0",), sets=("A",), stages=["data"])


def _flip_one_cell(path: Path) -> None:
    """A mask stays a valid 0/1 mask with one cell flipped; size and mtime restored (only ctime shows)."""
    st = path.stat()
    mask = np.load(path)
    mask[0, 0, 0] = 1 - mask[0, 0, 0]
    with open(path, "wb") as f:
        np.save(f, mask)
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert path.stat().st_size == st.st_size


def test_a_damaged_sample_is_regenerated_before_the_set_is_stamped_again(tmp_path, capsys):
    _data_stage(tmp_path)
    root = tmp_path / "runs" / "small" / "data" / "A"
    mask = root / "TrSet" / "segmentation_l_min" / "1000001_8.npy"
    good = mask.read_bytes()
    _flip_one_cell(mask)
    assert validate_dataset(root, sets=("A",)) == []  # no check of the file itself can see it
    capsys.readouterr()
    _data_stage(tmp_path)
    said = capsys.readouterr().out
    assert f"{root} is not what its stamp records; running the stage again" in said
    assert mask.read_bytes() == good  # rewritten, not vouched for as it was
    again = _data_stage(tmp_path)
    assert [r.cached for r in again.stages] == [True]
    stamp = json.loads((tmp_path / "runs" / "small" / "stages" / "data__A.json").read_text())
    assert stamp["outputs"][str(root)]["files"]["TrSet/segmentation_l_min/1000001_8.npy"]["size"] == len(good)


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


def test_a_symlink_loop_in_a_data_set_is_a_named_problem(stub, tmp_path):
    looped = stub / "TeSet" / "rgb_f" / "2000000.png"  # set A's test split
    looped.unlink()
    os.symlink(looped, looped)  # a link to itself: ELOOP on every open
    fingerprint_dataset(stub, sets=("A",), cache_dir=tmp_path)  # no raw OSError
    problems = validate_dataset(stub, sets=("A",))
    assert [p.path for p in problems] == [looped] and "Too many levels of symbolic links" in problems[0].what
    proc = subprocess.run([sys.executable, "-m", "rgbdvs", "reproduce", "--scale", "ci", "--sets", "A", "--quiet",
                           "--data", str(stub), "--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert f"{looped}: could not read image file: Too many levels of symbolic links" in proc.stderr


def test_reproduce_data_that_is_not_a_folder_is_a_usage_error(tmp_path, capsys):
    from rgbdvs.__main__ import main

    with pytest.raises(SystemExit) as exit_:
        main(["reproduce", "--scale", "ci", "--data", str(tmp_path / "nonexistent"), "--runs", str(tmp_path / "r"),
              "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and "usage: python -m rgbdvs reproduce" in err
    assert f"--data {tmp_path / 'nonexistent'}: no such folder" in err

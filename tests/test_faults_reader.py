"""Reader faults, each reproduced on a copy of data_stub with one file corrupted.

Each case asserts that both the reader (AuthorsLayoutDataset) and validate_dataset refuse it and
name the bad file; that validate_dataset reports that file and nothing else; and, where the
fault would otherwise load silently, what the message says.
"""

import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from rgbdvs.data import AuthorsLayoutDataset, DataFileError, MissingDataFile
from rgbdvs.validate import DatasetProblems, raise_if_problems, validate_dataset

STUB = Path(__file__).resolve().parents[1] / "data_stub"
FOLDER, FID, STEM, S = "Te1", "1000001.png", "1000001", 64  # set B's test split, its 2nd sample
INDEX = 1


@pytest.fixture
def root(tmp_path):
    copy = tmp_path / "data"
    shutil.copytree(STUB, copy)
    return copy


def _png(root, sensor, suffix="f"):
    return root / "TeSet" / f"{sensor}_{suffix}" / FID


def _mask(root, suffix="f"):
    return root / "TeSet" / f"segmentation_{suffix}_min" / f"{STEM}_{S}.npy"


def _edit_yaml(root, edit):
    path = root / FOLDER / "data_infon.yml"
    info = yaml.safe_load(path.read_text())
    edit(info)
    path.write_text(yaml.safe_dump(info, sort_keys=False))
    return path


def depth_16bit(root):
    """A 16-bit depth PNG: /255 would give depth up to 257 instead of 0..1."""
    path = _png(root, "depth", "l")
    gray = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(path), gray.astype(np.uint16) * 257)
    return path, "16-bit PNG, expected 8-bit"


def depth_carla_raw(root):
    """CARLA's raw depth: metres/1000 over 24 bits, R least significant (BGR on disk)."""
    path = _png(root, "depth", "ri")
    gray = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    metres = 1000.0 * np.exp((gray / 255.0 - 1.0) * 5.70378)  # inverse of CARLA's log-depth gray
    code = np.round(metres / 1000 * (256 ** 3 - 1)).astype(np.int64)
    r, g, b = code % 256, code // 256 % 256, code // 65536
    cv2.imwrite(str(path), np.stack([b, g, r], axis=-1).astype(np.uint8))
    return path, "3-channel depth PNG: looks like CARLA's raw depth encoding"


def mask_0_255(root):
    path = _mask(root, "r")
    np.save(path, np.load(path) * np.uint8(255))
    return path, r"values other than 0 and 1: 255 .*divide it by 255"


def mask_wrong_size(root):
    path = _mask(root, "l")
    np.save(path, np.load(path)[:, ::2, ::2])
    return path, r"shape \(6, 32, 32\), expected \(6, 64, 64\)"


def png_wrong_size(root):
    path = _png(root, "rgb", "r")
    cv2.imwrite(str(path), cv2.resize(cv2.imread(str(path)), (S, S // 2)))
    return path, "rgb image is 32×64 \\(H×W\\), expected 64×64"


def png_truncated(root):
    path = _png(root, "dvs", "f")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path, "truncated PNG"


def png_missing(root):
    path = _png(root, "rgb", "l")
    path.unlink()
    return path, "missing image file"


FILE_FAULTS = [depth_16bit, depth_carla_raw, mask_0_255, mask_wrong_size, png_wrong_size, png_truncated,
               png_missing]


@pytest.mark.parametrize("fault", FILE_FAULTS, ids=lambda f: f.__name__)
@pytest.mark.parametrize("decode", [True, False], ids=["decode", "header"])
def test_file_fault_is_named_by_reader_and_validator(root, fault, decode):
    bad, match = fault(root)
    ds = AuthorsLayoutDataset(root, FOLDER)
    ds[0]  # the other sample is untouched and still reads
    with pytest.raises(DataFileError, match=match) as err:
        ds[INDEX]
    assert err.value.path == bad and str(bad) in str(err.value)
    problems = validate_dataset(root, decode=decode)
    assert [p.path for p in problems] == [bad], problems
    assert re.search(match, problems[0].what), problems[0].what


def test_missing_png_is_also_a_file_not_found_error(root):
    bad, _ = png_missing(root)
    with pytest.raises(FileNotFoundError, match=str(bad)):
        AuthorsLayoutDataset(root, FOLDER)[INDEX]


def test_yaml_naming_a_missing_sample(root):
    ypath = _edit_yaml(root, lambda info: info["test_idx"].append("1000007.png"))
    ds = AuthorsLayoutDataset(root, FOLDER)
    assert len(ds) == 3
    with pytest.raises(MissingDataFile, match=str(root / "TeSet" / "rgb_f" / "1000007.png")):
        ds[2]
    problems = validate_dataset(root)
    assert [p.path for p in problems] == [ypath]
    assert "test_idx names 1000007.png, but none of its 16 files exist" in problems[0].what


def test_empty_test_idx(root):
    ypath = _edit_yaml(root, lambda info: info.update(test_idx=[]))
    with pytest.raises(DataFileError, match="test_idx lists no samples") as err:
        AuthorsLayoutDataset(root, FOLDER)
    assert err.value.path == ypath
    problems = validate_dataset(root)
    assert [p.path for p in problems] == [ypath] and "lists no samples" in problems[0].what


def test_every_fault_at_once_is_reported_in_one_error(root):
    """All file faults in one copy: validate_dataset lists each bad file once, in one error."""
    bad = [fault(root)[0] for fault in FILE_FAULTS]
    ypath = _edit_yaml(root, lambda info: info["test_idx"].append("1000007.png"))
    problems = validate_dataset(root)
    assert sorted(p.path for p in problems) == sorted(bad + [ypath])
    with pytest.raises(DatasetProblems) as err:
        raise_if_problems(problems, root=root)
    message = str(err.value)
    assert message.startswith(f"{len(bad) + 1} bad dataset file(s) in {root}")
    for path in bad + [ypath]:
        assert str(path) in message

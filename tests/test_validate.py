"""validate_dataset's scope and arguments; fingerprint_dataset: content, not names or times."""

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

import rgbdvs.validate as validate
from rgbdvs.validate import (DatasetProblems, Problem, dataset_files, fingerprint_dataset, raise_if_problems,
                             validate_dataset)

STUB = Path(__file__).resolve().parents[1] / "data_stub"


@pytest.fixture
def root(tmp_path):
    copy = tmp_path / "data"
    shutil.copytree(STUB, copy)
    return copy


def test_data_stub_is_clean():
    assert validate_dataset(STUB) == []
    assert validate_dataset(STUB, decode=False, events=True) == []


def test_only_the_named_sets_and_splits_are_checked(root):
    (root / "Te1" / "data_infon.yml").unlink()  # set B's test split
    assert validate_dataset(root, sets=("A",)) == []
    assert validate_dataset(root, sets=("B",), splits=("train", "val")) == []
    problems = validate_dataset(root, sets=("B",))
    assert problems == [Problem(root / "Te1" / "data_infon.yml", "missing dataset YAML")]


def test_bad_arguments_name_what_is_allowed(tmp_path):
    with pytest.raises(ValueError, match=r"unknown or no set name\(s\) \['C'\], expected some of \['A', 'B'\]"):
        validate_dataset(STUB, sets=("A", "C"))
    with pytest.raises(ValueError, match="split"):
        validate_dataset(STUB, splits=())
    assert validate_dataset(tmp_path / "nowhere") == [Problem(tmp_path / "nowhere", "dataset root is not a folder")]


def test_corrupt_image_data_needs_decoding(root):
    """Header-only checks see signature, IHDR and IEND; a damaged IDAT needs decode=True."""
    path = root / "TrSet" / "rgb_f" / "1000000.png"
    data = bytearray(path.read_bytes())
    start = data.index(b"IDAT") + 4
    data[start:start + 64] = bytes(64)  # zero the start of the compressed stream, size unchanged
    path.write_bytes(bytes(data))
    assert validate_dataset(root, decode=False) == []
    problems = validate_dataset(root, decode=True)
    assert [p.path for p in problems] == [path] and "could not decode PNG" in problems[0].what


def test_events_are_checked_only_when_asked(root):
    path = root / "VaSet" / "events_l" / "2000001.npy"
    np.save(path, np.zeros(3, dtype=[("x", "u2"), ("y", "u2")]))  # no t, no polarity
    assert validate_dataset(root) == []
    problems = validate_dataset(root, events=True)
    assert [p.path for p in problems] == [path] and "lacks field" in problems[0].what


def test_raise_if_problems():
    raise_if_problems([])  # nothing to say
    problems = [Problem(Path("a/x.png"), "truncated PNG"), Problem(Path("b/y.npy"), "missing mask file")]
    with pytest.raises(DatasetProblems) as err:
        raise_if_problems(problems)
    assert isinstance(err.value, ValueError) and err.value.problems == problems
    assert str(err.value) == "2 bad dataset file(s):\n  a/x.png: truncated PNG\n  b/y.npy: missing mask file"


# ---- fingerprint -------------------------------------------------------------------------------
@pytest.fixture
def cached(monkeypatch):
    """Cache every digest (files just copied are otherwise "too recent to trust"); count file reads."""
    monkeypatch.setattr(validate, "_RACY_S", -1.0)
    reads = []
    real = validate.file_digest
    monkeypatch.setattr(validate, "file_digest", lambda path: reads.append(path) or real(path))
    return reads


def test_fingerprint_covers_index_tables_and_every_sample_file(root):
    files = dataset_files(root)
    # 6 YAMLs + 6 metadata tables + 12 samples × 4 views × (rgb, dvs, depth, mask, events)
    assert len(files) == 12 + 12 * 4 * 5
    assert all(p.is_file() for p in files)
    assert len(dataset_files(root, sets=("A",), splits=("test",))) == 2 + 2 * 4 * 5


def test_fingerprint_is_of_content_not_place(root, tmp_path):
    other = tmp_path / "elsewhere" / "copy"
    shutil.copytree(STUB, other)
    assert fingerprint_dataset(root) == fingerprint_dataset(other) == fingerprint_dataset(STUB)
    assert fingerprint_dataset(root, sets=("A",)) != fingerprint_dataset(root)


def test_a_same_size_change_with_restored_mtime_changes_the_fingerprint(root, cached, tmp_path):
    cache = tmp_path / "cache"
    first = fingerprint_dataset(root, cache_dir=cache)
    assert len(cached) == len(dataset_files(root))
    cached.clear()
    assert fingerprint_dataset(root, cache_dir=cache) == first and cached == []  # all from the cache: no file read
    path = root / "TeSet" / "segmentation_f_min" / "1000000_64.npy"
    st = path.stat()
    mask = np.load(path)
    mask[0, 0, 0] ^= 1
    np.save(path, mask)
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))  # as cp -p / rsync -t would leave it
    assert path.stat().st_size == st.st_size and path.stat().st_mtime_ns == st.st_mtime_ns
    changed = fingerprint_dataset(root, cache_dir=cache)
    assert changed != first and cached == [path.resolve()]  # only the changed file was read again
    assert changed == fingerprint_dataset(root)
    mask[0, 0, 0] ^= 1
    np.save(path, mask)
    assert fingerprint_dataset(root, cache_dir=cache) == first


def test_yaml_and_missing_files_change_the_fingerprint(root):
    first = fingerprint_dataset(root)
    ypath = root / "Tr1" / "data_infon.yml"
    info = yaml.safe_load(ypath.read_text())
    info["train_idx"] = info["train_idx"][::-1]
    ypath.write_text(yaml.safe_dump(info, sort_keys=False))
    reordered = fingerprint_dataset(root)
    assert reordered != first
    (root / "TrSet" / "dvs_l" / "1000000.png").unlink()
    assert fingerprint_dataset(root) not in (first, reordered)
    (root / "Te2" / "data_infon.yml").unlink()  # a missing YAML still gives a fingerprint
    assert len(fingerprint_dataset(root)) == 32


def test_the_cache_is_written_only_where_asked_and_a_damaged_one_is_hashed_again(root, tmp_path, cached):
    before = sorted(p.name for p in root.parent.iterdir())
    first = fingerprint_dataset(root)
    assert sorted(p.name for p in root.parent.iterdir()) == before  # nothing beside the dataset
    cache_dir = tmp_path / "cache"
    assert fingerprint_dataset(root, cache_dir=cache_dir) == first
    (path,) = cache_dir.glob("data-*.fingerprints.json")
    assert json.loads(path.read_text())["version"] == validate.FINGERPRINT_VERSION
    path.write_text("{not json")
    cached.clear()
    assert fingerprint_dataset(root, cache_dir=cache_dir) == first and len(cached) == len(dataset_files(root))


def test_a_bad_metadata_row_is_named_by_reader_and_validator(root):
    path = root / "Va1" / "metadata.csv"
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    row = lines[2].split(",")
    row[header.index("ego_speed")] = "fast"
    path.write_text("\n".join([*lines[:2], ",".join(row), *lines[3:]]) + "\n")
    problems = validate_dataset(root)
    assert [p.path for p in problems] == [path] and "row of 1000001.png" in problems[0].what
    from rgbdvs.data import AuthorsLayoutDataset, DataFileError
    ds = AuthorsLayoutDataset(root, "Va1")
    ds[0]
    with pytest.raises(DataFileError, match="could not convert string to float: 'fast'") as err:
        ds[1]
    assert err.value.path == path

"""The split protocol of the paper (SPEC "Data"): which town and region each split of a set uses.

Set A trains on town01 and validates / tests on the west / east halves of town02; set B swaps
the towns. A set is named by its letter ("A", "B") everywhere in the package; Table 1 labels
its test split ``test_A`` (``dataset_label``), as the paper's table and ``paper_table1.csv`` do.
Pure data, no renderer: ``rgbdvs.data`` reads the authors' layout with this module alone.
"""

from __future__ import annotations

from dataclasses import dataclass

SETS = ("A", "B")
SPLITS = ("train", "val", "test")
DEFAULT_SIZES = {"train": 4000, "val": 1000, "test": 1000}  # the paper's samples per split
REGIONS = ("all", "west", "east")


@dataclass(frozen=True)
class SetSpec:
    set_name: str
    split: str
    town: str
    region: str  # "all", "west" (x < size/2) or "east"


def check_set(set_name: str, *, where: str) -> None:
    if set_name not in SETS:
        raise ValueError(f"{where}: unknown set {set_name!r}, expected one of {SETS}")


def split_spec(set_name: str, split: str) -> SetSpec:
    """Set A trains on town01 and validates/tests on town02's west/east halves; B swaps."""
    check_set(set_name, where="split_spec")
    if split not in SPLITS:
        raise ValueError(f"split_spec: unknown split {split!r}, expected one of {SPLITS}")
    train_town, other = ("town01", "town02") if set_name == "A" else ("town02", "town01")
    if split == "train":
        return SetSpec(set_name, split, train_town, "all")
    return SetSpec(set_name, split, other, "west" if split == "val" else "east")


def dataset_label(set_name: str) -> str:
    """Table 1's name of a set's test split: "A" → "test_A"."""
    check_set(set_name, where="dataset_label")
    return f"test_{set_name}"


def set_of_dataset(label: str) -> str:
    """Inverse of ``dataset_label``: "test_A" → "A"."""
    set_name = label.removeprefix("test_")
    if label == set_name or set_name not in SETS:
        raise ValueError(f"set_of_dataset: {label!r} is not one of {[dataset_label(s) for s in SETS]}")
    return set_name

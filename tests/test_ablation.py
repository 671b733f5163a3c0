"""DVS ablation of A1 on data_stub: zeroing/swapping changes A1's outputs, and A0 is unaffected."""

from pathlib import Path

import numpy as np
import pytest
import torch
from torch.utils.data import ConcatDataset

from rgbdvs.ablation import DVSAblation, ablate_dvs, derangement, dvs_changes
from rgbdvs.data import AuthorsLayoutDataset
from rgbdvs.models import build_model

STUB = Path(__file__).resolve().parents[1] / "data_stub"


@pytest.fixture(scope="module")
def stub_set():
    # Both sets' test folders: 4 samples of 64 px, two of them at night.
    return ConcatDataset([AuthorsLayoutDataset(STUB, f) for f in ("Te2", "Te1")])


@pytest.fixture(scope="module")
def a1_result(stub_set):
    torch.manual_seed(0)
    return ablate_dvs(build_model("A1"), stub_set, seed=0)


def test_derangement_has_no_fixed_point_and_is_seeded():
    for n in (2, 3, 10):
        for seed in range(20):
            perm = derangement(n, seed=seed)
            assert sorted(perm) == list(range(n)) and not np.any(perm == np.arange(n))
    assert np.array_equal(derangement(10, seed=3), derangement(10, seed=3))
    with pytest.raises(ValueError, match="n=1"):
        derangement(1)


def test_ablated_dataset_replaces_only_dvs(stub_set):
    swap = DVSAblation(stub_set, "swap", seed=1)
    zero = DVSAblation(stub_set, "zero")
    for i in range(len(stub_set)):
        item = stub_set[i]
        assert torch.equal(swap[i]["dvs"], stub_set[int(swap.perm[i])]["dvs"])
        assert torch.equal(swap[i]["rgb"], item["rgb"]) and torch.equal(swap[i]["seg"], item["seg"])
        assert zero[i]["dvs"].abs().sum() == 0 and torch.equal(zero[i]["depth"], item["depth"])
    assert stub_set[0]["dvs"].abs().sum() > 0  # the stub has events to remove
    with pytest.raises(KeyError, match="valid: zero, swap"):
        DVSAblation(stub_set, "noise")


def test_zeroing_changes_a1(a1_result):
    result = a1_result
    changes = result.changes
    tm_all = changes[(changes["subset"] == "all") & (changes["metric"] == "tm")].set_index("mode")
    mae_all = changes[(changes["subset"] == "all") & (changes["metric"] == "mae")].set_index("mode")
    assert (mae_all["change"].abs() > 0).all()  # a random A1 does read its DVS input
    assert tm_all.loc["zero", "intact"] == pytest.approx(result.intact.summary["tm"])
    assert tm_all.loc["zero", "ablated"] == pytest.approx(result.ablated["zero"].summary["tm"])
    # Per class: the pooled IoU from per-sample counts equals evaluate's pooled per-class IoU.
    pole = changes[(changes["mode"] == "zero") & (changes["subset"] == "all") & (changes["metric"] == "iou_road")]
    pooled = result.intact.per_class.set_index("class").loc["road", "iou_pooled"]
    assert pole["intact"].iloc[0] == pytest.approx(pooled)
    night = changes[(changes["subset"] == "night") & (changes["metric"] == "tm")]
    assert (night["n_samples"] == 2).all()


def test_changes_refuse_unpaired_tables(a1_result):
    table = a1_result.intact.per_sample
    with pytest.raises(ValueError, match="not the same samples"):
        dvs_changes(table, table.iloc[:2], mode="zero")
    with pytest.raises(ValueError, match="not the same samples"):
        dvs_changes(table, table.iloc[::-1].reset_index(drop=True), mode="zero")


def test_a0_ablation_is_a_no_op(stub_set):
    torch.manual_seed(0)
    result = ablate_dvs(build_model("A0"), stub_set, seed=0)
    assert (result.changes["change"].dropna() == 0).all()
    for mode in ("zero", "swap"):
        assert result.ablated[mode].per_sample["tm"].equals(result.intact.per_sample["tm"])

"""DVS ablation of A1 on data_stub: zeroing/swapping changes A1's outputs, and A0 is unaffected."""

from pathlib import Path

import numpy as np
import pytest
import torch
from torch.utils.data import ConcatDataset, Subset

from rgbdvs.ablation import DVSAblation, ablate_dvs, derangement, derangement_within, dvs_changes
from rgbdvs.data import AuthorsLayoutDataset, dataset_meta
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


def test_derangement_within_keeps_each_sample_in_its_group():
    groups = ["a", "b", "a", "c", "b", "a", "c", "c"]
    for seed in range(20):
        perm = derangement_within(groups, seed=seed)
        assert sorted(perm) == list(range(8)) and not np.any(perm == np.arange(8))
        assert [groups[j] for j in perm] == groups
    assert np.array_equal(derangement_within(groups, seed=4), derangement_within(groups, seed=4))
    # one group is a plain derangement of the same seed
    assert np.array_equal(derangement_within(["x"] * 9, seed=5), derangement(9, seed=5))
    with pytest.raises(ValueError, match=r"group 'd' \(sample 3\)"):
        derangement_within(["a", "a", "b", "d", "b"])


def _is_night(meta: dict) -> bool:
    return meta["time_of_day"] == "night"


def test_a_matched_swap_takes_the_dvs_of_a_sample_of_the_same_group(stub_set):
    groups = [_is_night(meta) for meta in dataset_meta(stub_set)]
    assert sorted(groups) == [False, False, True, True]
    matched = DVSAblation(stub_set, "swap_matched", seed=2, groups=groups)
    for i in range(len(stub_set)):
        j = int(matched.perm[i])
        assert j != i and groups[j] == groups[i] and torch.equal(matched[i]["dvs"], stub_set[j]["dvs"])
    with pytest.raises(ValueError, match="groups are needed by mode 'swap_matched' and only by it"):
        DVSAblation(stub_set, "swap_matched")
    with pytest.raises(ValueError, match="only by it"):
        DVSAblation(stub_set, "swap", groups=groups)
    with pytest.raises(ValueError, match="3 groups for 4 samples"):
        DVSAblation(stub_set, "swap_matched", groups=groups[:3])


def test_a_matched_swap_of_one_group_is_the_plain_swap(stub_set):
    torch.manual_seed(0)
    model = build_model("A1")
    result = ablate_dvs(model, stub_set, modes=("swap", "swap_matched"), match=lambda meta: 0, seed=3)
    assert result.ablated["swap_matched"].per_sample["tm"].equals(result.ablated["swap"].per_sample["tm"])
    with pytest.raises(ValueError, match="match is needed by mode 'swap_matched'"):
        ablate_dvs(model, stub_set, modes=("swap_matched",))


def test_dataset_meta_reads_no_images_and_follows_a_subset():
    data = AuthorsLayoutDataset(STUB, "Te2")
    assert [data.meta_of(i) for i in range(len(data))] == [data[i]["meta"] for i in range(len(data))]
    assert dataset_meta(Subset(data, [1, 0])) == [data.meta_of(1), data.meta_of(0)]
    with pytest.raises(IndexError, match="index 2 out of range 2"):
        data.meta_of(2)


def test_ablated_dataset_replaces_only_dvs(stub_set):
    swap = DVSAblation(stub_set, "swap", seed=1)
    zero = DVSAblation(stub_set, "zero")
    for i in range(len(stub_set)):
        item = stub_set[i]
        assert torch.equal(swap[i]["dvs"], stub_set[int(swap.perm[i])]["dvs"])
        assert torch.equal(swap[i]["rgb"], item["rgb"]) and torch.equal(swap[i]["seg"], item["seg"])
        assert zero[i]["dvs"].abs().sum() == 0 and torch.equal(zero[i]["depth"], item["depth"])
    assert stub_set[0]["dvs"].abs().sum() > 0  # the stub has events to remove
    with pytest.raises(KeyError, match="valid: zero, swap, swap_matched"):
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

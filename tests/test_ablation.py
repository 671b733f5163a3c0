"""DVS ablation of A1 on data_stub: zeroing/swapping changes A1's outputs, and A0 is unaffected."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from torch.utils.data import ConcatDataset, Subset

from rgbdvs.analysis.ablation import AblationResult, DVSAblation, ablate_dvs, ablated_runs, derangement, derangement_within, donor_key, dvs_changes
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

def test_a_lone_sample_takes_a_donor_of_the_nearest_kind():
    groups = [("carla", True, "night"), ("carla", True, "night"), ("carla", False, "noon"), ("carla", False, "noon"),
              ("carla", True, "noon"), ("linear", False, "noon"), ("linear", False, "noon")]
    for seed in range(20):
        perm = derangement_within(groups, seed=seed)
        assert sorted(perm) == list(range(7)) and not np.any(perm == np.arange(7))
        # sample 4 (alone) shares ("carla", True) with the night pair: it and they swap among themselves
        assert {int(perm[i]) for i in (0, 1, 4)} == {0, 1, 4} and {int(perm[5]), int(perm[6])} == {5, 6}
    # where no group has two samples, all are one group
    perm = derangement_within([("a",), ("b",), ("c",)], seed=1)
    assert not np.any(perm == np.arange(3)) and sorted(perm) == [0, 1, 2]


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
    with pytest.raises(ValueError, match="mode 'swap_matched' needs match"):
        ablate_dvs(model, stub_set, modes=("swap_matched",), match=None)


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
    for mode in ("zero", "swap", "swap_matched"):
        assert result.ablated[mode].per_sample["tm"].equals(result.intact.per_sample["tm"])


def test_a_matched_donor_is_of_the_same_dvs_model_ego_time_of_day_and_night_light():
    day = {"dvs_model": "linear", "ego_speed": 3.0, "time_of_day": "noon", "night_light": 0.1}
    night = {"dvs_model": "carla", "ego_speed": 0.0, "time_of_day": "night", "night_light": 1 / 3}
    assert donor_key(day) == ("linear", True, "noon", None)  # the light level acts only at night
    assert donor_key(day) == donor_key(day | {"night_light": 1.0})
    assert donor_key(night) == ("carla", False, "night", 1 / 3)
    assert donor_key(night) != donor_key(night | {"night_light": 0.1})
    assert donor_key(night) != donor_key(night | {"ego_speed": 0.5})
    # the ordinary data: the DVS source, no light level; the authors' release: none of the fields
    assert donor_key({"dvs_source": "carla", "ego_speed": 0.0, "time_of_day": "night"}) == ("carla", False, "night", None)
    assert donor_key({"time_of_day": "unknown"}) == (None, False, "unknown", None)


def _counts_table(tm, inter, union):
    n = len(tm)
    return pd.DataFrame({"index": range(n), "time_of_day": ["night", "noon"] * (n // 2), "tm": tm, "mae": 0.1,
                         "iou": 0.5, "inter_pole": inter, "union_pole": union})


def test_each_change_has_a_paired_bootstrap_ci():
    n = 40
    intact = _counts_table(np.linspace(0.1, 0.3, n), np.full(n, 4.0), np.full(n, 10.0))
    # every sample 0.02 worse: the paired CI is exactly the change, whatever the samples' spread
    ablated = _counts_table(np.linspace(0.1, 0.3, n) + 0.02, np.r_[np.full(n // 2, 1.0), np.full(n // 2, 3.0)],
                            np.full(n, 10.0))
    changes = dvs_changes(intact, ablated, mode="swap", n_boot=500).set_index(["subset", "metric"])
    tm = changes.loc[("all", "tm")]
    assert tm["change"] == pytest.approx(0.02) and tm["ci_low"] == pytest.approx(0.02) and tm["ci_high"] == pytest.approx(0.02)
    pole = changes.loc[("all", "iou_pole")]
    assert pole["intact"] == pytest.approx(0.4) and pole["ablated"] == pytest.approx(0.2)
    assert pole["ci_low"] < -0.2 < pole["ci_high"] < 0  # the samples differ in their loss: a CI of width > 0
    assert changes.loc[("all", "mae"), ["ci_low", "ci_high"]].tolist() == [0.0, 0.0]
    assert changes.loc[("night", "tm"), "n_samples"] == n // 2


def test_ablated_runs_walks_seeds_in_order_then_modes_as_evaluated(a1_result):
    swapped = AblationResult(a1_result.intact, {"swap": a1_result.ablated["swap"],
                                                 "zero": a1_result.ablated["zero"]}, a1_result.changes)
    walked = list(ablated_runs({4: swapped, 1: a1_result}))
    assert [(seed, mode) for seed, mode, _, _ in walked] == [
        (1, "zero"), (1, "swap"), (1, "swap_matched"), (4, "swap"), (4, "zero")]
    seed, mode, intact, ablated = walked[3]
    assert intact is a1_result.intact.per_sample and ablated is a1_result.ablated["swap"].per_sample

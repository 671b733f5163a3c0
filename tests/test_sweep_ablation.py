"""rgbdvs.analysis.sweep_ablation: A1's DVS ablation as pseudo-models, binned like the sweep's gaps."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from rgbdvs.analysis.ablation import AblationResult
from rgbdvs.analysis.sweep_ablation import ABLATED_MODEL, LINEAR_METRICS, NO_CHANGE, ablation_changes, ablation_table

N = 40  # sweep samples: boundary CNR 0..7.8, the low half (< 4) loses 0.1 TM without its events
# (and 0.05 with a matched donor's)


def _per_sample(tm: np.ndarray) -> pd.DataFrame:
    i = np.arange(N)
    return pd.DataFrame({"index": i, "set": "A", "seed": 7, "time_of_day": np.where(i % 2 == 0, "night", "noon"),
                         "ego_speed": np.where(i % 4 < 2, 5.0, 0.0), "dvs_model": "carla",
                         "boundary_cnr": 0.2 * i, "night_light": np.where(i % 2 == 0, 0.1, 1.0),
                         "tm": tm, "mae": 0.05, "iou": 0.8, "inter_pole": 1, "union_pole": 10, "iou_pole": 0.1})


def _results(zero_cost: float = 0.1) -> dict[int, AblationResult]:
    base = 0.2 + 0.01 * (np.arange(N) % 5)
    low = 0.2 * np.arange(N) < 4
    out = {}
    for run_seed, offset in ((0, 0.0), (1, 0.02)):  # the second seed is 0.02 worse, intact or not
        intact = base + offset
        ablated = {"zero": SimpleNamespace(per_sample=_per_sample(intact + np.where(low, zero_cost, 0.0))),
                   "swap": SimpleNamespace(per_sample=_per_sample(intact)),
                   "swap_matched": SimpleNamespace(per_sample=_per_sample(intact + np.where(low, 0.05, 0.0)))}
        out[run_seed] = AblationResult(intact=SimpleNamespace(per_sample=_per_sample(intact)), ablated=ablated,
                                       changes=pd.DataFrame())
    return out


def test_the_table_holds_each_seeds_change_and_a_reference_of_none():
    table = ablation_table(_results(), set_name="A")
    assert sorted(set(table["model"])) == sorted([*ABLATED_MODEL.values(), NO_CHANGE])
    assert table.groupby(["model", "run_seed"]).size().eq(N).all() and len(table) == (2 * 3 + 1) * N
    zero = table[(table["model"] == "A1-zero") & (table["run_seed"] == 1)]
    np.testing.assert_allclose(zero["tm"], np.where(0.2 * np.arange(N) < 4, 0.1, 0.0), atol=1e-12)
    assert (table.loc[table["model"] == NO_CHANGE, list(LINEAR_METRICS)] == 0).all().all()
    assert not any(c.startswith(("inter_", "union_", "iou_")) for c in table.columns)  # not linear in the samples
    assert "data_seed" in table and "seed" not in table  # as stats.load_per_sample stacks runs
    assert set(table["ego"]) == {"moving", "still"}


def test_unpaired_rows_are_refused():
    results = _results()
    results[1].ablated["zero"].per_sample = results[1].ablated["zero"].per_sample.iloc[::-1].reset_index(drop=True)
    with pytest.raises(ValueError, match="A1 seed 1, zero: .* not the same samples"):
        ablation_table(results, set_name="A")


def test_the_change_is_ablated_minus_intact_in_each_bin():
    table = ablation_table(_results(), set_name="A")
    changes = ablation_changes(table, set_name="A", x="boundary_cnr", bins=[0.0, 4.0, 8.0], metrics=("tm",),
                               n_boot=200)
    assert list(changes.columns[:1]) == ["mode"] and "verdict" not in changes
    assert set(changes["model_b"]) == {"A1"} and set(changes["seeds"]) == {2} and set(changes["n_samples"]) == {20}
    by = changes.set_index(["mode", "x_bin"])
    zero_low, zero_high = by.loc[("zero", "[0, 4]")], by.loc[("zero", "[4, 8]")]
    assert zero_low["difference"] == pytest.approx(0.1) and zero_high["difference"] == pytest.approx(0.0, abs=1e-12)
    # paired within each seed: the second seed's 0.02 worse TM cancels, and every low-CNR change is 0.1
    assert zero_low["ci_low"] == pytest.approx(0.1) and zero_low["ci_high"] == pytest.approx(0.1)
    assert (by.loc["swap", "difference"].abs() < 1e-12).all()  # another sample's DVS changed nothing here
    assert by.loc[("swap_matched", "[0, 4]"), "difference"] == pytest.approx(0.05)


def test_a_class_iou_is_refused():
    with pytest.raises(KeyError, match="not per-sample means"):
        ablation_changes(ablation_table(_results(), set_name="A"), set_name="A", x="boundary_cnr",
                         metrics=("tm", "iou_pole"))


def test_no_ablated_model_is_a_clear_error():
    table = ablation_table(_results(), set_name="A")
    with pytest.raises(KeyError, match="no ablated model"):
        ablation_changes(table[table["model"] == NO_CHANGE], set_name="A", x="boundary_cnr")
    with pytest.raises(ValueError, match="no A1 run"):
        ablation_table({}, set_name="A")

"""The class-mean Dice arms of reproduce (A0 and A1 trained with losses "paper_classmean"), on stand-ins."""

from __future__ import annotations

import dataclasses
import shutil

import pandas as pd
import pytest
from test_reproduce import TINY, _run, stand_ins  # noqa: F401 (stand_ins: a fixture)

from rgbdvs import reproduce
from rgbdvs.checkpoint import load_compact
from rgbdvs.constants import CLASSMEAN_ARM, CLASSMEAN_ARMS
from rgbdvs.runs import RunTag

ARMED = dataclasses.replace(TINY, name="tiny-armed", classmean_seeds=(3,))


def _plan(scale, **kwargs):
    options = dict(seeds=None, models=None, sets=("A", "B"), device="cpu", out="o", runs="r", data_root=None,
                   progress=False)
    return reproduce.make_plan(scale, **{**options, **kwargs})


def test_the_arms_are_planned_only_where_the_scale_trains_them():
    assert not set(CLASSMEAN_ARMS) & set(_plan(TINY).models)
    plan = _plan(ARMED)
    assert plan.models[-2:] == ("A0-classmean", "A1-classmean") and plan.runs_of("A", "A0-classmean") == (3,)
    assert RunTag("A", CLASSMEAN_ARM, 3) in plan.run_list() and RunTag("A", CLASSMEAN_ARM, 0) not in plan.run_list()
    for arm, model in (("A0-classmean", "A0"), ("A1-classmean", "A1")):
        config = plan.train_config(arm, 3)
        assert (config.model, config.loss) == (model, "paper_classmean")
        paper = plan.train_config(model, 3).to_dict()
        assert {k for k, v in config.to_dict().items() if paper[k] != v} == {"loss"}


def test_given_seeds_train_the_arm_with_the_first_and_a_scale_without_it_needs_seeds():
    assert _plan(ARMED, seeds=[5, 6]).runs_of("A", CLASSMEAN_ARM) == (5,)
    assert _plan(TINY, models=[CLASSMEAN_ARM], seeds=[2]).run_list() == [RunTag("A", CLASSMEAN_ARM, 2),
                                                                         RunTag("B", CLASSMEAN_ARM, 2)]
    with pytest.raises(ValueError, match="tiny trains no A1-classmean arm"):
        _plan(TINY, models=[CLASSMEAN_ARM])
    with pytest.raises(ValueError, match="tiny trains no A0-classmean, A1-classmean arm"):
        _plan(TINY, models=["A0", *CLASSMEAN_ARMS])


def test_the_arms_are_trained_evaluated_compared_and_kept_out_of_figure4(tmp_path, stand_ins):  # noqa: F811
    result = _run(tmp_path, scale=ARMED, sets=("A",))
    out = tmp_path / "results" / ARMED.name
    tag = RunTag("A", CLASSMEAN_ARM, 3)
    assert load_compact(out / "runs" / str(tag) / "best.compact.pt")["config"]["loss"] == "paper_classmean"
    assert load_compact(out / "runs" / "A_A0-classmean_seed3" / "best.compact.pt")["config"]["model"] == "A0"
    table = pd.read_csv(out / "table1.csv")
    assert list(table["model"]) == ["A0", "A1", "W-Net", "A0-classmean", CLASSMEAN_ARM]
    assert table["paper_tm"].isna().tolist() == [False, False, False, True, True]
    gaps = pd.read_csv(out / "gaps.csv")
    arm = gaps[gaps["model_a"] == CLASSMEAN_ARM]
    assert set(arm["model_b"]) == {"A1", "A0-classmean"}
    assert "verdict" not in gaps  # the gaps are exploratory; the claims decide
    assert {"iou_pole", "iou_class_mean"} <= set(arm["metric"])
    assert not any(CLASSMEAN_ARM in label for label in reproduce._figure4_runs(reproduce.Context(_plan(
        ARMED, out=tmp_path / "results", runs=tmp_path / "runs"))))
    assert {r.name for r in result.stages} >= {f"train/A/{CLASSMEAN_ARM}/seed3", f"evaluate/{tag}"}


def test_ablation_runs_on_committed_runs_of_a_fresh_clone(tmp_path, stand_ins):  # noqa: F811
    only = dict(models=("A1",), sets=("A",), stages=("evaluate", "ablation"))
    _run(tmp_path, **only)
    path = tmp_path / "results" / TINY.name / "ablation.csv"
    first = pd.read_csv(path)
    shutil.rmtree(tmp_path / "runs")  # a fresh clone: no best.pt under runs/, only the committed weights
    shutil.rmtree(tmp_path / "results" / TINY.name / "stages")  # and no committed ablation: it runs again
    _run(tmp_path, **only)
    again = pd.read_csv(path)
    numbers = first.select_dtypes("number").columns
    assert list(again.columns) == list(first.columns) and len(again) == len(first) > 0
    # the committed weights are float16: close to, not equal to, the full checkpoint's
    pd.testing.assert_frame_equal(again[numbers], first[numbers], atol=5e-3, rtol=0)


def test_the_dvs_ablation_covers_the_arm_beside_a1(tmp_path, stand_ins):  # noqa: F811
    _run(tmp_path, scale=ARMED, sets=("A",), stages=["ablation"])
    ablation = pd.read_csv(tmp_path / "results" / ARMED.name / "ablation.csv")
    assert set(ablation["model"]) == {"A1", CLASSMEAN_ARM}
    arm = ablation[ablation["model"] == CLASSMEAN_ARM]
    assert set(arm["run_seed"]) == {3} and {"iou_pole", "iou_vehicle", "tm"} <= set(arm["metric"])

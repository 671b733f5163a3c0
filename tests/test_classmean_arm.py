"""The class-mean Dice arms (A0 and A1 trained with losses "paper_classmean"): planned where the
scale trains them, trained, tested, compared and ablated through the workflow's verbs, on tiny runs."""

from __future__ import annotations

import dataclasses
import shutil

import pandas as pd
import pytest
from pipeline import Machine, planned
from standins import TINY, install_models, install_scales

from rgbdvs.analysis.aggregate import GAP_PAIRS, figure4_runs
from rgbdvs.checkpoint import load_compact
from rgbdvs.constants import CLASSMEAN_ARM, CLASSMEAN_ARMS, PAPER_MODELS
from rgbdvs.runs import RunTag

ARMED = dataclasses.replace(TINY, name="tiny-armed", classmean_seeds=(3,))
RUNS = planned(ARMED, ("A",))
ABLATED = [t for t in RUNS if t.model in ("A1", CLASSMEAN_ARM)]  # the ablation rules' runs


def test_the_arms_are_planned_only_where_the_scale_trains_them():
    assert not TINY.trains_classmean() and not {t.model for t in planned(TINY)} & set(CLASSMEAN_ARMS)
    assert ARMED.trains_classmean() and [t.model for t in planned(ARMED, ("A",))][-2:] == list(CLASSMEAN_ARMS)
    assert ARMED.seeds_of("A", "A0-classmean") == ARMED.seeds_of("B", CLASSMEAN_ARM) == (3,)
    assert RunTag("A", CLASSMEAN_ARM, 3) in planned(ARMED) and RunTag("A", CLASSMEAN_ARM, 0) not in planned(ARMED)


def test_per_set_arm_seeds_plan_each_arm_on_its_own_sets():
    landing = dataclasses.replace(TINY, classmean_seeds={"A/A1-classmean": (1, 2), "B/A0-classmean": ()})
    assert landing.trains_classmean()
    assert [t for t in planned(landing) if t.model in CLASSMEAN_ARMS] == [RunTag("A", CLASSMEAN_ARM, 1),
                                                                          RunTag("A", CLASSMEAN_ARM, 2)]
    none_yet = dataclasses.replace(TINY, classmean_seeds={"A/A1-classmean": ()})
    assert not none_yet.trains_classmean() and none_yet.seeds_of("A", CLASSMEAN_ARM) == ()


@pytest.mark.parametrize("arm, model", CLASSMEAN_ARMS.items())
def test_an_arm_trains_its_model_with_the_class_mean_dice_and_nothing_else_changed(arm, model):
    config = ARMED.train_config(arm, 3)
    assert (config.model, config.loss) == (model, "paper_classmean")
    paper = ARMED.train_config(model, 3).to_dict()
    assert {k for k, v in config.to_dict().items() if paper[k] != v} == {"loss"}


@pytest.fixture(scope="module")
def armed(tmp_path_factory):
    """ARMED's set A trained, tested, committed, aggregated and ablated on one machine."""
    with pytest.MonkeyPatch.context() as patch:
        install_models(patch)
        install_scales(patch, ARMED)
        machine = Machine(tmp_path_factory.mktemp("trained"), ARMED)
        machine.run_scale(RUNS)
        machine.ablate(ABLATED)
        yield machine


def test_the_arms_are_trained_evaluated_compared_and_kept_out_of_figure4(armed):
    out = armed.results
    for arm, model in CLASSMEAN_ARMS.items():
        config = load_compact(out / "runs" / f"A_{arm}_seed3" / "best.compact.pt")["config"]
        assert (config["model"], config["loss"]) == (model, "paper_classmean")
        assert len(pd.read_csv(out / "eval" / f"A_{arm}_seed3_per_sample.csv")) == ARMED.sizes["test"]
    table = pd.read_csv(out / "table1.csv")
    assert list(table["model"]) == [*PAPER_MODELS, *CLASSMEAN_ARMS]
    assert table["paper_tm"].isna().tolist() == [False, False, False, True, True]
    gaps = pd.read_csv(out / "gaps.csv")
    arm = gaps[gaps["model_a"] == CLASSMEAN_ARM]
    assert set(arm["model_b"]) == {b for a, b, _ in GAP_PAIRS if a == CLASSMEAN_ARM} == {"A1", "A0-classmean"}
    assert "verdict" not in gaps  # the gaps are exploratory; the claims decide
    assert {"iou_pole", "iou_class_mean"} <= set(arm["metric"])
    assert {t.model for t in figure4_runs(RUNS).values()} == set(PAPER_MODELS)


def test_the_dvs_ablation_covers_the_arm_beside_a1(armed):
    ablation = pd.read_csv(armed.results / "ablation.csv")
    assert set(ablation["model"]) == {"A1", CLASSMEAN_ARM}
    arm = ablation[ablation["model"] == CLASSMEAN_ARM]
    assert set(arm["run_seed"]) == {3} and {"iou_pole", "iou_vehicle", "tm"} <= set(arm["metric"])
    assert set(pd.read_csv(armed.results / "ablation_ci.csv")["model_b"]) == {"A1"}  # A1's seeds only


def test_a_fresh_clone_ablates_its_committed_runs_as_the_machine_that_trained(armed, tmp_path):
    """With only the committed runs (their float16 weights) and the regenerated test set, the
    ablation's files come out byte for byte as on the machine that trained."""
    fresh = Machine(tmp_path, ARMED)
    shutil.copytree(armed.results / "runs", fresh.results / "runs")
    fresh.write_data("A")
    fresh.ablate(ABLATED)

    def ablation_files(results):
        return {p.relative_to(results).as_posix(): p.read_bytes()
                for p in [*results.glob("ablation*.csv"), *(results / "ablation").rglob("*.csv")]}

    trained = ablation_files(armed.results)
    assert {"ablation.csv", "ablation_ci.csv", f"ablation/A_{CLASSMEAN_ARM}_seed3/changes.csv"} <= set(trained)
    assert ablation_files(fresh.results) == trained

"""rgbdvs.analysis.sweep_class_ablation: the class-mean arm's per-class IoU change by day and night light."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from rgbdvs.analysis.ablation import AblationResult
from rgbdvs.analysis.sweep_class_ablation import class_ablation_figure, class_ablation_table, sweep_conditions

N = 24  # scenes: 0-7 by day, 8-15 night at light 1, 16-23 night at 1/10; DVS models alternate


def _per_sample(pole_inter: np.ndarray) -> pd.DataFrame:
    i = np.arange(N)
    return pd.DataFrame({"index": i, "time_of_day": np.where(i < 8, "noon", "night"),
                         "night_light": np.where(i < 16, 1.0, 0.1), "dvs_model": np.where(i % 2, "linear", "carla"),
                         "tm": 0.2, "mae": 0.05, "iou": 0.8,
                         "inter_pole": pole_inter, "union_pole": 10.0, "inter_road": 5.0, "union_road": 10.0})


def test_the_conditions_are_day_and_each_night_light_for_all_dvs_models_and_each():
    masks = sweep_conditions(_per_sample(np.zeros(N)))
    assert list(masks)[:3] == ["all | day", "all | night, light 1", "all | night, light 1/10"]
    assert set(masks) == {f"{m} | {c}" for m in ("all", "carla", "linear")
                          for c in ("day", "night, light 1", "night, light 1/10")}
    assert masks["all | night, light 1/10"].sum() == 8 and masks["carla | night, light 1/10"].sum() == 4
    assert np.flatnonzero(masks["linear | day"]).tolist() == [1, 3, 5, 7]


def test_each_class_iou_changes_as_its_counts_say_in_each_condition(tmp_path):
    intact = 4.0 * np.ones(N)
    # without its own events the arm loses the poles at 1/10 light (4 -> 1 of 10 pixels), nothing else
    zero = np.where(np.arange(N) >= 16, 1.0, 4.0)
    result = AblationResult(intact=SimpleNamespace(per_sample=_per_sample(intact)),
                            ablated={"zero": SimpleNamespace(per_sample=_per_sample(zero))}, changes=pd.DataFrame())
    table = class_ablation_table({0: result}, set_name="A", model="A1-classmean")
    assert list(table.columns[:5]) == ["set", "model", "mode", "dvs_model", "condition"]
    pole = table[table["metric"] == "iou_pole"].set_index(["dvs_model", "condition"])
    assert pole.loc[("all", "night, light 1/10"), "intact"] == pytest.approx(0.4)
    assert pole.loc[("all", "night, light 1/10"), "change"] == pytest.approx(-0.3)
    assert pole.loc[("carla", "night, light 1/10"), ["ci_low", "ci_high"]].tolist() == pytest.approx([-0.3, -0.3])
    assert (pole.drop(index=[("all", "night, light 1/10"), ("carla", "night, light 1/10"),
                             ("linear", "night, light 1/10")])["change"] == 0).all()
    assert (table.loc[table["metric"] == "iou_road", "change"] == 0).all()
    figure = class_ablation_figure(table, path=tmp_path / "f.png")
    assert (tmp_path / "f.png").stat().st_size > 0
    gids = {a.get_gid() for ax in figure.axes for a in ax.lines}
    assert "class-ablation:carla/pole/zero/night, light 1/10" in gids
    with pytest.raises(ValueError, match="no A1-classmean run"):
        class_ablation_table({}, set_name="A", model="A1-classmean")

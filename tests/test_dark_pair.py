"""rgbdvs.analysis.dark_pair: the dark-trained pair against today's, scene by scene, worked out by hand."""

import numpy as np
import pandas as pd
import pytest

from rgbdvs.analysis.dark_pair import (QUANTITIES, by_condition, by_read_noise, dark_pair_figure, read_noise_figure,
                              scene_table, shifts)

LIGHTS = (1.0, 1 / 3, 0.1)


def _conditions(n):
    """n scenes: even ones by day, odd ones at night, cycling through the light levels."""
    index = np.arange(n)
    return pd.DataFrame({"index": index, "file_id": [f"{2000000 + i}.png" for i in index],
                         "time_of_day": np.where(index % 2, "night", "day"),
                         "ego_speed": np.where(index % 4 < 2, 5.0, 0.0),
                         "dvs_model": np.where(index % 3, "carla", "linear"),
                         "night_light": [LIGHTS[i % 3] for i in index], "boundary_cnr": 1.0 + index})


def _table(scores, n):
    """A long per-sample table as stats.load_per_sample gives it; ``scores``: (model, seed) → tm per scene."""
    frames = []
    for (model, seed), tm in scores.items():
        frame = _conditions(n).assign(set="A", model=model, run_seed=seed, tm=tm, mae=np.asarray(tm) / 10,
                                      iou=1 - np.asarray(tm))
        frames.append(frame)
    table = pd.concat(frames, ignore_index=True)
    table["ego"] = np.where(table["ego_speed"] > 0, "moving", "still")
    return table


N = 12
A0_TODAY, A1_TODAY = np.full(N, 0.30), np.full(N, 0.32)  # today's gap +0.02 on every scene
A0_DARK = np.linspace(0.28, 0.39, N)
A1_DARK = A0_DARK - 0.01 * (np.arange(N) % 2)  # dark pair: A1 0.01 better at night, level by day


def _pair():
    today = _table({("A0", 0): A0_TODAY, ("A1", 0): A1_TODAY}, N)
    dark = _table({("A0", 0): A0_DARK, ("A1", 0): A1_DARK}, N)
    return scene_table(dark, today, set_name="A")


def test_every_quantity_is_worked_out_per_scene_as_the_formulas_say():
    scenes = _pair()
    assert len(scenes) == N and scenes.attrs["seeds"] == {"A0_today": [0], "A1_today": [0], "A0_dark": [0],
                                                          "A1_dark": [0]}
    table = shifts(scenes, x=None, groups=("time_of_day",), metrics=("tm",), n_boot=200, min_samples=2)
    got = table.set_index(["time_of_day", "quantity"])["estimate"]
    night = np.arange(N) % 2 == 1
    for time, mask in (("day", ~night), ("night", night)):
        assert got[(time, "gap_today")] == pytest.approx(0.02)
        assert got[(time, "gap_dark")] == pytest.approx(-0.01 if time == "night" else 0.0)
        assert got[(time, "gap_shift")] == pytest.approx(got[(time, "gap_dark")] - 0.02)
        assert got[(time, "A0_shift")] == pytest.approx(A0_DARK[mask].mean() - 0.30)
        assert got[(time, "A1_shift")] == pytest.approx(A1_DARK[mask].mean() - 0.32)


def test_a_quantity_equal_on_every_scene_has_a_ci_of_that_one_value():
    table = shifts(_pair(), x=None, groups=("time_of_day",), metrics=("tm",), n_boot=300, min_samples=2)
    for _, row in table[table["quantity"].isin(["gap_today", "gap_dark", "gap_shift"])].iterrows():
        assert row["ci_low"] == pytest.approx(row["estimate"]) and row["ci_high"] == pytest.approx(row["estimate"])
        assert row["excludes_zero"] == (abs(row["estimate"]) > 1e-12)
    spread = table[table["quantity"] == "A0_shift"]  # A0_dark varies across scenes: a CI of width > 0
    assert ((spread["ci_low"] < spread["estimate"]) & (spread["estimate"] < spread["ci_high"])).all()


def test_the_other_metrics_follow_their_own_columns():
    table = shifts(_pair(), x=None, metrics=("mae", "iou"), n_boot=50, min_samples=2)
    got = table.set_index(["metric", "quantity"])["estimate"]
    assert got[("mae", "gap_today")] == pytest.approx(0.002)  # mae = tm / 10 in _table
    assert got[("iou", "gap_today")] == pytest.approx(-0.02)  # iou = 1 − tm
    assert set(table["better"]) == {"negative", "positive"}


def test_cells_by_night_light_bin_each_level_and_are_seeded():
    night = _pair().query("time_of_day == 'night'")
    first = shifts(night, x="night_light", metrics=("tm",), n_boot=100, min_samples=1)
    assert sorted(first["x_mid"].unique()) == pytest.approx(sorted(LIGHTS))
    assert set(first["quantity"]) == set(QUANTITIES) and (first["n_samples"] == 2).all()
    pd.testing.assert_frame_equal(first, shifts(night, x="night_light", metrics=("tm",), n_boot=100, min_samples=1))
    spread = [shifts(_pair(), metrics=("tm",), n_boot=100, seed=seed).query("quantity == 'A0_shift'")
              for seed in (0, 1)]  # 12 scenes of differing A0_shift: another seed, other CI bounds
    assert spread[0]["estimate"].item() == spread[1]["estimate"].item()
    assert spread[0]["ci_low"].item() != spread[1]["ci_low"].item()
    with pytest.raises(ValueError, match="no cell"):
        shifts(night, x="night_light", metrics=("tm",), min_samples=3)


def test_seeds_of_a_model_are_averaged_scene_by_scene():
    today = _table({("A0", 0): A0_TODAY, ("A1", 0): A1_TODAY - 0.01, ("A1", 1): A1_TODAY + 0.01}, N)
    dark = _table({("A0", 0): A0_DARK, ("A1", 0): A1_DARK}, N)
    scenes = scene_table(dark, today, set_name="A")
    assert scenes["tm_A1_today"].to_numpy() == pytest.approx(A1_TODAY)
    assert scenes.attrs["seeds"]["A1_today"] == [0, 1]


def test_tables_of_different_scenes_are_refused_naming_what_differs():
    today = _table({("A0", 0): A0_TODAY, ("A1", 0): A1_TODAY}, N)
    dark = _table({("A0", 0): A0_DARK, ("A1", 0): A1_DARK}, N)
    moved = dark.copy()
    moved.loc[moved["index"] == 3, "night_light"] = 0.5
    with pytest.raises(ValueError, match=r"scene index 3 differs in 'night_light'"):
        scene_table(moved, today, set_name="A")
    rounded = dark.copy()  # another machine's float32 rounding of a frame measure is the same scene
    rounded["boundary_cnr"] *= 1 + 1e-5
    assert len(scene_table(rounded, today, set_name="A")) == N
    with pytest.raises(ValueError, match="different scenes"):
        scene_table(dark[dark["index"] < N - 1], today, set_name="A")
    with pytest.raises(KeyError, match="dark table has no rows of set 'A', model 'A1'"):
        scene_table(dark[dark["model"] == "A0"], today, set_name="A")
    partial = dark[~((dark["model"] == "A1") & (dark["index"] == 0))]
    with pytest.raises(ValueError, match="A1_dark scored 11 scenes"):
        scene_table(partial, today, set_name="A")
    with pytest.raises(KeyError, match="no column"):
        shifts(scene_table(dark, today, set_name="A"), x="read_noise")


def test_the_figure_draws_day_and_each_light_level_for_every_quantity():
    scenes = _pair()
    by_time = shifts(scenes, x=None, groups=("time_of_day",), metrics=("tm",), n_boot=50, min_samples=1)
    by_light = shifts(scenes[scenes["time_of_day"] == "night"], x="night_light", metrics=("tm",), n_boot=50,
                      min_samples=1)
    rows = by_condition(by_time, by_light)  # the figure's points, in its order
    assert list(dict.fromkeys(rows["condition"])) == ["day", "night 1", "night 1/3", "night 1/10"]
    assert set(rows["metric"]) == {"tm"} and len(rows) == 4 * len(QUANTITIES)
    figure = dark_pair_figure(by_time, by_light, dark_label="night 1/10")
    gids = {a.get_gid() for ax in figure.axes for a in ax.lines if a.get_gid()}
    for quantity in QUANTITIES:
        assert {f"dark_pair:{quantity}/{c}" for c in ("day", "night 1", "night 1/3", "night 1/10")} <= gids
    assert [t.get_text() for t in figure.axes[0].get_xticklabels()] == ["day", "night 1", "night 1/3", "night 1/10"]


def test_the_read_noise_figure_puts_each_gap_at_its_cells_ci_one_panel_per_light_group():
    scenes = _pair().assign(read_noise=[(6.0, 24.0)[i % 2] for i in range(N)])
    night = scenes[scenes["time_of_day"] == "night"]  # all odd scenes: read noise 24 only
    by_noise = by_read_noise(night, metrics=("tm",), n_boot=50, min_samples=1)
    figure = read_noise_figure(by_noise, dark_label="at 1/10")
    assert [ax.get_title() for ax in figure.axes] == ["night, all lights", "night light 1", "night light 1/3",
                                                      "night light 1/10"]
    bars = {a.get_gid(): a.get_ydata() for ax in figure.axes for a in ax.lines if a.get_gid()}
    for r in by_noise[by_noise["quantity"].isin(("gap_today", "gap_dark"))].itertuples():
        assert list(bars.pop(f"dark_pair_noise:{r.quantity}/{r.night_light}/{r.x_mid:g}")) == [r.ci_low, r.ci_high]
    assert not bars  # nothing drawn that is not a cell
    # today's gap is +0.02 on every scene, the dark one −0.01 at night (the module's constants)
    today = by_noise[(by_noise["quantity"] == "gap_today") & (by_noise["night_light"] == "all")]
    assert today["estimate"].tolist() == pytest.approx([0.02]) and today["ci_low"].tolist() == pytest.approx([0.02])
    with pytest.raises(ValueError, match="no gap rows of metric 'mae'"):
        read_noise_figure(by_noise, metric="mae")

"""rgbdvs.analysis.sweep_gaps: the A1 − A0 gap per degradation level, on tables with a known effect."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from rgbdvs.analysis.sweep_gaps import bin_samples, sweep_figure, sweep_gaps

N = 320


def _table(effect=0.1, seeds=(0, 1, 2)) -> pd.DataFrame:
    """Set A, A0 and A1. Sample i has snr x_i in (0, 1], a DVS model and ego; under "carla" A1's TM
    is A0's − effect · (1 − x) (DVS helps where RGB is poor), under "linear" the same as A0's."""
    i = np.arange(N)
    snr = ((i // 4) % 40 + 1) / 40  # 40 levels, each crossed with every DVS model and ego
    dvs = np.where(i % 2 == 0, "carla", "linear")
    ego = np.where((i // 2) % 2 == 0, "moving", "still")
    rng = np.random.default_rng(0)
    base = 0.3 + 0.05 * rng.random(N)
    rows = []
    for model in ("A0", "A1"):
        for s in seeds:
            shift = np.where((model == "A1") & (dvs == "carla"), -effect * (1 - snr), 0.0)
            tm = base + shift + 0.002 * (s - 1) + 0.001 * rng.standard_normal(N)
            for k in range(N):
                rows.append({"set": "A", "model": model, "run_seed": s, "index": k, "snr": snr[k], "dvs_model": dvs[k],
                             "ego": ego[k], "tm": tm[k], "mae": 0.05, "iou": 1.05 - tm[k], "inter_pole": 5,
                             "union_pole": 50, "inter_vehicle": 0, "union_vehicle": 40})
    return pd.DataFrame(rows)


def test_bins_discrete_levels_and_quantiles():
    labels, middle = bin_samples(pd.Series([1.0, 0.1, 1 / 3, 1.0]), None)
    assert list(labels) == ["1", "0.1", "0.333333", "1"] and list(middle) == [1.0, 0.1, 1 / 3, 1.0]
    labels, middle = bin_samples(pd.Series(np.arange(8.0)), 2)  # edges 0, 3.5, 7
    assert list(labels) == ["[0, 3.5]"] * 4 + ["[3.5, 7]"] * 4 and list(middle) == [1.5] * 4 + [5.5] * 4
    labels, _ = bin_samples(pd.Series([0.0, 5.0, 10.0]), [0.0, 5.0, 10.0])
    assert list(labels) == ["[0, 5]", "[5, 10]", "[5, 10]"]  # the top edge belongs to the last bin
    with pytest.raises(ValueError, match="increasing"):
        bin_samples(pd.Series([1.0, 2.0]), [1.0, 1.0])


def test_recovers_a_gap_that_shrinks_with_snr_under_one_dvs_model_only():
    gaps = sweep_gaps(_table(), set_name="A", x="snr", groups=("dvs_model", "ego"), bins=4, n_boot=300)
    tm = gaps[gaps["metric"] == "tm"]
    assert len(tm) == 2 * 2 * 4 and (tm.groupby(["dvs_model", "ego"])["n_samples"].sum() == N // 4).all()
    carla = tm[(tm["dvs_model"] == "carla") & (tm["ego"] == "moving")].sort_values("x_mid")
    expected = -0.1 * (1 - carla["x_mid"].to_numpy())
    assert np.allclose(carla["difference"], expected, atol=0.006)  # the bin's mean effect, up to seed offsets
    assert (carla["ci_high"].iloc[:2] < 0).all() and list(carla["verdict"].iloc[:2]) == ["held", "held"]
    linear = tm[tm["dvs_model"] == "linear"]
    assert (linear["difference"].abs() < 0.003).all() and (linear["ci_low"] < 0).all() and (linear["ci_high"] > 0).all()
    pole = gaps[gaps["metric"] == "iou_pole"]
    assert np.allclose(pole["difference"], 0.0) and set(gaps["metric"]) == {"tm", "iou_pole", "iou_vehicle"}
    again = sweep_gaps(_table(), set_name="A", x="snr", groups=("dvs_model", "ego"), bins=4, n_boot=300)
    pd.testing.assert_frame_equal(gaps, again)  # seeded


def test_small_cells_are_left_out_and_bad_columns_named():
    # bins=None: each of the 40 snr levels is its own bin: 4 samples per (DVS model, level)
    gaps = sweep_gaps(_table(), set_name="A", x="snr", groups=("dvs_model",), bins=None, n_boot=20, min_samples=4)
    tm = gaps[gaps["metric"] == "tm"]
    assert len(tm) == 80 and set(tm["n_samples"]) == {4}
    with pytest.raises(ValueError, match="no cell"):
        sweep_gaps(_table(), set_name="A", x="snr", groups=("dvs_model",), bins=None, n_boot=20, min_samples=5)
    with pytest.raises(KeyError, match="night_light"):
        sweep_gaps(_table(), set_name="A", x="night_light", n_boot=10)
    with pytest.raises(KeyError, match="set 'B'"):
        sweep_gaps(_table(), set_name="B", x="snr", n_boot=10)


def test_figure_has_one_line_per_group_and_a_bar_per_cell(tmp_path):
    gaps = sweep_gaps(_table(), set_name="A", x="snr", groups=("dvs_model", "ego"), bins=3, n_boot=50)
    figure = sweep_figure(gaps, groups=("dvs_model", "ego"), x_label="RGB SNR", path=tmp_path / "sweep.png")
    gids = [line.get_gid() for ax in figure.axes for line in ax.lines if line.get_gid()]
    assert sum(g.startswith("sweep-line:tm/") for g in gids) == 4
    assert sum(g.startswith("sweep:tm/carla/moving/") for g in gids) == 3
    assert (tmp_path / "sweep.png").stat().st_size > 0


def test_figure_titles_wrap_only_where_two_would_overlap():
    gaps = sweep_gaps(_table(), set_name="A", x="snr", groups=("dvs_model",), bins=2, n_boot=20)
    titles = [ax.get_title() for ax in sweep_figure(gaps, groups=("dvs_model",)).axes]
    assert "tm: A1 − A0 (< 0: A1 better)" in titles  # short: one line
    arms = gaps.assign(model_a="A1-classmean", model_b="A0-classmean")
    titles = [ax.get_title() for ax in sweep_figure(arms, groups=("dvs_model",)).axes]
    assert "tm: A1-classmean − A0-classmean\n(< 0: A1-classmean better)" in titles
    assert all(len(line) <= 56 for title in titles for line in title.split("\n"))

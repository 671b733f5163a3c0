"""Hierarchical paired bootstrap: hand-worked estimates, coverage, invariants, verdicts."""

import numpy as np
import pandas as pd
import pytest

from rgbdvs.analysis.stats import (compare_pairs, draw, load_per_sample, paired_bootstrap, verdict,
                          write_csv)

TOD = ("morning", "noon", "evening", "night")


def synthetic_table(*, n=40, seeds=(5, 5), effect=0.0, seed_sd=0.01, noise_sd=0.02, sample_sd=0.05,
                    rng=None) -> pd.DataFrame:
    """TM = 0.2 + sample difficulty (shared by all runs) + run offset + noise; A gets `effect`."""
    rng = np.random.default_rng(0) if rng is None else rng
    difficulty = rng.normal(0, sample_sd, n)
    rows = []
    for model, k, shift in (("A1", seeds[0], effect), ("A0", seeds[1], 0.0)):
        for s in range(k):
            tm = 0.2 + shift + difficulty + rng.normal(0, seed_sd) + rng.normal(0, noise_sd, n)
            rows.append(pd.DataFrame({"set": "A", "model": model, "run_seed": s, "index": np.arange(n),
                                      "tm": tm, "mae": tm / 2, "iou": 1 - tm / 2,
                                      "time_of_day": [TOD[i % 4] for i in range(n)],
                                      "ego": np.where(np.arange(n) % 3 == 0, "still", "moving"),
                                      "weather": "sunny"}))
    return pd.concat(rows, ignore_index=True)


def row(result, metric="tm", condition="all", value="all"):
    sel = result[(result["metric"] == metric) & (result["condition"] == condition) & (result["value"] == value)]
    assert len(sel) == 1, sel
    return sel.iloc[0]


def test_hand_worked_two_seeds_three_samples():
    # A: seed 0 TM (0.1, 0.2, 0.3), seed 1 (0.3, 0.2, 0.1) → 0.2; B: (0.2,)*3 and (0.4,)*3 → 0.3.
    # Pole counts: A seed 0 inter (1, 2, 3) / union (2, 4, 12) → 6/18; seed 1 (0, 0, 3)/(3, 3, 3) → 3/9;
    # mean 1/3. B: both seeds (1, 1, 1)/(4, 4, 4) → 1/4. The mean of A's per-sample ratios
    # differs: seed 0 (1/2 + 1/2 + 1/4)/3 = 5/12, seed 1 1/3, mean 3/8.
    def run(model, s, tm, inter, union):
        return pd.DataFrame({"set": "A", "model": model, "run_seed": s, "index": [0, 1, 2], "tm": tm,
                             "mae": np.asarray(tm) / 2, "iou": 0.9, "iou_pole": np.asarray(inter) / np.asarray(union),
                             "inter_pole": inter, "union_pole": union})

    table = pd.concat([run("A1", 0, [0.1, 0.2, 0.3], [1, 2, 3], [2, 4, 12]),
                       run("A1", 1, [0.3, 0.2, 0.1], [0, 0, 3], [3, 3, 3]),
                       run("A0", 0, [0.2] * 3, [1] * 3, [4] * 3), run("A0", 1, [0.4] * 3, [1] * 3, [4] * 3)])
    result = paired_bootstrap(table, set_name="A", model_a="A1", model_b="A0", n_boot=200, conditions=(),
                              classes=("pole",))
    tm = row(result, "tm")
    assert tm["mean_a"] == pytest.approx(0.2) and tm["mean_b"] == pytest.approx(0.3)
    assert tm["difference"] == pytest.approx(-0.1)
    assert tm["ci_low"] <= -0.1 <= tm["ci_high"]
    pole = row(result, "iou_pole")
    assert pole["estimator"] == "ratio_of_sums"
    assert pole["mean_a"] == pytest.approx(1 / 3) and pole["mean_b"] == pytest.approx(0.25)
    assert pole["difference"] == pytest.approx(1 / 3 - 0.25)
    # Without counts the per-sample IoUs are averaged instead (and the estimator says so).
    no_counts = table.drop(columns=["inter_pole", "union_pole"])
    alt = row(paired_bootstrap(no_counts, set_name="A", model_a="A1", model_b="A0", n_boot=50, conditions=(),
                               classes=("pole",)), "iou_pole")
    assert alt["estimator"] == "sample_mean"
    assert alt["mean_a"] == pytest.approx(3 / 8)
    assert row(result, "iou_class_mean")["mean_a"] == pytest.approx(1 / 3)  # one class: its IoU


def test_known_effect_is_covered_and_excludes_zero():
    table = synthetic_table(effect=-0.03, seed_sd=0.003, rng=np.random.default_rng(1))
    result = paired_bootstrap(table, set_name="A", model_a="A1", model_b="A0", n_boot=1000, seed=0)
    tm = row(result, "tm")
    assert tm["ci_low"] < -0.03 < tm["ci_high"]
    assert tm["ci_high"] < 0
    assert tm["verdict"] == "held"  # lower TM is the paper's direction
    assert row(result, "iou")["verdict"] == "held"  # iou = 1 − tm/2: higher, also the paper's side


def test_no_effect_calibration():
    # 60 seeded null tables: the 95 % CI contains 0 in most, and its width tracks the
    # estimator's true spread, sd² = (seed_sd² + noise_sd²/n)(1/k_a + 1/k_b).
    n, k, seed_sd, noise_sd = 30, 8, 0.01, 0.02
    true_sd = np.sqrt((seed_sd ** 2 + noise_sd ** 2 / n) * (2 / k))
    covered, sds = [], []
    for rep in range(60):
        table = synthetic_table(n=n, seeds=(k, k), seed_sd=seed_sd, noise_sd=noise_sd,
                                rng=np.random.default_rng(100 + rep))
        tm = row(paired_bootstrap(table, set_name="A", model_a="A1", model_b="A0", n_boot=300, seed=rep,
                                  conditions=(), classes=()), "tm")
        covered.append(tm["ci_low"] <= 0 <= tm["ci_high"])
        sds.append(tm["boot_sd"])
    assert 0.85 <= np.mean(covered) <= 1.0
    # The seed level underestimates by sqrt((k-1)/k) ≈ 0.94 at k = 8.
    assert 0.8 <= np.mean(sds) / true_sd <= 1.1


def test_shared_sample_difficulty_cancels_exactly():
    # Pairing: adding the same per-sample offset to every run of both models changes nothing.
    table = synthetic_table(sample_sd=0.0, rng=np.random.default_rng(2))
    harder = table.copy()
    harder["tm"] += np.random.default_rng(9).normal(0, 0.3, 40)[harder["index"]]
    kwargs = dict(set_name="A", model_a="A1", model_b="A0", n_boot=300, seed=4, conditions=(), classes=())
    a, b = row(paired_bootstrap(table, **kwargs)), row(paired_bootstrap(harder, **kwargs))
    for col in ("difference", "ci_low", "ci_high"):
        assert a[col] == pytest.approx(b[col], abs=1e-12)


def test_subsets_hand_means_and_seeded():
    table = synthetic_table(rng=np.random.default_rng(3))
    kwargs = dict(set_name="A", model_a="A1", model_b="A0", n_boot=200, seed=7)
    result = paired_bootstrap(table, **kwargs)
    night = row(result, "tm", "time_of_day", "night")
    sel = table[table["time_of_day"] == "night"]
    by_model = sel.groupby(["model", "run_seed"])["tm"].mean().groupby("model").mean()
    assert night["n_samples"] == 10
    assert night["difference"] == pytest.approx(by_model["A1"] - by_model["A0"])
    assert set(result.loc[result["condition"] == "ego", "value"]) == {"moving", "still"}
    assert row(result, "tm", "ego", "still")["n_samples"] == 14
    again = paired_bootstrap(table, **kwargs)
    pd.testing.assert_frame_equal(result, again)
    other = paired_bootstrap(table, **{**kwargs, "seed": 8})
    assert row(other)["ci_low"] != row(result)["ci_low"]


def test_draws_are_multiplicities():
    d = draw(3, 5, 7, n_boot=50, rng=np.random.default_rng(0))
    assert d.seeds_a.shape == (50, 3) and d.seeds_b.shape == (50, 5) and d.samples.shape == (50, 7)
    assert (d.seeds_a.sum(1) == 3).all() and (d.seeds_b.sum(1) == 5).all() and (d.samples.sum(1) == 7).all()


def test_unpaired_test_sets_are_refused():
    table = synthetic_table()
    bad = table[~((table["model"] == "A0") & (table["run_seed"] == 2) & (table["index"] == 5))]
    with pytest.raises(ValueError, match="A0 seed 2 has 39 test samples"):
        paired_bootstrap(bad, set_name="A", model_a="A1", model_b="A0", n_boot=10)
    with pytest.raises(KeyError, match="model 'W-Net'"):
        paired_bootstrap(table, set_name="A", model_a="A1", model_b="W-Net", n_boot=10)


@pytest.mark.parametrize("low, high, direction, expected", [
    (-0.3, -0.1, "negative", "held"), (-0.3, -0.1, "positive", "refuted"),
    (0.1, 0.3, "positive", "held"), (0.1, 0.3, "negative", "refuted"),
    (-0.1, 0.1, "negative", "undecided"), (-0.1, 0.1, "positive", "undecided"),
    (0.0, 0.2, "positive", "undecided"), (-0.2, 0.0, "negative", "undecided"),
    (0.0, 0.0, "negative", "undecided"),
])
def test_verdict_truth_table(low, high, direction, expected):
    assert verdict(low, high, direction) == expected


def test_verdict_rejects_bad_input():
    with pytest.raises(KeyError, match="valid: negative, positive"):
        verdict(-1, 1, "lower")
    with pytest.raises(ValueError, match="reversed CI"):
        verdict(1, -1, "negative")
    with pytest.raises(ValueError, match="finite"):
        verdict(np.nan, 1, "negative")


def test_load_per_sample_and_csv(tmp_path):
    base = pd.DataFrame({"file_id": ["0.png", "1.png"], "set": "B", "index": [0, 1], "seed": 0,
                         "time_of_day": ["night", "noon"], "weather": "rainy", "ego_speed": [0.0, 3.2],
                         "tm": [0.2, 0.3], "mae": [0.1, 0.1], "iou": [0.9, 0.8]})
    base.to_csv(tmp_path / "B_A1_seed3_per_sample.csv", index=False)
    base.assign(tm=[0.25, 0.35]).to_csv(tmp_path / "B_W-Net_seed0_per_sample.csv", index=False)
    table = load_per_sample(tmp_path)
    assert sorted(set(zip(table["model"], table["run_seed"]))) == [("A1", 3), ("W-Net", 0)]
    assert list(table["ego"][:2]) == ["still", "moving"] and "data_seed" in table
    result = compare_pairs(table, n_boot=20, classes=())
    assert set(result["model_b"]) == {"W-Net"} and (result["verdict"] == "").all()  # "comparable": no verdict
    assert row(result)["difference"] == pytest.approx(-0.05)
    back = pd.read_csv(write_csv(result, tmp_path / "out" / "gaps.csv"))
    assert len(back) == len(result)
    (tmp_path / "notes_per_sample.csv").write_text("a\n1\n")
    with pytest.raises(ValueError, match="notes_per_sample.csv is not named"):
        load_per_sample(tmp_path)


def test_gap_figure_draws_one_point_per_row(tmp_path):
    from rgbdvs.analysis.gap_figure import gap_figure, panel_rows

    table = synthetic_table(rng=np.random.default_rng(5))
    table = pd.concat([table, table.assign(set="B")], ignore_index=True)
    for cls in ("pole", "road"):
        table[f"iou_{cls}"] = 1 - table["tm"] / (3 if cls == "road" else 5)
    result = compare_pairs(table, pairs=(("A1", "A0"),), claims_a_better=(True,), n_boot=50,
                           classes=("pole", "road"))
    fig = gap_figure(result, path=tmp_path / "gaps.png")
    gids = [line.get_gid() for ax in fig.axes for line in ax.lines if line.get_gid()]
    points = [g for g in gids if g.startswith("gap:")]
    # Per set: TM for all + 4 times of day + 2 ego states + 1 weather = 8; IoU: joint,
    # 2 classes and the class mean = 4.
    assert len(points) == 2 * (8 + 4) == len([g for g in gids if g.startswith("ci:")])
    left, right = panel_rows(result[result["set"] == "A"])
    assert len(left) == 8 and len(right) == 4
    assert "gap:A/A1-A0/time_of_day=night/tm" in points
    assert (tmp_path / "gaps.png").stat().st_size > 0
    with pytest.raises(ValueError, match="lacks column"):
        gap_figure(result.drop(columns=["ci_low"]))

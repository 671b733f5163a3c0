"""rgbdvs.claims.claim_rows / decide_claims: CI verdicts on hand-built per-sample tables."""

import math

import numpy as np
import pandas as pd
import pytest

from rgbdvs import stats
from rgbdvs.claims import claim_rows, claims_markdown, decide_claims, equivalence_verdict, paper_tm_gaps, seed_plan
from rgbdvs.welch import welch_half_width
from rgbdvs.runs import Results

N = 40  # samples: even index at night, odd by noon; sign of the "noise" flips every 2 samples


def _table(*, day=0.0, night=0.0, noise=0.0, wnet=0.0, wnet_noise=0.0, pole_a1=10, pole_a0=10, seeds=(0, 1, 2)):
    """A0/A1/W-Net per-sample rows of set A. A1's TM = A0's + day/night shift ± noise;
    W-Net's = A1's seed-mean − wnet ± wnet_noise; pole inter (of 100 union) per model."""
    i = np.arange(N)
    tod = np.where(i % 2 == 0, "night", "noon")
    sign = np.where((i // 2) % 2 == 0, 1.0, -1.0)
    base = 0.3 + 0.01 * (i % 7)
    rows = []

    def add(model, seed, tm, pole):
        for k in range(N):
            rows.append({"set": "A", "model": model, "run_seed": seed, "index": k, "time_of_day": tod[k],
                         "tm": tm[k], "mae": 0.05, "iou": 0.8, "inter_pole": pole, "union_pole": 100,
                         "inter_vehicle": 20, "union_vehicle": 100, "iou_pole": pole / 100, "iou_vehicle": 0.2})

    shift = np.where(tod == "night", night, day)
    for s in seeds:
        offset = 0.001 * (s - 1)  # small seed-to-seed spread, the same for both models
        add("A0", s, base + offset, pole_a0)
        add("A1", s, base + shift + noise * sign + offset, pole_a1)
    add("W-Net", 0, base + np.mean(shift) - wnet + wnet_noise * sign, 10)
    return pd.DataFrame(rows)


def _verdicts(table):
    frame = claim_rows(table, n_boot=400, seed=0)
    return dict(zip(frame["claim"].str.rsplit(" (", n=1).str[0], frame["verdict"]))


def test_held_where_the_ci_is_on_the_papers_side():
    v = _verdicts(_table(day=-0.02, night=-0.08, pole_a1=30, wnet=0.005))
    assert v["A1 has a lower TM than A0"] == "held"
    assert v["A1's advantage over A0 is larger at night"] == "held"
    assert v["A1 segments poles better than A0"] == "held"
    assert v["A1 and W-Net are comparable in TM"] == "held"  # |Δ| = 0.005 < 0.035 with a tight CI


def test_refuted_where_the_ci_is_on_the_other_side():
    v = _verdicts(_table(day=0.02, night=0.08, pole_a1=2, wnet=-0.2))
    assert v["A1 has a lower TM than A0"] == "refuted"
    assert v["A1's advantage over A0 is larger at night"] == "refuted"
    assert v["A1 segments poles better than A0"] == "refuted"
    assert v["A1 and W-Net are comparable in TM"] == "refuted"  # W-Net 0.2 better


def test_undecided_where_the_ci_holds_zero():
    v = _verdicts(_table(noise=0.05, wnet=-0.035, wnet_noise=0.1))
    assert v["A1 has a lower TM than A0"] == "undecided"
    assert v["A1's advantage over A0 is larger at night"] == "undecided"
    assert v["A1 segments poles better than A0"] == "undecided"  # identical counts: CI [0, 0]
    assert v["A1 and W-Net are comparable in TM"] == "undecided"  # CI across the margin


def test_a_bootstrap_verdict_needs_welchs_interval_too_at_few_seeds():
    # A1 better by 0.02 everywhere, but its three seeds spread ±0.015 (A0's do not). The bootstrap
    # sees the seed level through 3 values and excludes 0; Welch's t with 2 df does not.
    table = _table(day=-0.02, night=-0.02)
    a1 = table["model"] == "A1"
    table.loc[a1, "tm"] += table.loc[a1, "run_seed"].map({0: -0.015, 1: 0.0, 2: 0.015})
    tm = claim_rows(table, n_boot=400, seed=0).iloc[0]
    assert tm["quantity"] == "TM A1 − A0" and tm["ci_high"] < 0 and tm["bootstrap_verdict"] == "held"
    assert tm["t_low"] < 0 < tm["t_high"] and tm["verdict"] == "undecided"
    # per-seed means: A1 spread ±0.016 (its ±0.015 plus the ±0.001 offsets both models share), A0 ±0.001
    from rgbdvs.welch import t_quantile

    va, vb = 0.016 ** 2 / 3, 0.001 ** 2 / 3
    df = (va + vb) ** 2 / ((va ** 2 + vb ** 2) / 2)
    assert tm["t_high"] - tm["t_low"] == pytest.approx(2 * t_quantile(0.975, df) * np.sqrt(va + vb), rel=1e-6)


def test_night_contrast_equals_the_difference_of_the_two_gaps():
    table = _table(day=-0.01, night=-0.05)
    c = stats.night_day_contrast(table, set_name="A", model_a="A1", model_b="A0", n_boot=200)
    assert c["night_gap"] == pytest.approx(-0.05) and c["day_gap"] == pytest.approx(-0.01)
    assert c["contrast"] == pytest.approx(-0.04)
    # no noise, equal seed offsets: every replicate gives the same contrast
    assert c["ci_low"] == pytest.approx(-0.04) and c["ci_high"] == pytest.approx(-0.04)
    with pytest.raises(ValueError, match="no night test samples"):
        stats.night_day_contrast(table, set_name="A", model_a="A1", model_b="A0", night=("dusk",))


def test_equivalence_verdict_bounds():
    assert equivalence_verdict(-0.01, 0.02, 0.035) == "held"
    assert equivalence_verdict(0.04, 0.1, 0.035) == "refuted"
    assert equivalence_verdict(-0.2, -0.05, 0.035) == "refuted"
    assert equivalence_verdict(0.0, 0.05, 0.035) == "undecided"


def _log(val_tm):
    return pd.DataFrame({"epoch": range(1, len(val_tm) + 1), "val_tm": val_tm})


def test_training_basis_counts_runs_whose_best_epoch_is_late():
    from rgbdvs.claims import training_basis
    from rgbdvs.runs import RunTag

    early = _log([0.5, 0.3, 0.2, 0.25, 0.26, 0.27, 0.28, 0.29, 0.3, 0.31])  # best at epoch 3 of 10
    late = _log([0.5, 0.4, 0.3, 0.2, 0.19, 0.18, 0.17, 0.16, 0.15, 0.14])  # best at the last epoch
    ninth = _log([0.5, 0.4, 0.3, 0.2, 0.19, 0.18, 0.17, 0.16, 0.10, 0.14])  # best at epoch 9: in the last 20 %
    assert training_basis({RunTag("A", "A0", 0): early}).startswith("converged (10 epochs; ")
    text = training_basis({RunTag("A", "A0", 0): early, RunTag("A", "A1", 0): late, RunTag("B", "A1", 0): ninth,
                           RunTag("A", "W-Net", 0): late})  # W-Net is not counted
    assert text == "under-trained baseline (10 epochs; best epoch in the last 20% in 2 of 3 runs, the last one in 1)"
    # few epochs: the last 20 % of 4 epochs is epoch 4, of 5 epochs epoch 5 (not 4)
    assert training_basis({RunTag("A", "A0", 0): _log([0.5, 0.4, 0.3, 0.2])}).startswith("under-trained baseline")
    assert training_basis({RunTag("A", "A0", 0): _log([0.5, 0.4, 0.3, 0.2, 0.25])}).startswith("converged")


def test_wnet_basis_is_per_set_and_uses_the_same_late_best_rule():
    from rgbdvs.claims import wnet_basis
    from rgbdvs.runs import RunTag

    early = _log([0.5, 0.3, 0.2, 0.25, 0.26, 0.27, 0.28, 0.29, 0.3, 0.31])  # best at epoch 3 of 10
    ninth = _log([0.5, 0.4, 0.3, 0.2, 0.19, 0.18, 0.17, 0.16, 0.10, 0.14])  # best at epoch 9: in the last 20 %
    logs = {RunTag("A", "W-Net", 0): ninth, RunTag("B", "W-Net", 0): early, RunTag("A", "A1", 0): early}
    assert wnet_basis(logs, "A") == "W-Net under-trained: best epoch 9 of 10"
    assert wnet_basis(logs, "B") == "W-Net converged: best epoch 3 of 10"
    assert wnet_basis({RunTag("A", "A1", 0): early}, "A") == ""  # no W-Net run: nothing to say


def test_decide_claims_labels_the_medium_baseline(tmp_path):
    from rgbdvs.runs import load_results

    medium = load_results("medium")  # the committed under-trained runs: 12 epochs, best mostly at the last
    table = _table(day=-0.02, night=-0.08)
    for (s, m, seed), rows in table.groupby(["set", "model", "run_seed"]):
        rows.drop(columns=["set", "model", "run_seed"]).to_csv(tmp_path / f"{s}_{m}_seed{seed}_per_sample.csv",
                                                              index=False)
    results = Results(scale="medium", path=tmp_path, table1=None, test_results=None, logs=medium.logs, eval={},
                      provenance=None)
    frame = decide_claims(results, n_boot=200, eval_dir=tmp_path)
    (basis,) = set(frame["basis"])
    assert basis.startswith("under-trained baseline (12 epochs; best epoch in the last 20% in ")
    assert set(frame["verdict"]) <= set(stats.VERDICTS)


def test_speed_claims_only_for_the_models_table1_has():
    from rgbdvs.claims import _speed_rows

    def table1(rows):
        return pd.DataFrame(rows, columns=["dataset", "model", "fps"])  # Table 1's columns that matter

    # set A without W-Net (a scale where it has not run yet), set B complete: A0 slower than A1 there
    rows = _speed_rows(table1([("test_A", "A0", 98.0), ("test_A", "A1", 78.0),
                                ("test_B", "A0", 50.0), ("test_B", "A1", 60.0), ("test_B", "W-Net", 20.0)]))
    got = {r["claim"]: (r["verdict"], r["note"]) for r in rows}
    assert got == {"A0 is faster than A1 (test_A)": ("held", "A0 98.0, A1 78.0 FPS"),
                   "A0 is faster than A1 (test_B)": ("did not hold", "A0 50.0, A1 60.0 FPS"),
                   "one A1 is faster than four W-Nets (test_B)": ("held", "A1 60.0, W-Net 20.0 FPS")}


def test_speed_claims_compare_fps_only_from_one_machine():
    from rgbdvs.claims import _speed_rows

    intel, amd = "Intel(R) Xeon(R) Processor (2 logical CPUs)", "AMD EPYC (2 logical CPUs)"
    table1 = pd.DataFrame([("test_A", "A0", 98.0, intel), ("test_A", "A1", 78.0, intel), ("test_A", "W-Net", 20.0, amd),
                           ("test_B", "A0", 50.0, intel), ("test_B", "A1", 60.0, f"{amd}; {intel}")],
                          columns=["dataset", "model", "fps", "fps_device"])
    got = {r["claim"]: (r["verdict"], r["note"]) for r in _speed_rows(table1)}
    assert got["A0 is faster than A1 (test_A)"] == ("held", "A0 98.0, A1 78.0 FPS")  # one machine: decided
    # W-Net timed on another machine, and set B's A1 seeds on two: no verdict from those numbers
    assert got["one A1 is faster than four W-Nets (test_A)"] == (
        "not comparable: measured on different machines", f"A1 78.0, W-Net 20.0 FPS (A1 on {intel}; W-Net on {amd})")
    assert got["A0 is faster than A1 (test_B)"][0] == "not comparable: measured on different machines"


def test_speed_claims_from_runs_decide_on_the_machine_both_models_were_timed_on():
    from rgbdvs.claims import _speed_rows

    intel, amd = "Intel(R) Xeon(R) Processor (2 logical CPUs)", "AMD EPYC (2 logical CPUs)"
    runs = pd.DataFrame([("test_A", "A0", 0, 98.0, intel), ("test_A", "A0", 1, 100.0, intel),
                         ("test_A", "A1", 0, 80.0, intel), ("test_A", "A1", 1, 78.0, intel),
                         ("test_A", "A1", 2, 22.0, amd),  # a seed timed on a slower machine
                         ("test_A", "W-Net", 0, 15.0, amd),
                         ("test_B", "A0", 0, 40.0, amd), ("test_B", "A0", 1, 96.0, intel),
                         ("test_B", "A1", 0, 30.0, amd), ("test_B", "A1", 1, 28.0, amd), ("test_B", "A1", 2, 99.0, intel)],
                        columns=["dataset", "model", "seed", "fps", "fps_device"])
    got = {r["claim"]: (r["verdict"], r["note"]) for r in _speed_rows(runs)}
    # set A: only the Intel machine timed both; the AMD seed would have pulled A1's mean to 60.0
    assert got["A0 is faster than A1 (test_A)"] == (
        "held", f"A0 99.0, A1 79.0 FPS on {intel} (A0 2 of 2 runs, A1 2 of 3: the rest were timed on other machines)")
    # A1 and W-Net share the AMD machine through A1's third seed: 22.0 against 15.0
    assert got["one A1 is faster than four W-Nets (test_A)"][0] == "held"
    assert got["one A1 is faster than four W-Nets (test_A)"][1].startswith(f"A1 22.0, W-Net 15.0 FPS on {amd}")
    # set B: both machines timed both models; the AMD one timed more runs (3 of 5) and decides
    assert got["A0 is faster than A1 (test_B)"] == (
        "held", f"A0 40.0, A1 29.0 FPS on {amd} (A0 1 of 2 runs, A1 2 of 3: the rest were timed on other machines)")
    # every run on one machine: the plain note, as from Table 1
    assert _speed_rows(runs[runs["fps_device"] == intel].iloc[:4])[0]["note"] == "A0 99.0, A1 79.0 FPS"


def test_table1_keeps_each_fps_cell_to_one_machine_and_names_the_rest():
    from rgbdvs.tables import table1, to_markdown

    runs = pd.DataFrame([{"dataset": "test_A", "model": "A1", "seed": seed, "tm": 0.2, "mae": 0.1, "iou": 0.9,
                          "tm_var": 0.0, "mae_var": 0.0, "iou_var": 0.0, "fps": fps, "fps_device": device}
                         for seed, fps, device in ((0, 80.0, "b"), (1, 20.0, "a"), (2, 70.0, "b"))])
    row = table1(runs).iloc[0]  # machine b timed two of the three runs: its mean, not 56.7 over both machines
    assert (row["fps"], row["fps_device"], row["fps_runs"]) == (75.0, "b", 2)
    assert row["fps_elsewhere"] == "1 run at 20.0 FPS on a"
    assert "fps_device" not in table1(runs.drop(columns="fps_device"))  # older results: no column
    assert table1(runs.drop(columns="fps_device"))["fps"].iloc[0] == 170.0 / 3
    # W-Net timed only on c: its cell is c's; the table's machine stays b (more runs)
    two = pd.concat([runs, runs.iloc[:1].assign(model="W-Net", fps=15.0, fps_device="c")], ignore_index=True)
    assert table1(two).set_index("model").loc["W-Net", ["fps", "fps_device", "fps_runs"]].tolist() == [15.0, "c", 1]
    assert to_markdown(table1(two)).splitlines()[-1].endswith(
        "Our FPS compare only within one machine: a cell is the mean over the row's runs timed on b, "
        "except W-Net (test A) on c; runs timed on other machines are left out of their cell: "
        "A1 (test A): 1 run at 20.0 FPS on a; the paper's are on an RTX 3090.")
    older = table1(two).drop(columns=["fps_runs", "fps_elsewhere"])  # a table1.csv from before those columns
    assert to_markdown(older).splitlines()[-1].endswith("(see provenance.json), the paper's on an RTX 3090.")
    one = table1(runs[runs["fps_device"] == "b"])  # one machine, nothing left out: the plain sentence
    assert to_markdown(one).splitlines()[-1].endswith("Our FPS is measured on this run's device (see provenance.json), "
                                                      "the paper's on an RTX 3090.")


def test_one_seed_per_model_is_never_decided():
    frame = claim_rows(_table(day=-0.05, night=-0.05, seeds=(0,)), n_boot=200, seed=0)
    tm = frame.iloc[0]
    assert tm["bootstrap_verdict"] == "held" and tm["verdict"] == "undecided" and "no seed level" in tm["note"]
    wnet = frame[frame["quantity"] == "TM A1 − W-Net"].iloc[0]
    assert wnet["verdict"] in stats.VERDICTS  # the equivalence row keeps its own rule


def test_night_claim_is_undecided_without_night_or_day_samples():
    table = _table(day=-0.02, night=-0.05)
    days_only = table[table["time_of_day"] == "noon"]
    row = claim_rows(days_only, n_boot=50, seed=0).set_index("quantity").loc["(TM A1 − A0 at night) − (by day)"]
    assert row["verdict"] == "undecided" and np.isnan(row["estimate"]) and "no night or no day" in row["note"]
    assert _verdicts(table)["A1's advantage over A0 is larger at night"] == "held"  # both present: decided


def test_paper_tm_gaps_are_table_1s():
    assert paper_tm_gaps() == {"A": -0.008, "B": -0.007}  # 0.188 − 0.196, 0.186 − 0.193


def test_seed_plan_reads_the_seed_spread_the_claims_use():
    # seeds 0-4: both models' seed means spread by 0.001·(s − 1), SD 0.001·√2.5; A1 = A0 − 0.05
    plan = seed_plan(_table(day=-0.02, night=-0.08, seeds=(0, 1, 2, 3, 4)), planned_seeds=8,
                     paper_gaps={"A": -0.0015}).set_index("quantity")
    tm, sd = plan.loc["TM A1 − A0"], 0.001 * math.sqrt(2.5)
    assert (tm["seeds_a1"], tm["seeds_a0"]) == (5, 5)
    assert tm["estimate"] == pytest.approx(-0.05) and tm["sd_a1"] == pytest.approx(sd) == tm["sd_a0"]
    # Welch with 5 seeds each: se = sd·√(2/5), df = 8, t = 2.3060
    assert tm["half_width_now"] == pytest.approx(2.3060 * sd * math.sqrt(0.4), rel=1e-4)
    assert tm["half_width_planned"] == pytest.approx(welch_half_width(sd, sd, 8))
    # the paper's gap of 0.0015: k = 3 gives 2.7764·sd·√(2/3) = 0.0036, k = 6 gives 2.2281·sd·√(1/3) = 0.0020,
    # k = 8 gives 2.1448·sd·√(1/4) = 0.0017, k = 9 gives 2.1199·sd·√(2/9) = 0.00158, k = 10: 0.00149
    assert tm["seeds_for_paper_gap"] == 10 and tm["seeds_for_estimate"] == 2
    night = plan.loc["(TM A1 − A0 at night) − (by day)"]
    assert night["estimate"] == pytest.approx(-0.06) and night["sd_a1"] == pytest.approx(0.0, abs=1e-12)
    assert pd.isna(night["paper_gap"]) and pd.isna(night["seeds_for_paper_gap"])


def test_seed_plan_leaves_out_a_set_with_one_seed_of_a_model():
    assert seed_plan(_table(seeds=(0,))).empty


def test_claim_notes_and_markdown_print_a_true_minus_sign():
    frame = claim_rows(_table(day=-0.02, night=-0.08), n_boot=200, seed=0)
    note = frame.loc[frame["claim"].str.startswith("A1's advantage over A0 is larger at night"), "note"].iloc[0]
    assert "night gap −0.0800" in note and "day gap −0.0200" in note
    frame.insert(0, "basis", "converged (73–152 epochs)")
    markdown = claims_markdown(frame)
    assert "−0.0500 [" in markdown and not any(f"-{d}" in markdown for d in "0123456789")


def _arms(table, *, pole_a1=30, pole_a0=2, seeds=(0,)):
    """``table`` plus class-mean arms: the A1 arm's pole intersections ``pole_a1`` (of 100), the A0 arm's ``pole_a0``."""
    arms = []
    for model, pole in (("A1-classmean", pole_a1), ("A0-classmean", pole_a0)):
        for s in seeds:
            rows = table[(table["model"] == "A0") & (table["run_seed"] == 0)].copy()
            rows["model"], rows["run_seed"] = model, s
            rows["inter_pole"], rows["iou_pole"] = pole + s, (pole + s) / 100
            arms.append(rows)
    return pd.concat([table, *arms], ignore_index=True)


def test_the_class_mean_arms_get_their_own_thin_object_rows():
    frame = claim_rows(_arms(_table()), n_boot=400, seed=0)
    arms = frame[frame["claim"].str.contains("both with the class-mean Dice")]
    assert list(arms["quantity"]) == ["IoU pole A1-classmean − A0-classmean", "IoU vehicle A1-classmean − A0-classmean"]
    pole = arms.iloc[0]
    assert pole["claim"] == "A1 segments poles better than A0, both with the class-mean Dice (test_A)"
    assert pole["estimate"] == pytest.approx(0.28) and pole["ci_low"] == pytest.approx(0.28)
    # one seed an arm: the bootstrap excludes 0, but no CI across trainings can, so it stays undecided
    assert pole["bootstrap_verdict"] == "held" and pole["verdict"] == "undecided"
    assert pole["note"] == "IoU A0-classmean 0.020, A1-classmean 0.300; one seed of a model: no seed level, undecided"
    # the paper's-loss rows are those of the table without the arms
    plain = claim_rows(_table(), n_boot=400, seed=0)
    pd.testing.assert_frame_equal(frame.iloc[:len(plain)], plain)


def test_the_class_mean_arms_decide_with_seeds_on_both_sides():
    # three seeds an arm, pole IoU 0.30–0.32 against 0.02–0.04: Welch's interval excludes 0 as well
    pole = claim_rows(_arms(_table(), seeds=(0, 1, 2)), n_boot=400, seed=0).set_index("quantity").loc[
        "IoU pole A1-classmean − A0-classmean"]
    assert pole["verdict"] == "held" and 0 < pole["t_low"] < pole["estimate"] < pole["t_high"]
    refuted = claim_rows(_arms(_table(), pole_a1=2, pole_a0=30, seeds=(0, 1, 2)), n_boot=400, seed=0)
    assert refuted.set_index("quantity").loc["IoU pole A1-classmean − A0-classmean", "verdict"] == "refuted"

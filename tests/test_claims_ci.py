"""rgbdvs.analysis.claims: verdicts over seeds on seeded null and non-null per-sample tables, the training ledger, speed."""

import math

import numpy as np
import pandas as pd
import pytest

from rgbdvs.analysis import stats
from rgbdvs.analysis.claims import (Claim, basis_line, claim_rows, claims_markdown, claims_table, decide, fit_table,
                           paper_tm_gaps, scale_stops, seed_plan, training_ledger)
from rgbdvs.runs import RunTag
from rgbdvs.analysis.welch import pooled_welch, seeds_for_power, welch_half_width, welch_interval, welch_power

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


def test_night_contrast_equals_the_difference_of_the_two_gaps():
    table = _table(day=-0.01, night=-0.05)
    c = stats.night_day_contrast(table, set_name="A", model_a="A1", model_b="A0", n_boot=200)
    assert c["night_gap"] == pytest.approx(-0.05) and c["day_gap"] == pytest.approx(-0.01)
    assert c["contrast"] == pytest.approx(-0.04)
    # no noise, equal seed offsets: every replicate gives the same contrast
    assert c["ci_low"] == pytest.approx(-0.04) and c["ci_high"] == pytest.approx(-0.04)
    with pytest.raises(ValueError, match="no night test samples"):
        stats.night_day_contrast(table, set_name="A", model_a="A1", model_b="A0", night=("dusk",))


def test_speed_claims_only_for_the_models_table1_has():
    from rgbdvs.analysis.claims import _speed_rows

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
    from rgbdvs.analysis.claims import _speed_rows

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
    from rgbdvs.analysis.claims import _speed_rows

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
    from rgbdvs.analysis.tables import OUR_FPS, table1, to_markdown

    runs = pd.DataFrame([{"dataset": "test_A", "model": "A1", "seed": seed, "tm": 0.2, "mae": 0.1, "iou": 0.9,
                          "tm_var": 0.0, "mae_var": 0.0, "iou_var": 0.0, "fps": fps, "fps_device": device}
                         for seed, fps, device in ((0, 80.0, "b"), (1, 20.0, "a"), (2, 70.0, "b"))])
    row = table1(runs).iloc[0]  # machine b timed two of the three runs: its mean, not 56.7 over both machines
    assert (row["fps"], row["fps_device"], row["fps_runs"]) == (75.0, "b", 2)
    assert row["fps_elsewhere"] == "1 run at 20.0 FPS on a"
    assert "fps_device" not in table1(runs.drop(columns="fps_device"))  # results without fps_device: no column
    assert table1(runs.drop(columns="fps_device"))["fps"].iloc[0] == 170.0 / 3
    # W-Net timed only on c: its cell is c's; the table's machine stays b (more runs)
    two = pd.concat([runs, runs.iloc[:1].assign(model="W-Net", fps=15.0, fps_device="c")], ignore_index=True)
    assert table1(two).set_index("model").loc["W-Net", ["fps", "fps_device", "fps_runs"]].tolist() == [15.0, "c", 1]
    assert to_markdown(table1(two)).splitlines()[-1].endswith(
        "Our FPS compare only within one machine: a cell is the mean over the row's runs timed on b, "
        "except W-Net (test A) on c; runs timed on other machines are left out of their cell: "
        "A1 (test A): 1 run at 20.0 FPS on a; the paper's are on an RTX 3090.")
    older = table1(two).drop(columns=["fps_runs", "fps_elsewhere"])  # a table1.csv without those columns
    assert to_markdown(older).splitlines()[-1].endswith(f"{OUR_FPS}, the paper's on an RTX 3090.")
    one = table1(runs[runs["fps_device"] == "b"])  # one machine, nothing left out: the plain sentence
    assert to_markdown(one).splitlines()[-1].endswith(f"{OUR_FPS}, the paper's on an RTX 3090.")


def test_paper_tm_gaps_are_table_1s():
    assert paper_tm_gaps() == {"A": -0.008, "B": -0.007}  # 0.188 − 0.196, 0.186 − 0.193




def _seeded(*, gap=0.0, seed_sd=0.01, seeds=5, rng=0, set_name="A", pole=(10, 10), wnet=True):
    """A0/A1 (and one W-Net seed) per-sample rows of one set: each seed's TM is the model's level
    (A1: A0's + ``gap``) plus a seed offset drawn with SD ``seed_sd`` and a little sample noise."""
    rng = np.random.default_rng(rng)
    i = np.arange(N)
    tod = np.where(i % 2 == 0, "night", "noon")
    base = 0.3 + 0.01 * (i % 7)
    rows = []
    models = [("A0", 0.0, seeds, pole[1]), ("A1", gap, seeds, pole[0])] + ([("W-Net", 0.0, 1, 10)] if wnet else [])
    for model, level, k, inter in models:
        for s in range(k):
            tm = base + level + rng.normal(0, seed_sd) + rng.normal(0, 0.002, N)
            rows += [{"set": set_name, "model": model, "run_seed": s, "index": n, "time_of_day": tod[n], "tm": tm[n],
                      "mae": 0.05, "iou": 0.8, "inter_pole": inter, "union_pole": 100, "inter_vehicle": 20,
                      "union_vehicle": 100, "iou_pole": inter / 100, "iou_vehicle": 0.2} for n in range(N)]
    return pd.DataFrame(rows)


def _tm_row(table, **kwargs):
    frame = claim_rows(table, n_boot=100, seed=0, **kwargs)
    return frame[frame["quantity"] == "TM A1 − A0"].iloc[0]


def _seed_tm(table, model):
    return table[table["model"] == model].groupby("run_seed")["tm"].mean().to_numpy()


def test_held_and_refuted_where_welchs_interval_excludes_zero():
    held = _tm_row(_seeded(gap=-0.05, seed_sd=0.005))
    assert held["verdict"] == "held" and held["ci_high"] < 0
    refuted = _tm_row(_seeded(gap=0.05, seed_sd=0.005))
    assert refuted["verdict"] == "refuted" and refuted["ci_low"] > 0
    assert refuted["bound_text"].startswith("A1's advantage < −0.0")  # the advantage bound lies below 0


def test_headline_interval_is_welchs_over_the_seed_means_and_the_bootstrap_is_secondary():
    table = _seeded(gap=-0.01, seed_sd=0.01, rng=4)
    row = _tm_row(table)
    a1, a0 = _seed_tm(table, "A1"), _seed_tm(table, "A0")
    direct = welch_interval(a1, a0)
    assert (row["estimate"], row["ci_low"], row["ci_high"]) == pytest.approx(
        (a1.mean() - a0.mean(), direct["ci_low"], direct["ci_high"]))
    assert np.isfinite(row["boot_low"]) and row["boot_low"] < row["estimate"] < row["boot_high"]
    assert 0 < row["p_perm"] <= 1 and row["p_perm"] * 252 == pytest.approx(round(row["p_perm"] * 252))  # k/252


def test_smaller_than_claimed_where_the_bound_lies_below_the_papers_effect():
    # no true gap, tight seeds: the advantage is bounded well below the paper's 0.008 on set A
    row = _tm_row(_seeded(gap=0.0, seed_sd=0.001, rng=1))
    assert row["verdict"] == "smaller than claimed" and row["bound"] < -paper_tm_gaps()["A"]
    assert row["bound_text"] == f"A1's advantage < {row['bound']:.4f} TM, 95 %".replace("-", "−")
    assert row["p_vs_claim"] < 0.05 and "power" in row["note"]


def test_equivalent_within_the_declared_margin_where_the_papers_effect_is_not_excluded():
    row = _tm_row(_seeded(gap=0.0, seed_sd=0.01, rng=0))
    assert row["bound"] > -paper_tm_gaps()["A"]  # 0.008 not excluded ...
    assert row["verdict"] == "equivalent (±0.035 TM)"  # ... but the gap lies inside ±0.035 (TOST)
    assert max(abs(row["estimate"] - 0), abs(row["ci_low"]), abs(row["ci_high"])) < 0.035


def test_undecided_rows_state_the_power_and_the_seeds_for_80_percent():
    table = _seeded(gap=0.0, seed_sd=0.04, rng=3)
    row = _tm_row(table)
    assert row["verdict"] == "undecided"
    sd1, sd0 = np.std(_seed_tm(table, "A1"), ddof=1), np.std(_seed_tm(table, "A0"), ddof=1)
    assert row["power"] == pytest.approx(welch_power(sd1, sd0, 5, 5, 0.008))
    assert row["seeds_for_power"] == seeds_for_power(sd1, sd0, 0.008)
    assert f"power {100 * row['power']:.0f} % at 5 + 5 seeds; {row['seeds_for_power']} seeds per model" in row["note"]


def test_on_seeded_null_tables_welchs_verdicts_err_at_their_level():
    claim = Claim("A1 has a lower TM than A0", "A1", "A0", "TM A1 − A0", "TM", "negative", paper_effect=0.01)
    rng = np.random.default_rng(7)
    decided, short = [], []
    for _ in range(300):
        null = decide(claim, rng.normal(0, 0.01, 5), rng.normal(0, 0.01, 5))
        decided.append(null["verdict"] in ("held", "refuted"))
        # a true advantage exactly the paper's: "smaller than claimed" is then a one-sided 5 % error
        at_paper = decide(claim, rng.normal(-0.01, 0.01, 5), rng.normal(0, 0.01, 5))
        short.append(at_paper["verdict"] in ("smaller than claimed", "refuted"))
    assert 0.02 <= np.mean(decided) <= 0.09 and np.mean(short) <= 0.09


def test_one_seed_is_undecided_and_a_baseline_that_does_not_fit_is_not_tested():
    one = _tm_row(_seeded(gap=-0.05, seed_sd=0.005, seeds=1))
    assert one["verdict"] == "undecided (one seed)" and one["bound_text"] == "no bound: one seed of A1, A0"
    assert one["boot_high"] < 0  # the bootstrap alone would have "held" it
    table = _seeded(gap=-0.01, seed_sd=0.005)
    fits = {("A", "A1"): 0.10, ("A", "A0"): 0.11, ("A", "W-Net"): 0.14}
    frame = claim_rows(table, n_boot=100, seed=0, train_tm=fits).set_index("quantity")
    assert frame.loc["TM A1 − W-Net", "verdict"] == "undecided (one seed)"  # within 0.05: tested, one seed
    misfit = claim_rows(table, n_boot=100, seed=0, train_tm={**fits, ("A", "W-Net"): 0.40}).set_index("quantity")
    assert misfit.loc["TM A1 − W-Net", "verdict"] == "not tested: baseline does not fit (training TM 0.400 against 0.100)"
    assert misfit.loc["TM A1 − A0", "verdict"] == frame.loc["TM A1 − A0", "verdict"]  # A0 fits: the rule leaves it


def test_each_wnet_arm_has_its_own_comparable_claim_and_only_the_one_that_fits_is_tested():
    table = _seeded(gap=-0.01, seed_sd=0.005, rng=3)
    a1 = table[table["model"] == "A1"]
    sgd = a1.assign(model="W-Net-sgd", tm=a1["tm"] + 0.01)  # A1's seeds, 0.01 TM worse: within ±0.035
    table = pd.concat([table, sgd], ignore_index=True)
    fits = {("A", "A1"): 0.10, ("A", "A0"): 0.11, ("A", "W-Net"): 0.39, ("A", "W-Net-sgd"): 0.13}
    frame = claim_rows(table, n_boot=100, seed=0, train_tm=fits).set_index("quantity")
    assert frame.loc["TM A1 − W-Net", "verdict"].startswith("not tested: baseline does not fit")
    row = frame.loc["TM A1 − W-Net-sgd"]
    assert row["claim"] == "A1 and W-Net (A0/A1's recipe) are comparable in TM (test_A)"
    assert row["estimate"] == pytest.approx(-0.01) and row["verdict"] == "held"
    unfit = claim_rows(table, n_boot=100, seed=0, train_tm={**fits, ("A", "W-Net-sgd"): 0.16}).set_index("quantity")
    assert unfit.loc["TM A1 − W-Net-sgd", "verdict"].startswith("not tested: baseline does not fit")
    assert "TM A1 − W-Net-sgd-zerohead" not in frame.index  # an arm without runs has no row


def test_the_zero_head_arm_has_its_own_comparable_claim():
    table = _seeded(gap=-0.01, seed_sd=0.005, rng=3)
    a1 = table[table["model"] == "A1"]
    table = pd.concat([table, a1.assign(model="W-Net-sgd-zerohead", tm=a1["tm"] + 0.01)], ignore_index=True)
    fits = {("A", "A1"): 0.10, ("A", "A0"): 0.11, ("A", "W-Net"): 0.39, ("A", "W-Net-sgd-zerohead"): 0.12}
    row = claim_rows(table, n_boot=100, seed=0, train_tm=fits).set_index("quantity").loc["TM A1 − W-Net-sgd-zerohead"]
    assert row["claim"] == "A1 and W-Net (A0/A1's recipe, zero-initialised depth head) are comparable in TM (test_A)"
    assert row["estimate"] == pytest.approx(-0.01) and row["verdict"] == "held"


def test_a_class_neither_model_segments_is_not_tested():
    frame = claim_rows(_seeded(pole=(0, 0)), n_boot=100, seed=0).set_index("quantity")
    assert frame.loc["IoU pole A1 − A0", "verdict"] == "not tested: neither model segments poles (IoU < 0.01)"
    held = claim_rows(_seeded(pole=(30, 10)), n_boot=100, seed=0).set_index("quantity")
    assert held.loc["IoU pole A1 − A0", "verdict"] == "held"


def test_both_sets_pool_by_inverse_variance():
    table = pd.concat([_seeded(gap=-0.01, seed_sd=0.02, rng=5), _seeded(gap=0.004, seed_sd=0.005, rng=6, set_name="B")])
    frame = claim_rows(table, n_boot=100, seed=0)
    row = frame[frame["claim"] == "A1 has a lower TM than A0 (both sets)"].iloc[0]
    parts = [welch_interval(_seed_tm(table[table["set"] == s], "A1"), _seed_tm(table[table["set"] == s], "A0"))
             for s in "AB"]
    pooled = pooled_welch(parts)
    assert (row["estimate"], row["ci_low"], row["ci_high"]) == pytest.approx(
        (pooled["difference"], pooled["ci_low"], pooled["ci_high"]))
    assert pooled["share"][1] > 0.8  # set B's tighter seeds weigh more


def _log(val_tm, *, train_tm=None):
    n = len(val_tm)
    return pd.DataFrame({"epoch": range(1, n + 1), "val_tm": val_tm, "train_tm": train_tm or [0.1] * n,
                         "seconds": [60.0] * n})


def test_training_ledger_says_how_each_run_ended_and_the_basis_counts_them():
    stopped = _log([0.5, 0.3, 0.2, 0.25, 0.26, 0.27], train_tm=[0.6, 0.4, 0.15, 0.1, 0.1, 0.1])  # best 3, 3 after
    capped = _log([0.5, 0.4, 0.3, 0.2, 0.19, 0.18])  # still improving at the cap
    logs = {RunTag("A", "A0", 0): stopped, RunTag("A", "A1", 0): capped, RunTag("A", "W-Net", 0): capped}
    stops = {RunTag("A", "A0", 0): (3, 6), RunTag("A", "A1", 0): (3, 6), RunTag("A", "W-Net", 0): (3, 6)}
    ledger = training_ledger(logs, stops).set_index("run")
    assert ledger.loc["A_A0_seed0", ["epochs", "best_epoch", "stop"]].tolist() == [6, 3, "early stop"]
    assert ledger.loc["A_A0_seed0", "train_tm_at_best"] == 0.15 and ledger.loc["A_A0_seed0", "minutes"] == 6.0
    assert ledger.loc["A_A1_seed0", "stop"] == "epoch cap"
    assert basis_line(ledger.reset_index()) == ("A0/A1: 1 of 2 early-stopped, 1 at the 6-epoch cap; "
                                                "W-Net: 0 of 1 early-stopped, 1 at the 6-epoch cap")
    assert fit_table(ledger.reset_index())[("A", "A0")] == 0.15
    logs[RunTag("A", "W-Net-sgd", 0)], stops[RunTag("A", "W-Net-sgd", 0)] = stopped, (3, 300)
    assert basis_line(training_ledger(logs, stops)).endswith("; W-Net by A0/A1's recipe: 1 of 1 early-stopped")


def test_the_scales_stops_are_each_arms_patience_and_cap():
    tags = [RunTag("A", m, 0) for m in ("A0", "A1-classmean", "W-Net", "W-Net-sgd")]
    assert scale_stops("converged", tags) == {tags[0]: (35, 200), tags[1]: (35, 200), tags[2]: (35, 30),
                                              tags[3]: (35, 300)}


def test_claims_table_markdown_prints_every_column_with_true_minus_signs():
    table = _seeded(gap=-0.02, seed_sd=0.005)
    tags = [RunTag("A", m, s) for m, k in (("A0", 5), ("A1", 5), ("W-Net", 1)) for s in range(k)]
    logs = {t: _log([0.5, 0.3, 0.2, 0.25, 0.26, 0.27]) for t in tags}
    machine = "AMD EPYC [AVX2, AVX512, AVX512-BF16, no AMX], 2 threads"  # commas, no ";": one machine
    fps = pd.DataFrame([("test_A", "A0", 40.0, machine), ("test_A", "A1", 30.0, machine), ("test_A", "W-Net", 10.0, machine)],
                       columns=["dataset", "model", "fps", "fps_device"])
    frame = claims_table(table, fps=fps, logs=logs, stops={t: (3, 200) for t in tags}, n_boot=100)
    assert frame["basis"].iloc[0] == "A0/A1: 10 of 10 early-stopped; W-Net: 1 of 1 early-stopped"
    speed = frame[frame["quantity"] == "FPS"]
    assert (speed["verdict"] == "held").all() and speed["note"].str.endswith(f" FPS on {machine}").all()
    markdown = claims_markdown(frame)
    lines = markdown.splitlines()
    assert lines[0] == f"Training: {frame['basis'].iloc[0]}." and len(lines) == 4 + len(frame) + 2
    assert all(line.count(" | ") == 7 for line in lines[2:-2])
    assert "A1's advantage < 0.0" in markdown and not any(f"-{d}" in markdown for d in "0123456789")


def test_seed_plan_sizes_for_power_from_the_seed_spread_the_claims_use():
    table = _seeded(gap=-0.004, seed_sd=0.01, rng=8)
    plan = seed_plan(table, planned_seeds=8).set_index("quantity")
    tm = plan.loc["TM A1 − A0"]
    sd1, sd0 = np.std(_seed_tm(table, "A1"), ddof=1), np.std(_seed_tm(table, "A0"), ddof=1)
    assert (tm["sd_a1"], tm["sd_a0"]) == pytest.approx((sd1, sd0))
    assert tm["half_width_planned"] == pytest.approx(welch_half_width(sd1, sd0, 8))
    assert tm["power_now"] == pytest.approx(welch_power(sd1, sd0, 5, 5, -0.008))
    assert tm["power_planned"] > tm["power_now"] and tm["seeds_for_power"] == seeds_for_power(sd1, sd0, 0.008)
    night = plan.loc["(TM A1 − A0 at night) − (by day)"]
    assert pd.isna(night["paper_gap"]) and pd.isna(night["seeds_for_power"]) and pd.isna(night["power_now"])
    assert seed_plan(_seeded(seeds=1)).empty  # one seed: nothing to plan from


def _with_arms(table, *, seeds, pole_gap, rng=0):
    """``table`` plus both class-mean arms on each of its sets: pole intersections (of 100) near 30 for
    the A1 arm and 30 − ``pole_gap`` for the A0 arm, a seed-to-seed spread of about 1."""
    rng, arms = np.random.default_rng(rng), []
    for set_name in table["set"].unique():
        rows = table[(table["set"] == set_name) & (table["model"] == "A0") & (table["run_seed"] == 0)]
        for model, level in (("A1-classmean", 30), ("A0-classmean", 30 - pole_gap)):
            for s in range(seeds):
                arm = rows.assign(model=model, run_seed=s, inter_pole=level + rng.integers(-1, 2), inter_pedestrian=15,
                                  union_pedestrian=100)
                arms.append(arm.assign(iou_pole=arm["inter_pole"] / 100, iou_pedestrian=0.15))
    return pd.concat([table.assign(inter_pedestrian=15, union_pedestrian=100, iou_pedestrian=0.15), *arms],
                     ignore_index=True)


def test_the_pre_registered_thin_object_rows_follow_the_one_seed_rule_and_decide_with_seeds():
    both = pd.concat([_seeded(rng=1), _seeded(rng=2, set_name="B")])
    one = claim_rows(_with_arms(both, seeds=1, pole_gap=20), n_boot=50, seed=0)
    thin = one[one["claim"].str.contains("pre-registered")]
    assert len(thin) == 4 and (thin["verdict"] == "undecided (one seed)").all()
    primary = thin[thin["claim"].str.contains("primary")].iloc[0]
    assert primary["claim"] == "A1 segments poles better than A0, both with the class-mean Dice (both sets, pre-registered primary)"
    three = claim_rows(_with_arms(both, seeds=3, pole_gap=20), n_boot=50, seed=0)
    primary = three[three["claim"].str.contains("pre-registered primary")].iloc[0]
    assert primary["verdict"] == "held (interim: 3 of 4 seeds)" and primary["ci_low"] > 0
    four = claim_rows(_with_arms(both, seeds=4, pole_gap=20), n_boot=50, seed=0)
    primary = four[four["claim"].str.contains("pre-registered primary")].iloc[0]
    assert primary["verdict"] == "held" and primary["ci_low"] > 0 and primary["estimate"] == pytest.approx(0.2, abs=0.02)
    assert primary["bound_text"].startswith("A1-classmean's advantage < 0.2")


def test_a_one_sided_bound_below_zero_does_not_decide_a_secondary_that_holm_leaves_undecided():
    # vehicle intersections (of 100) 20 + (-2, -1, 1, 2) for the A1 arm's seeds and 1.8 more for the A0 arm's:
    # residual SD sqrt(40 / 13), t = -1.8 / (1.754 * sqrt(1/4)) = -2.05 on 13 df, two-sided p = 0.061 >= 0.05
    # while the one-sided 95 % bound, -0.018 + 1.771 * 0.00877 = -0.0025, lies below zero
    both = pd.concat([_seeded(rng=1), _seeded(rng=2, set_name="B")])
    table = _with_arms(both, seeds=4, pole_gap=20)
    offsets = np.array([-2.0, -1.0, 1.0, 2.0])
    arm = table["model"].isin(["A0-classmean", "A1-classmean"])
    inter = 20 + offsets[table["run_seed"].clip(0, 3)] + np.where(table["model"] == "A0-classmean", 1.8, 0.0)
    table["inter_vehicle"] = table["inter_vehicle"].astype(float)
    table.loc[arm, "inter_vehicle"] = inter[arm]
    table.loc[arm, "iou_vehicle"] = inter[arm] / 100
    rows = claim_rows(table, n_boot=50, seed=0)
    vehicle = rows[rows["claim"].str.contains("vehicles better than A0, both with the class-mean Dice \\(both")].iloc[0]
    assert vehicle["estimate"] == pytest.approx(-0.018)
    assert vehicle["p"] == pytest.approx(0.061, abs=0.002) and vehicle["ci_high"] > 0
    assert vehicle["verdict"] == "undecided"
    assert vehicle["bound_text"] == "A1-classmean's advantage < −0.0025 IoU, 95 %"

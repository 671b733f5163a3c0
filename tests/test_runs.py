"""rgbdvs.runs: the run tag, built and parsed in one place, and results/medium read back."""

from pathlib import Path

import pandas as pd
import pytest

from rgbdvs.runs import RunTag, group_logs, load_results, parse_eval_stem
from rgbdvs.splits import dataset_label, set_of_dataset


def test_run_tag_string_is_the_file_name_used_on_disk():
    assert str(RunTag("A", "A1", 0)) == "A_A1_seed0"
    assert str(RunTag("B", "W-Net", 12)) == "B_W-Net_seed12"


@pytest.mark.parametrize("tag", [RunTag("A", "A0", 0), RunTag("B", "W-Net", 3), RunTag("A", "A1", 10)])
def test_parse_inverts_str(tag):
    assert RunTag.parse(str(tag)) == tag


@pytest.mark.parametrize("text", ["A_A1", "A_A1_seedx", "C_A1_seed0", "A_A_1_seed0", "A_A1_seed-1"])
def test_parse_refuses_what_is_not_a_tag(text):
    with pytest.raises(ValueError, match="RunTag"):
        RunTag.parse(text)


def test_eval_stems_split_into_tag_and_kind():
    assert parse_eval_stem("B_W-Net_seed0_per_sample") == (RunTag("B", "W-Net", 0), "per_sample")
    assert parse_eval_stem("A_A1_seed2_by_condition") == (RunTag("A", "A1", 2), "by_condition")


def test_dataset_label_is_tables_name_of_a_set():
    assert RunTag("B", "A0", 0).dataset == dataset_label("B") == "test_B"
    assert set_of_dataset("test_A") == "A"
    with pytest.raises(ValueError, match="test_C"):
        set_of_dataset("test_C")


def test_group_logs_by_set_and_model_in_seed_order():
    logs = {RunTag("A", "A1", 1): "a1s1", RunTag("A", "A1", 0): "a1s0", RunTag("A", "W-Net", 0): "w"}
    assert group_logs(logs, models=("A0", "A1")) == {("A", "A1"): ["a1s0", "a1s1"]}


def test_committed_medium_results_still_load():
    results = load_results("medium", out=Path(__file__).resolve().parents[1] / "results")
    assert {tag.seed for tag in results.logs} == {0, 1, 2}
    assert set(results.table1["dataset"]) == {"test_A", "test_B"}
    per_sample = results.eval_tables("per_sample", set_name="A", model="A1")
    assert [tag.seed for tag in per_sample] == [0, 1, 2]


def test_longest_run_minutes_takes_the_longest_committed_run_of_the_model(tmp_path):
    from rgbdvs.runs import longest_run_minutes

    for tag, seconds, committed in (("A_A1_seed0", [60, 120], True), ("B_A1_seed0", [600, 600, 600], True),
                                    ("A_A1_seed1", [6000], False), ("A_A0_seed0", [30], True)):
        folder = tmp_path / tag
        folder.mkdir()
        pd.DataFrame({"epoch": range(1, len(seconds) + 1), "seconds": seconds}).to_csv(folder / "log.csv", index=False)
        if committed:
            (folder / "manifest.json").write_text("{}")
    assert longest_run_minutes(tmp_path, "A1") == 30.0  # 1800 s; the unfinished 6000 s run does not count
    assert longest_run_minutes(tmp_path, "A0") == 0.5
    assert longest_run_minutes(tmp_path, "W-Net") is None
    assert longest_run_minutes(tmp_path) == 30.0  # any model's
    assert longest_run_minutes(tmp_path / "none") is None


def manifest(epochs: int, best: int, *, plateau: bool = True, cap: int | None = 200) -> dict:
    """The fields of a committed run's manifest.json that stopping_note reads."""
    train = {"plateau": plateau, "plateau_patience": 5, "min_lr": 1e-5, "lr": 0.1 if plateau else 1e-3,
             "early_stop_patience": 35, "max_epochs": cap}
    return {"epochs": epochs, "best_epoch": best, "key": {"train": train}}


@pytest.mark.parametrize("run, note", [
    (manifest(73, 38), "plateau halving (patience 5) down to 1e-05; early stop at epoch 73, 35 epochs after the best (38)"),
    (manifest(200, 175), "plateau halving (patience 5) down to 1e-05; stopped by the 200-epoch cap, "
                         "25 epochs after the best (175), before the early stop's 35"),
    (manifest(30, 29, plateau=False, cap=30), "constant learning rate 0.001; stopped by the 30-epoch cap, "
                                               "1 epoch after the best (29), before the early stop's 35"),
    (manifest(12, 10, cap=None), "plateau halving (patience 5) down to 1e-05; ended at epoch 12, best 10"),
])
def test_stopping_note_says_whether_the_early_stop_or_the_cap_ended_a_run(run, note):
    from rgbdvs.runs import stopping_note

    assert stopping_note(run) == note

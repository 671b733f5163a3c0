"""rgbdvs.pace: the minutes a run will take here, from the committed runs' epochs and timed steps."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pandas as pd
import pytest

from rgbdvs import pace
from rgbdvs.scales import Scale, get_scale


def commit(results: Path, scale: str, tag: str, epochs: int, seconds: float = 60.0) -> None:
    """A committed run as the queue reads it: its log (``epochs`` rows) and a manifest."""
    folder = results / scale / "runs" / tag
    folder.mkdir(parents=True)
    pd.DataFrame({"epoch": range(1, epochs + 1), "seconds": [seconds] * epochs}).to_csv(folder / "log.csv", index=False)
    (folder / "manifest.json").write_text("{}")


def scale(**changes) -> Scale:
    base = Scale(name="dark", image_size=16, sizes={"train": 100, "val": 20, "test": 30}, max_epochs=50, seeds=(0,),
                 wnet_width=0.1, wnet_max_epochs=7, baseline="bright")
    return replace(base, **changes)


def test_epochs_come_from_the_model_then_the_baseline_then_any_model_then_the_cap(tmp_path):
    s = scale()
    assert pace.committed_epochs(s, "A1", results=tmp_path) == (50, "the scale's cap")
    assert pace.committed_epochs(s, "W-Net", results=tmp_path) == (7, "the scale's cap")
    assert pace.committed_epochs(replace(s, max_epochs=None), "A1", results=tmp_path)[0] == 200
    commit(tmp_path, "dark", "A_A0_seed0", 40)
    assert pace.committed_epochs(s, "A1", results=tmp_path) == (40, "most of any model on dark")
    commit(tmp_path, "bright", "A_A1_seed0", 90)
    commit(tmp_path, "bright", "B_A1_seed1", 120)
    commit(tmp_path, "bright", "A_A0_seed0", 300)  # another model's: not counted for A1
    assert pace.committed_epochs(s, "A1", results=tmp_path) == (120, "most of A1 on bright")
    commit(tmp_path, "dark", "A_A1_seed0", 75)
    assert pace.committed_epochs(s, "A1", results=tmp_path) == (75, "most of A1 on dark")
    (tmp_path / "dark" / "runs" / "A_A1_seed0" / "manifest.json").unlink()  # unfinished: not committed
    assert pace.committed_epochs(s, "A1", results=tmp_path)[0] == 120


def test_minutes_hand_worked_from_the_timed_speeds(tmp_path, monkeypatch):
    monkeypatch.setattr(pace, "measure_speed", lambda *a, **k: (10.0, 40.0))  # train, eval samples/s
    s = scale()
    commit(tmp_path, "dark", "A_A1_seed0", 30, seconds=1.0)  # 30 s in all: shorter than the estimate
    # per epoch (100/10 + 20/40) s × 1.4 = 14.7 s; 30 epochs + the test's 30/40 s = 441.75 s
    got = pace.expected_run_minutes(s, "A1", "fp32", results=tmp_path)
    assert got.minutes == pytest.approx((30 * (100 / 10 + 20 / 40) * pace.DATA_OVERHEAD + 30 / 40) / 60)
    assert (got.epochs, got.committed_minutes) == (30, pytest.approx(0.5))
    assert "30 epochs (most of A1 on dark)" in str(got) and "longest committed 0 min" in str(got)
    assert got.load is None or f"load average {got.load:.1f}" in str(got)
    commit(tmp_path, "dark", "B_A1_seed0", 30, seconds=100.0)  # 50 min on its machine: the floor
    assert pace.expected_run_minutes(s, "A1", "fp32", results=tmp_path).minutes == pytest.approx(50.0)


def test_the_run_is_timed_as_the_scale_trains_it(tmp_path, monkeypatch):
    seen = {}

    def fake_speed(model, **kwargs):
        seen.update(model=model, **kwargs)
        return 1.0, 1.0

    monkeypatch.setattr(pace, "measure_speed", fake_speed)
    pace.expected_run_minutes(get_scale("converged"), "A1-classmean", "bf16", results=tmp_path)
    assert seen["model"] == "A1" and seen["precision"] == "bf16" and seen["image_size"] == 96
    assert seen["batch_size"] == get_scale("converged").batch_size
    pace.expected_run_minutes(get_scale("converged_night3"), "A0", "bf16", results=tmp_path)
    assert seen["model"] == "A0" and seen["precision"] == "fp32"  # the darker scales train in fp32
    pace.expected_run_minutes(get_scale("converged"), "W-Net", "bf16", results=tmp_path)
    assert seen["precision"] == "fp32" and seen["model_options"] == {"width": get_scale("converged").wnet_width}


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_measure_speed_times_real_steps(precision):
    train, evaluation = pace.measure_speed("A1", image_size=16, batch_size=2, precision=precision, steps=1,
                                           model_options={"widths": (4, 4, 4, 8, 8)})
    assert math.isfinite(train) and math.isfinite(evaluation) and 0 < train < evaluation * 10
    with pytest.raises(ValueError, match="steps must be >= 1, got 0"):
        pace.measure_speed("A1", image_size=16, batch_size=2, precision=precision, steps=0)


def test_cli_prints_whole_minutes_rounded_up(monkeypatch, capsys):
    monkeypatch.setattr(pace, "expected_run_minutes",
                        lambda *a, **k: pace.Pace(12.2, 3, "x", 1.0, 1.0, None))
    assert pace.main(["--scale", "ci", "--model", "A0", "--verbose"]) == 0
    captured = capsys.readouterr()
    assert captured.out == "13\n" and "[pace] ci A0 (fp32): 12 min: 3 epochs (x)" in captured.err


def training_log(path: Path, since_best: list[int]) -> Path:
    """A log.csv as rgbdvs.train writes it, reduced to the columns the pace reads."""
    path.parent.mkdir(parents=True, exist_ok=True)
    pd.DataFrame({"epoch": range(1, len(since_best) + 1), "epochs_since_best": since_best}).to_csv(path, index=False)
    return path


def test_an_interrupted_run_is_timed_for_the_epochs_it_has_left(tmp_path, monkeypatch):
    monkeypatch.setattr(pace, "measure_speed", lambda *a, **k: (10.0, 40.0))
    s = scale(max_epochs=None)
    commit(tmp_path, "dark", "A_A1_seed0", 100, seconds=6.0)  # 100 epochs in 10 min on its machine
    epoch_s = (100 / 10 + 20 / 40) * pace.DATA_OVERHEAD  # 14.7 s
    whole = pace.expected_run_minutes(s, "A1", "fp32", results=tmp_path)
    assert (whole.epochs, whole.done) == (100, 0)
    # 60 epochs done, the best 2 epochs ago: the committed run's 40 remaining beat the patience's 33
    log = training_log(tmp_path / "run" / "log.csv", [0] * 58 + [1, 2])
    assert pace.read_progress(log) == pace.Progress(60, 2)
    rest = pace.expected_run_minutes(s, "A1", "fp32", results=tmp_path, progress=pace.read_progress(log))
    assert (rest.epochs, rest.done) == (40, 60) and "60 done" in str(rest)
    assert rest.minutes == pytest.approx((40 * epoch_s + 30 / 40) / 60)
    # past the committed run's length, the early stop still needs 35 − 5 epochs
    late = pace.expected_run_minutes(s, "A1", "fp32", results=tmp_path, progress=pace.Progress(120, 5))
    assert late.epochs == 30
    # an epoch cap bounds what is left
    capped = pace.expected_run_minutes(scale(max_epochs=50), "A1", "fp32", results=tmp_path,
                                       progress=pace.Progress(45, 0))
    assert capped.epochs == 5
    # the committed floor (10 min for 100 epochs) shrinks with the epochs left: 30 epochs, ≥ 3 min
    commit(tmp_path, "dark", "B_A1_seed0", 100, seconds=60.0)  # 100 min: now the floor
    assert pace.expected_run_minutes(s, "A1", "fp32", results=tmp_path,
                                     progress=pace.Progress(120, 5)).minutes == pytest.approx(30.0)


def test_a_file_that_is_not_a_training_log_is_named(tmp_path):
    bad = tmp_path / "log.csv"
    pd.DataFrame({"epoch": [1]}).to_csv(bad, index=False)
    with pytest.raises(ValueError, match=r"log\.csv: no 'epochs_since_best' column"):
        pace.read_progress(bad)


def test_cli_set_and_seed_time_the_rest_of_the_run_in_the_folder_reproduce_resumes(tmp_path, monkeypatch, capsys):
    from rgbdvs import reproduce
    from rgbdvs.runs import RunTag

    log = training_log(tmp_path / "seed3-abcd" / "log.csv", [0, 0, 1])
    monkeypatch.setattr(pace, "RESULTS", tmp_path / "results")  # no partial state of the real results/
    asked, seen = [], []
    monkeypatch.setattr(reproduce, "resume_dir", lambda scale, tag, **k: asked.append((scale, tag, k)) or log.parent)
    monkeypatch.setattr(pace, "expected_run_minutes",
                        lambda *a, progress=None, **k: seen.append(progress) or pace.Pace(5.0, 1, "x", 1.0, 1.0, None))
    assert pace.main(["--scale", "converged", "--model", "A1", "--precision", "bf16", "--set", "B", "--seed", "3",
                      "--verbose"]) == 0
    assert asked == [("converged", RunTag("B", "A1", 3), {"precision": "bf16"})]
    assert seen == [pace.Progress(3, 1)] and f"(the rest of {log})" in capsys.readouterr().err
    monkeypatch.setattr(reproduce, "resume_dir", lambda *a, **k: None)  # not started here: a whole run
    assert pace.main(["--scale", "converged", "--model", "A1", "--set", "B", "--seed", "3"]) == 0
    assert seen[-1] is None
    # not here, but saved by another machine (rgbdvs.partial): the rest of the saved log
    saved = training_log(tmp_path / "results" / "converged" / "partial" / "B_A1_seed3" / "log.csv", [0, 1, 2, 3])
    assert pace.main(["--scale", "converged", "--model", "A1", "--set", "B", "--seed", "3", "--verbose"]) == 0
    assert seen[-1] == pace.Progress(4, 3) and f"(the rest of {saved})" in capsys.readouterr().err
    for argv in (["--set", "B"], ["--seed", "3"], ["--set", "B", "--seed", "3", "--log", str(log)]):
        with pytest.raises(SystemExit):
            pace.main(["--scale", "converged", "--model", "A1", *argv])
    assert "--set and --seed go together" in capsys.readouterr().err

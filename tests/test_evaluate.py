"""Evaluation, Table 1 and the figures, on tiny stand-ins."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from standins import RandomSamples, TinyNet, tiny_config

from rgbdvs.evaluate import evaluate, measure_fps, summarize
from rgbdvs.analysis.figures import figure3, figure4, pick_sample
from rgbdvs.metrics import per_sample_metrics
from rgbdvs.analysis.tables import paper_table1, table1, to_markdown
from rgbdvs.batching import collate
from rgbdvs.train import train

pytestmark = pytest.mark.usefixtures("tiny_model")  # conftest: "tiny" in the model registry


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return TinyNet().eval()


def test_evaluate_runs_a_float64_model_on_float32_samples(model):
    import copy
    data = RandomSamples(4, seed=2)
    ev32 = evaluate(model, data, progress=False)
    model64 = copy.deepcopy(model).double()
    ev64 = evaluate(model64, data, progress=False)
    # Same weights, inputs cast to float64: the scores agree to float32 rounding, not bitwise.
    for m in ("mae", "iou", "tm"):
        np.testing.assert_allclose(ev64.per_sample[m], ev32.per_sample[m], rtol=1e-5, atol=1e-6)
    assert next(model64.parameters()).dtype == torch.float64  # the model is not cast back
    assert measure_fps(model64, data[0], warmup=0, repeats=1).fps > 0


def test_evaluate_scores_each_sample_alone(model):
    data = RandomSamples(8, seed=5)
    ev = evaluate(model, data, progress=False)
    assert len(ev.per_sample) == 8 and ev.per_sample["index"].tolist() == list(range(8))
    batch = collate([data[i] for i in range(8)])
    with torch.no_grad():
        expected = per_sample_metrics(model({"rgb": batch["rgb"], "dvs": batch["dvs"]}), batch)
    for m in ("mae", "iou", "tm"):
        np.testing.assert_allclose(ev.per_sample[m], expected[m].numpy(), rtol=1e-12)
        assert ev.summary[m] == pytest.approx(expected[m].mean().item())
        assert ev.summary[f"{m}_var"] == pytest.approx(expected[m].var(unbiased=False).item())
    assert ev.summary["tm"] == pytest.approx(ev.summary["mae"] + 1 - ev.summary["iou"], abs=1e-12)
    assert len(ev.per_class) == 6 and ev.per_class["iou_pooled"].between(0, 1).all()
    nights = ev.by_condition.query("condition == 'time_of_day' and value == 'noon'")
    assert nights["n"].item() == 4
    assert nights["tm"].item() == pytest.approx(ev.per_sample.query("time_of_day == 'noon'")["tm"].mean())


def test_evaluation_save_round_trips_and_never_leaves_half_a_file(model, tmp_path, monkeypatch):
    ev = evaluate(model, RandomSamples(4, seed=2), progress=False)
    paths = ev.save(tmp_path / "eval", prefix="A_")
    assert sorted(p.name for p in (tmp_path / "eval").iterdir()) == sorted(
        f"A_{n}.csv" for n in ("per_sample", "per_class", "by_condition", "summary"))
    pd.testing.assert_frame_equal(pd.read_csv(paths["per_class"]), ev.per_class)
    assert pd.read_csv(paths["summary"]).iloc[0]["tm"] == pytest.approx(ev.summary["tm"], rel=1e-12)
    before = paths["per_sample"].read_bytes()

    def crash_midway(self, path, **kwargs):  # a writer that dies after writing a few bytes
        Path(path).write_text("index,ma")
        raise OSError("disk full")

    monkeypatch.setattr(pd.DataFrame, "to_csv", crash_midway)
    with pytest.raises(OSError, match="disk full"):
        ev.save(tmp_path / "eval", prefix="A_")
    assert paths["per_sample"].read_bytes() == before  # the old table, whole
    assert not [p for p in (tmp_path / "eval").iterdir() if p.suffix == ".tmp"]


def test_measure_fps_names_device_and_threads(model):
    fps = measure_fps(model, RandomSamples(1)[0], warmup=1, repeats=3)
    assert fps.fps > 0 and fps.repeats == 3 and fps.threads == torch.get_num_threads()
    assert fps.device and fps.synchronized is False


def _fake_results(seeds=(0, 1, 2)):
    rng = np.random.default_rng(0)
    rows = []
    for dataset in ("test_A", "test_B"):
        for model in ("A0", "A1", "W-Net"):
            for seed in seeds:
                per_sample = pd.DataFrame({"mae": rng.uniform(0, 0.1, 20), "iou": rng.uniform(0.7, 0.9, 20)})
                per_sample["tm"] = per_sample["mae"] + 1 - per_sample["iou"]
                rows.append({"dataset": dataset, "model": model, "seed": seed, **summarize(per_sample), "fps": 50.0})
    return pd.DataFrame(rows)


def test_table1_keeps_the_identity_and_the_papers_layout():
    results = _fake_results()
    table = table1(results)
    assert list(zip(table.dataset, table.model)) == [(d, m) for d in ("test_A", "test_B") for m in ("A0", "A1", "W-Net")]
    np.testing.assert_allclose(table["tm"], table["depth_mae"] + 1 - table["seg_iou"], atol=1e-12)
    a1 = results.query("dataset == 'test_A' and model == 'A1'")
    row = table.query("dataset == 'test_A' and model == 'A1'").iloc[0]
    assert row["tm"] == pytest.approx(a1["tm"].mean()) and row["tm_seed_std"] == pytest.approx(a1["tm"].std())
    assert row["tm_var"] == pytest.approx(a1["tm_var"].mean()) and row["n_seeds"] == 3
    assert row["paper_tm"] == 0.188 and row["paper_fps"] == 83
    md = to_markdown(table)
    assert "| Test A | A0 |" in md and "0.188 ± <0.001" in md


def test_paper_table1_resource_satisfies_the_identity_to_rounding():
    paper = paper_table1()
    assert len(paper) == 6
    assert ((paper.tm - (paper.depth_mae + 1 - paper.seg_iou)).abs() <= 0.0015).all()


def test_table1_refuses_a_broken_identity():
    results = _fake_results(seeds=(0,))
    results.loc[0, "tm"] += 0.01
    with pytest.raises(AssertionError, match="TM"):
        table1(results)


def test_figure3_draws_the_logs_and_marks_the_best_epoch(tmp_path):
    logs = {}
    for set_name in ("A", "B"):
        for model in ("A0", "A1"):
            run = tmp_path / set_name / model
            train(tiny_config(max_epochs=3, model_options={"use_dvs": model == "A1"}), RandomSamples(4),
                  RandomSamples(4, seed=9), run)
            logs[(set_name, model)] = [run / "log.csv"]
    fig = figure3(logs, path=tmp_path / "fig3.png")
    assert (tmp_path / "fig3.png").stat().st_size > 0
    assert fig.axes[0].get_title().startswith("Set A")
    csv = pd.read_csv(tmp_path / "B" / "A1" / "log.csv")
    best = csv.loc[csv["val_tm"].idxmin()]
    for ax, column in zip(fig.axes[3:6], ("val_tm", "val_iou", "val_mae")):
        lines = {line.get_gid(): line for line in ax.lines}
        np.testing.assert_array_equal(lines["B/A1/0"].get_xdata(), csv["epoch"])
        np.testing.assert_array_equal(lines["B/A1/0"].get_ydata(), csv[column])
        cross = lines["best:B/A1/0"]
        assert cross.get_marker() == "x" and cross.get_color() == "black"
        assert (cross.get_xdata()[0], cross.get_ydata()[0]) == (best["epoch"], best[column])


def test_figure4_grid_and_sample_choice(tmp_path, model, capsys):
    data = RandomSamples(16)
    assert data[pick_sample(data, time_of_day="night")]["meta"]["time_of_day"] == "night"
    assert data[pick_sample(data, weather="cloudy", time_of_day=("morning", "noon"))]["meta"]["weather"] == "cloudy"
    i = pick_sample(data, time_of_day="night", weather="snowy")
    assert "no" in capsys.readouterr().out and data[i]["meta"]["time_of_day"] == "night"
    samples = [("night", data[12]), ("cloudy", data[3])]
    fig = figure4({"A0": model, "A1": [model, model]}, samples, path=tmp_path / "fig4.png")
    assert len(fig.axes) == 8 * 8  # rows: RGB, DVS, 3 depth (GT, A0, A1), 3 seg; 2 samples × 4 views
    assert (tmp_path / "fig4.png").stat().st_size > 0

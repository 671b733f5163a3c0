"""The W-Net recipe search: its candidates are valid configurations, and it reads a log as documented."""

from __future__ import annotations

import dataclasses
import importlib.util
from pathlib import Path

import pandas as pd
import pytest

from rgbdvs.models import build_model

_PATH = Path(__file__).resolve().parents[1] / "scripts" / "wnet_recipe_search.py"
_spec = importlib.util.spec_from_file_location("wnet_recipe_search", _PATH)
search = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(search)


@pytest.mark.parametrize("name", list(search.CANDIDATES))
def test_every_candidate_is_a_wnet_configuration(name):
    config = search.candidate_config(name, width=0.125, seed=0, epochs=10, precision="fp32")
    assert config.model == "W-Net" and config.max_epochs == 10 and config.model_options["width"] == 0.125
    assert config.loss == ("paper" if name.endswith("-paperloss") else "wnet")
    assert set(config.model_options) <= {"width", "min_channels", "zero_init_residual", "zero_init_depth_head"}
    build_model(config.model, **config.model_options)  # every option is the model's


@pytest.mark.parametrize("floor", [8, 16])
def test_a_floor_candidate_is_the_sgd_recipe_with_a_floored_decoder(floor):
    config = search.candidate_config(f"sgd0.1-plateau-b16-floor{floor}", width=0.125, seed=0, epochs=10,
                                     precision="fp32")
    sgd = search.candidate_config("sgd0.1-plateau-b16", width=0.125, seed=0, epochs=10, precision="fp32")
    assert config.model_options == {"width": 0.125, "min_channels": floor}
    assert config == dataclasses.replace(sgd, model_options=config.model_options)
    assert "model_options" in search.CANDIDATES[f"sgd0.1-plateau-b16-floor{floor}"]  # the table is not mutated


def test_the_paper_candidate_is_the_wnet_papers_recipe():
    config = search.candidate_config("wnet-paper", width=0.125, seed=0, epochs=10, precision="fp32")
    assert (config.optimizer, config.lr, config.batch_size, config.plateau) == ("adam", 1e-4, 2, False)


def test_the_scales_wnet_sgd_arm_trains_the_candidate_the_search_chose():
    from rgbdvs.scales import SCALES

    s = SCALES["converged"]
    assert s.train_config("W-Net-sgd", 3, precision="bf16") == search.candidate_config(
        "sgd0.1-plateau-b16", width=s.wnet_width, seed=3, epochs=s.wnet_sgd_max_epochs, precision=s.wnet_precision)


def test_the_scales_zero_head_arm_trains_the_zero_head_candidate():
    from rgbdvs.scales import SCALES

    s = SCALES["converged"]
    assert s.train_config("W-Net-sgd-zerohead", 0) == search.candidate_config(
        "sgd0.1-plateau-b16-zerohead", width=s.wnet_width, seed=0, epochs=s.wnet_sgd_max_epochs, precision=s.wnet_precision)


def test_an_unknown_candidate_names_the_known_ones():
    with pytest.raises(KeyError, match="wnet-paper"):
        search.candidate_config("nope", width=0.125, seed=0, epochs=1, precision="fp32")


def test_summary_takes_the_training_tm_of_the_best_validation_epoch():
    log = pd.DataFrame({"epoch": [1, 2, 3], "val_tm": [0.9, 0.5, 0.6], "train_tm": [1.0, 0.45, 0.3],
                        "seconds": [10.0, 12.0, 11.0]})
    assert search.summarise(log) == {"epochs": 3, "best_epoch": 2, "best_val_tm": 0.5, "train_tm_at_best": 0.45,
                                     "seconds_per_epoch": 11.0}


def test_a_reference_log_is_read_to_the_search_length(tmp_path):
    path = tmp_path / "log.csv"
    pd.DataFrame({"epoch": [1, 2, 3], "val_tm": [0.9, 0.5, 0.4], "train_tm": [1.0, 0.45, 0.3],
                  "seconds": [10.0, 12.0, 11.0]}).to_csv(path, index=False)
    assert search.summarise(search.read_log(path, 2))["best_epoch"] == 2  # epoch 3 lies beyond the search
    with pytest.raises(ValueError, match="fewer than --epochs 5"):
        search.read_log(path, 5)


def test_no_candidates_summarises_the_reference_logs_alone(tmp_path):
    for name, val in (("first", [0.9, 0.5, 0.4]), ("second", [0.8, 0.3, 0.6])):
        pd.DataFrame({"epoch": [1, 2, 3], "val_tm": val, "train_tm": [1.0, 0.45, 0.3],
                      "seconds": [10.0, 12.0, 11.0]}).to_csv(tmp_path / f"{name}.csv", index=False)
    out = tmp_path / "summary"
    assert search.main(["--data", str(tmp_path / "no-such-set"), "--out", str(out), "--epochs", "3", "--only",
                        "--reference", "first", str(tmp_path / "first.csv"),
                        "--reference", "second", str(tmp_path / "second.csv")]) == 0
    summary = pd.read_csv(out / "summary.csv")
    assert summary["candidate"].tolist() == ["first", "second"]
    assert summary["best_epoch"].tolist() == [3, 2] and summary["train_tm_at_best"].tolist() == [0.3, 0.45]

"""The W-Net recipe search: its candidates are valid configurations, and it reads a log as documented."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pandas as pd
import pytest

_PATH = Path(__file__).resolve().parents[1] / "scripts" / "wnet_recipe_search.py"
_spec = importlib.util.spec_from_file_location("wnet_recipe_search", _PATH)
search = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(search)


@pytest.mark.parametrize("name", list(search.CANDIDATES))
def test_every_candidate_is_a_wnet_configuration(name):
    config = search.candidate_config(name, width=0.125, seed=0, epochs=10, precision="fp32")
    assert config.model == "W-Net" and config.max_epochs == 10 and config.model_options == {"width": 0.125}
    assert config.loss == "wnet"


def test_the_paper_candidate_is_the_wnet_papers_recipe():
    config = search.candidate_config("wnet-paper", width=0.125, seed=0, epochs=10, precision="fp32")
    assert (config.optimizer, config.lr, config.batch_size, config.plateau) == ("adam", 1e-4, 2, False)


def test_the_scales_wnet_sgd_arm_trains_the_candidate_the_search_chose():
    from rgbdvs.scales import SCALES

    s = SCALES["converged"]
    assert s.train_config("W-Net-sgd", 3, precision="bf16") == search.candidate_config(
        "sgd0.1-plateau-b16", width=s.wnet_width, seed=3, epochs=s.wnet_sgd_max_epochs, precision=s.wnet_precision)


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

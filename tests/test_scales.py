"""Named scales: the DVS source per scale, the converged scale's rules, the budget estimate, the
darker-night scales' data and sweep keys."""

import json
import sys
import types
from dataclasses import asdict

import pytest
from pipeline import verb

from rgbdvs.cli import sweep
from rgbdvs.committed import data_key
from rgbdvs.scales import SCALES, Scale, plan_budget


def test_dvs_source_per_scale():
    assert SCALES["ci"].dvs_source == SCALES["medium"].dvs_source == "linear"  # their committed data
    assert SCALES["converged"].dvs_source == SCALES["paper"].dvs_source == "carla"
    with pytest.raises(ValueError, match="dvs_source"):
        Scale(name="x", image_size=8, sizes={"train": 1, "val": 1, "test": 1}, max_epochs=1, seeds=(0,),
              wnet_width=0.1, wnet_max_epochs=1, dvs_source="esim")


def test_converged_scale_meets_its_rules():
    s = SCALES["converged"]
    assert s.image_size >= 96 and len(s.seeds) >= 5 and s.classmean_seeds
    assert s.max_epochs >= 200  # best epochs ~40-100 stay out of the last 20 %
    assert s.wnet_max_epochs < s.max_epochs  # W-Net is capped for the budget (REPORT.md Section 3.3), and says so


def test_plan_budget_hand_worked(capsys):
    s = Scale(name="t", image_size=8, sizes={"train": 10, "val": 5, "test": 4}, max_epochs=2, seeds=(0,),
              wnet_width=0.1, wnet_max_epochs=2)
    # per epoch 10/10 + 5/5 = 2 s; per run 2 epochs · 2 s + 4/5 s test = 4.8 s; A0, A1, W-Net × 2 sets.
    hours = plan_budget(s, 10.0, 5.0)
    assert hours == {"hours@2": pytest.approx(6 * 4.8 / 3600)}
    assert "6 runs" in capsys.readouterr().out
    # W-Net at half the speed: its per-epoch training doubles to 2 s, so its runs take 6.8 s.
    slow = plan_budget(s, 10.0, 5.0, epochs=(2,), wnet_samples_per_s_train=5.0, verbose=False)
    assert slow["hours@2"] == pytest.approx((4 * 4.8 + 2 * 6.8) / 3600)
    with pytest.raises(ValueError, match="speeds must be > 0"):
        plan_budget(s, 0.0, 5.0)


def sweep_key(scale, folder, monkeypatch) -> tuple[bytes, list[tuple]]:
    """The sweep key file ``sweep set`` writes for ``scale``'s set A, and the generator's calls."""
    calls = []
    fake = types.ModuleType("rgbdvs.synthetic.sweep")
    fake.write_sweep_set = lambda root, set_name, n, **settings: calls.append((set_name, n, settings))
    monkeypatch.setitem(sys.modules, "rgbdvs.synthetic.sweep", fake)
    verb(sweep, ["set", "--scale", scale.name, "--set", "A", "--sweep", str(folder), "--quiet"])
    return (folder / sweep.KEY_FILE).read_bytes(), calls


@pytest.mark.parametrize("name, night_light", [("converged_night3", 1 / 3), ("converged_night10", 0.1)])
def test_the_darker_scales_are_the_converged_one_with_darker_nights_and_its_sweep_set(tmp_path, monkeypatch, name,
                                                                                      night_light):
    dark, base = SCALES[name], SCALES["converged"]
    differ = {k for k, v in asdict(dark).items() if asdict(base)[k] != v}
    assert differ - {"wnet_sgd_seeds"} == {"name", "seeds", "wnet_seeds", "classmean_seeds", "degradation", "precision",
                                         "baseline", "sets"}
    assert dark.wnet_sgd_seeds == ()  # the dark pairs are A0 and A1 only, whatever the converged scale adds
    assert dark.baseline == "converged" and base.baseline is None
    assert dark.precision == "fp32" and base.precision is None  # the pair's precision on any machine
    assert dark.generator_settings().night_light == night_light and dark.seeds == (0,)
    assert dark.sets == ("A",) and not dark.trains_classmean()
    assert data_key(dark, "A") == {**data_key(base, "A"), "degradation": {"night_light": night_light}}
    dark_sweep, base_sweep = (sweep_key(s, tmp_path / s.name, monkeypatch) for s in (dark, base))
    assert dark_sweep == base_sweep  # the same sweep test scenes: the two scales' gaps pair
    assert json.loads(base_sweep[0]) == {"set": "A", "n": base.sweep_samples, "seed": 0, "image_size": 96}


@pytest.mark.parametrize("change, same", [
    (dict(seeds=(0, 1, 2, 3, 4, 5)), True),
    (dict(classmean_seeds={"A/A0-classmean": (0, 1, 2)}), True),
    (dict(wnet_seeds=(0, 1)), True),
    (dict(wnet_sgd_seeds={"B/W-Net-sgd": (0,)}), True),
    (dict(wnet_sgd_max_epochs=200), False),
    (dict(max_epochs=250), False),
    (dict(wnet_batch_size=16), False),
    (dict(sweep_samples=10), False),
])
def test_the_settings_hash_ignores_the_seed_lists_and_nothing_else(change, same):
    from dataclasses import replace

    base = SCALES["converged"]
    assert (replace(base, **change).settings_hash() == base.settings_hash()) is same
    assert len(base.settings_hash()) == 16 and base.settings_hash() != SCALES["medium"].settings_hash()


def test_the_wnet_sgd_arm_is_w_net_by_a0_a1s_recipe_at_the_scales_width_and_cap():
    from dataclasses import replace

    s = SCALES["converged"]
    arm, paper = s.train_config("W-Net-sgd", 3, precision="bf16"), s.train_config("W-Net", 3, precision="bf16")
    assert (arm.optimizer, arm.lr, arm.batch_size, arm.plateau) == ("sgd", 0.1, 16, True)
    assert (paper.optimizer, paper.lr, paper.batch_size, paper.plateau) == ("adam", 1e-4, 2, False)
    assert arm.model == paper.model == "W-Net" and arm.loss == paper.loss == "wnet"
    assert s.wnet_sgd_max_epochs > s.max_epochs  # its best epoch, like A0/A1's, stays out of the last 20 %
    planned = replace(s, wnet_sgd_seeds={"A/W-Net-sgd": (0, 1)})
    assert planned.seeds_of("A", "W-Net-sgd") == (0, 1) and planned.seeds_of("B", "W-Net-sgd") == ()
    assert replace(s, wnet_sgd_seeds=(2,)).seeds_of("B", "W-Net-sgd") == (2,)


def test_the_zero_head_arm_is_the_wnet_sgd_arm_with_its_depth_heads_starting_at_zero():
    from dataclasses import replace

    s = SCALES["converged"]
    zerohead, sgd = s.train_config("W-Net-sgd-zerohead", 3), s.train_config("W-Net-sgd", 3)
    assert zerohead.model_options == {"width": s.wnet_width, "zero_init_depth_head": True}
    assert replace(zerohead, model_options=sgd.model_options) == sgd
    planned = replace(s, wnet_sgd_seeds={"B/W-Net-sgd-zerohead": (0,)})
    assert planned.seeds_of("B", "W-Net-sgd-zerohead") == (0,) and planned.seeds_of("B", "W-Net-sgd") == ()
    assert replace(s, wnet_sgd_seeds=(1,)).seeds_of("A", "W-Net-sgd-zerohead") == (1,)  # a tuple: every recipe arm

"""reproduce's sweep stage on the stand-ins: every A0/A1 run scored on the sweep set, gaps written."""

from __future__ import annotations

import dataclasses
import json
import shutil
import sys
import types

import pandas as pd
import pytest
from standins import RandomSamples
from test_reproduce import TINY, _run, stand_ins  # noqa: F401 (stand_ins: a fixture)

SWEPT = dataclasses.replace(TINY, name="tiny-swept", seeds=(0, 1), sweep_samples=48)
ARMED = dataclasses.replace(SWEPT, name="tiny-swept-armed", classmean_seeds=(0,))  # + the class-mean arms
NIGHT_LIGHT = (1.0, 1 / 3, 0.1)
READ_NOISE = (6.0, 24.0)  # 8 scenes per (light, noise) of 48: too few for per-light cells, 24 pooled


class SweepSamples(RandomSamples):
    """Random samples with the sweep's metadata: one DVS model, moving ego, every sample a night."""

    def __init__(self, n: int, size: int) -> None:
        super().__init__(n, size=size, seed=99)
        for i, item in enumerate(self.items):
            item["meta"].update(time_of_day="night", ego_speed=5.0, dvs_model="carla", boundary_cnr=8.0 * i / n,
                                night_light=NIGHT_LIGHT[i % 3], read_noise=READ_NOISE[(i // 3) % 2])


def _fake_sweep(monkeypatch, written):
    def write_sweep_set(root, set_name, n, *, seed, image_size, workers, progress):
        root.mkdir(parents=True, exist_ok=True)
        (root / "sweep.json").write_text(json.dumps({"n": n, "image_size": image_size}))
        written.append((set_name, n))

    fake = types.ModuleType("rgbdvs.synthetic.sweep")
    fake.write_sweep_set, fake.SWEEP_STREAM = write_sweep_set, 10
    fake.SWEEP_LEVELS, fake.DVS_MODELS = {"night_light": NIGHT_LIGHT}, {"carla": {}}
    monkeypatch.setitem(sys.modules, "rgbdvs.synthetic.sweep", fake)
    data = sys.modules["rgbdvs.data"]
    ordinary = data.AuthorsLayoutDataset

    def dataset(root, folder):
        if (root / "sweep.json").exists():
            info = json.loads((root / "sweep.json").read_text())
            return SweepSamples(info["n"], info["image_size"])
        return ordinary(root, folder)

    monkeypatch.setattr(data, "AuthorsLayoutDataset", dataset)


def _run_swept(tmp_path, monkeypatch, stage: str, scale=SWEPT):
    """``stage`` of set A on a swept tiny scale, the sweep set faked: (sets written, results/…/sweep, result)."""
    written = []
    _fake_sweep(monkeypatch, written)
    result = _run(tmp_path, scale=scale, sets=("A",), stages=[stage])
    return written, tmp_path / "results" / scale.name / "sweep", result


def test_sweep_scores_every_a0_a1_run_and_writes_gaps_by_snr_and_night_light(tmp_path, stand_ins, monkeypatch):  # noqa: F811
    written, out, result = _run_swept(tmp_path, monkeypatch, "sweep")
    assert written == [("A", 48)]
    per_sample = sorted(p.name for p in (out / "eval").glob("*_per_sample.csv"))
    assert per_sample == [f"A_{m}_seed{s}_per_sample.csv" for m in ("A0", "A1") for s in (0, 1)]  # not W-Net
    snr = pd.read_csv(out / "A_gaps_snr.csv")
    assert set(snr["metric"]) >= {"tm", "iou_pole"} and snr["x_bin"].nunique() == 4
    assert set(snr["seeds_a"]) == {2} and (snr.groupby("metric")["n_samples"].sum() == 48).all()
    night = pd.read_csv(out / "A_gaps_night_light.csv")
    assert sorted(night["x_mid"].unique()) == sorted(NIGHT_LIGHT) and set(night["n_samples"]) == {16}
    assert (out / "A_sweep.png").stat().st_size > 0 and (out / "A_sweep_night_light.png").stat().st_size > 0
    assert "sweep/A" in {r.name for r in result.stages}
    again = _run(tmp_path, scale=SWEPT, sets=("A",), stages=["sweep"])
    assert {r.name: r.cached for r in again.stages}["sweep/A"] and written == [("A", 48)]



def test_a_missing_per_sample_score_reruns_the_sweep(tmp_path, stand_ins, monkeypatch):  # noqa: F811
    written = []
    _fake_sweep(monkeypatch, written)
    _run(tmp_path, scale=SWEPT, sets=("A",), stages=["sweep"])
    scores = tmp_path / "results" / SWEPT.name / "sweep" / "eval" / "A_A1_seed1_per_sample.csv"
    kept = scores.read_bytes()
    scores.unlink()
    again = _run(tmp_path, scale=SWEPT, sets=("A",), stages=["sweep"])
    assert not {r.name: r.cached for r in again.stages}["sweep/A"]
    assert scores.read_bytes() == kept  # rescored alike: same checkpoint, same sweep set

def test_no_sweep_where_the_scale_has_none(tmp_path, stand_ins):  # noqa: F811
    result = _run(tmp_path, sets=("A",), stages=["sweep"])
    assert "sweep/A" not in {r.name for r in result.stages}
    assert not (tmp_path / "results" / TINY.name / "sweep").exists()


def test_sweep_ablation_changes_every_a1_run_by_snr_and_night_light(tmp_path, stand_ins, monkeypatch):  # noqa: F811
    written, out, result = _run_swept(tmp_path, monkeypatch, "sweep_ablation")
    assert written == [("A", 48)] and "sweep_ablation/A" in {r.name for r in result.stages}
    snr = pd.read_csv(out / "A_dvs_ablation_snr.csv")
    assert set(snr["mode"]) == {"zero", "swap", "swap_matched"}
    assert set(snr["model_a"]) == {"A1-zero", "A1-swap", "A1-swap_matched"}
    assert set(snr["model_b"]) == {"A1"} and set(snr["seeds"]) == {2} and set(snr["metric"]) == {"tm", "mae", "iou"}
    assert (snr.groupby(["mode", "metric"])["n_samples"].sum() == 48).all() and snr["x_bin"].nunique() == 4
    night = pd.read_csv(out / "A_dvs_ablation_night_light.csv")
    assert sorted(night["x_mid"].unique()) == sorted(NIGHT_LIGHT) and set(night["n_samples"]) == {16}
    assert all((out / f"A_dvs_ablation_{mode}.png").stat().st_size > 0 for mode in ("zero", "swap", "swap_matched"))
    assert not (out / "eval").exists()  # it scores no A0 and leaves the sweep's own files alone
    again = _run(tmp_path, scale=SWEPT, sets=("A",), stages=["sweep_ablation"])
    assert {r.name: r.cached for r in again.stages}["sweep_ablation/A"] and written == [("A", 48)]


def test_sweep_class_ablation_runs_only_the_class_mean_arm(tmp_path, stand_ins, monkeypatch):  # noqa: F811
    _, out, result = _run_swept(tmp_path, monkeypatch, "sweep_class_ablation", scale=ARMED)
    table = pd.read_csv(out / "A_classmean_dvs_ablation.csv")
    assert set(table["model"]) == {"A1-classmean"} and set(table["mode"]) == {"zero", "swap_matched"}
    # the stand-in sweep: every scene a moving CARLA-DVS night, 16 at each light level
    assert set(table["dvs_model"]) == {"all", "carla"} and set(table["n_samples"]) == {16}
    assert set(table["condition"]) == {"night, light 1", "night, light 1/3", "night, light 1/10"}
    assert {"iou_pole", "iou_vehicle", "tm"} <= set(table["metric"]) and (table["ci_low"] <= table["ci_high"]).all()
    assert (out / "A_classmean_dvs_ablation.png").stat().st_size > 0
    assert "sweep_class_ablation/A" in {r.name for r in result.stages}
    assert not (out / "A_dvs_ablation_snr.csv").exists()  # the A1 runs' ablation is its own stage
    again = _run(tmp_path, scale=ARMED, sets=("A",), stages=["sweep_class_ablation"])
    assert {r.name: r.cached for r in again.stages}["sweep_class_ablation/A"]
    assert "sweep_class_ablation/A" not in {r.name for r in _run(tmp_path, scale=SWEPT, sets=("A",),
                                                                stages=["sweep_class_ablation"]).stages}


def test_sweep_arms_scores_both_class_mean_arms_and_writes_their_gap(tmp_path, stand_ins, monkeypatch):  # noqa: F811
    _, out, result = _run_swept(tmp_path, monkeypatch, "sweep_arms", scale=ARMED)
    assert sorted(p.name for p in (out / "eval").glob("*_per_sample.csv")) == [
        "A_A0-classmean_seed0_per_sample.csv", "A_A1-classmean_seed0_per_sample.csv"]  # not A0 / A1
    snr = pd.read_csv(out / "A_arms_gaps_snr.csv")
    assert set(zip(snr["model_a"], snr["model_b"])) == {("A1-classmean", "A0-classmean")}
    assert {"tm", "iou_pole", "iou_pedestrian", "iou_vehicle"} <= set(snr["metric"]) and set(snr["seeds_a"]) == {1}
    night = pd.read_csv(out / "A_arms_gaps_night_light.csv")
    assert sorted(night["x_mid"].unique()) == sorted(NIGHT_LIGHT)
    assert (out / "A_arms_sweep.png").stat().st_size > 0 and not (out / "A_gaps_snr.csv").exists()
    assert {r.name: r.cached for r in _run(tmp_path, scale=ARMED, sets=("A",), stages=["sweep_arms"]).stages}[
        "sweep_arms/A"]
    # without both arms (the scale trains none) the stage has nothing to do
    assert "sweep_arms/A" not in {r.name for r in _run(tmp_path, scale=SWEPT, sets=("A",),
                                                      stages=["sweep_arms"]).stages}
    assert "sweep_arms/A" in {r.name for r in result.stages}


# trained otherwise than its baseline (one epoch: the stand-ins' data ignores the darkness), same runs
DARK = dataclasses.replace(SWEPT, name="tiny-swept-dark", max_epochs=1, baseline=SWEPT.name)


def _mean_tm(out, scale, model):
    """A model's TM on the sweep set, mean over its seeds, from the sweep stage's own score files."""
    files = sorted((out / scale.name / "sweep" / "eval").glob(f"A_{model}_seed*_per_sample.csv"))
    assert len(files) == len(scale.seeds)
    return sum(pd.read_csv(f)["tm"].mean() for f in files) / len(files)


def test_dark_pair_sets_a_dark_scales_pair_against_its_baselines_scene_by_scene(tmp_path, stand_ins,  # noqa: F811
                                                                               monkeypatch):
    from rgbdvs.scales import SCALES

    monkeypatch.setitem(SCALES, SWEPT.name, SWEPT)
    _fake_sweep(monkeypatch, [])
    with pytest.raises(FileNotFoundError, match=r"set against 'tiny-swept'.*reproduce --scale tiny-swept --stages sweep"):
        _run(tmp_path, scale=DARK, sets=("A",), stages=["dark_pair"])
    _run(tmp_path, scale=SWEPT, sets=("A",), stages=["sweep"])
    result = _run(tmp_path, scale=DARK, sets=("A",), stages=["dark_pair"])
    assert not {r.name: r.cached for r in result.stages}["dark_pair/A"]
    results, out = tmp_path / "results", tmp_path / "results" / DARK.name / "sweep"
    # every stand-in sweep scene is a night: the night row holds them all
    night = pd.read_csv(out / "A_dark_pair_time_of_day.csv").query("metric == 'tm'").set_index("quantity")
    today = _mean_tm(results, SWEPT, "A1") - _mean_tm(results, SWEPT, "A0")
    dark = _mean_tm(results, DARK, "A1") - _mean_tm(results, DARK, "A0")
    assert set(night["n_samples"]) == {48} and set(night["time_of_day"]) == {"night"}
    assert abs(dark - today) > 1e-6  # two pairs of differing weights
    assert night.loc["gap_today", "estimate"] == pytest.approx(today)
    assert night.loc["gap_dark", "estimate"] == pytest.approx(dark)
    assert night.loc["gap_shift", "estimate"] == pytest.approx(dark - today)
    assert night.loc["A1_shift", "estimate"] == pytest.approx(_mean_tm(results, DARK, "A1") - _mean_tm(results, SWEPT, "A1"))
    light = pd.read_csv(out / "A_dark_pair_night_light.csv")
    assert set(light["dvs_model"]) == {"all", "carla"} and sorted(light["x_mid"].unique()) == sorted(NIGHT_LIGHT)
    assert set(light["n_samples"]) == {16} and pd.read_csv(out / "A_dark_pair_snr.csv")["x_bin"].nunique() == 4
    assert (out / "A_dark_pair.png").stat().st_size > 0 and (out / "A_dark_pair_read_noise.png").stat().st_size > 0
    noise = pd.read_csv(out / "A_dark_pair_read_noise.csv").query("metric == 'tm' and quantity == 'gap_dark'")
    assert set(noise["night_light"]) == {"all"} and set(noise["n_samples"]) == {24}  # 8-scene cells left out
    for level in READ_NOISE:  # the gap of the scenes at that noise, from the sweep's own score files
        scores = {}
        for model in ("A0", "A1"):
            files = sorted((results / DARK.name / "sweep" / "eval").glob(f"A_{model}_seed*_per_sample.csv"))
            rows = pd.concat(pd.read_csv(f) for f in files)
            scores[model] = rows[rows["read_noise"] == level].groupby("index")["tm"].mean()
        assert noise.set_index("x_bin").loc[level, "estimate"] == pytest.approx((scores["A1"] - scores["A0"]).mean())
    again = _run(tmp_path, scale=DARK, sets=("A",), stages=["dark_pair"])
    assert {r.name: r.cached for r in again.stages}["dark_pair/A"]
    assert "dark_pair/A" not in {r.name for r in _run(tmp_path, scale=SWEPT, sets=("A",), stages=["dark_pair"]).stages}


def _counting(monkeypatch, module, name: str, calls: list, which):
    """Wrap ``module.name`` so that each call appends ``which(args, kwargs)`` to ``calls``."""
    real = getattr(module, name)

    def counted(*args, **kwargs):
        calls.append(which(args, kwargs))
        return real(*args, **kwargs)

    monkeypatch.setattr(module, name, counted)


def test_a_seed_joining_the_sweep_ablation_is_the_only_one_ablated_again(tmp_path, stand_ins, monkeypatch):  # noqa: F811
    """reproduce._per_run: the rerun for a new seed ablates that seed alone and writes the bytes a
    fresh directory, ablating every seed, writes; --force ablates them all again."""
    import rgbdvs.analysis.ablation as ablation

    calls = []
    _counting(monkeypatch, ablation, "ablate_dvs", calls, lambda args, kwargs: kwargs["seed"])
    _fake_sweep(monkeypatch, [])
    one = dict(scale=SWEPT, sets=("A",), models=("A0", "A1"), stages=["sweep_ablation"])
    _run(tmp_path / "grown", seeds=(0,), **one)
    _run(tmp_path / "grown", seeds=(0, 1), **one)
    assert calls == [0, 1]
    _run(tmp_path / "fresh", seeds=(0, 1), **one)
    assert calls == [0, 1, 0, 1]
    for name in ("A_dvs_ablation_snr.csv", "A_dvs_ablation_night_light.csv"):
        grown, fresh = (tmp_path / d / "results" / SWEPT.name / "sweep" / name for d in ("grown", "fresh"))
        assert grown.read_bytes() == fresh.read_bytes(), name
    _run(tmp_path / "grown", seeds=(0, 1), force=["sweep_ablation"], **one)
    assert calls[4:] == [0, 1]


def test_the_sweep_rescores_only_runs_without_readable_scores(tmp_path, stand_ins, monkeypatch):  # noqa: F811
    import rgbdvs.evaluate as evaluate

    calls = []
    _counting(monkeypatch, evaluate, "evaluate", calls, lambda args, kwargs: type(args[1]).__name__)
    written = []
    _fake_sweep(monkeypatch, written)
    one = dict(scale=SWEPT, sets=("A",), models=("A0", "A1"), stages=["sweep"])
    _run(tmp_path, **one)
    assert calls.count("SweepSamples") == 4
    out = tmp_path / "results" / SWEPT.name / "sweep"
    kept = {p.name: p.read_bytes() for p in (out / "eval").glob("*.csv")}
    (out / "eval" / "A_A1_seed1_per_sample.csv").unlink()  # the stage reruns ...
    memo = tmp_path / "runs" / SWEPT.name / "per_run" / "sweep"
    [broken] = memo.glob("A_A0_seed0-*.pkl")
    broken.write_bytes(b"not a pickle")  # ... and scores A0 seed 0 again: its kept scores are unreadable
    again = _run(tmp_path, **one)
    assert not {r.name: r.cached for r in again.stages}["sweep/A"]
    assert calls.count("SweepSamples") == 5
    assert {p.name: p.read_bytes() for p in (out / "eval").glob("*.csv")} == kept
    assert sorted(p.name.split("-")[0] for p in memo.glob("*.pkl")) == [f"A_{m}_seed{s}" for m in ("A0", "A1")
                                                                          for s in (0, 1)]


def test_a_fresh_clone_scores_only_the_runs_that_join_the_committed_sweep(tmp_path, stand_ins, monkeypatch):  # noqa: F811
    """reproduce._committed_scores: with runs/ gone (a fresh clone), the sweep rerun for a new seed
    scores that seed alone, keeps the committed scores' bytes and writes the tables that scoring
    every run writes; a committed score that no longer matches its record, or --force, is scored again."""
    import rgbdvs.evaluate as evaluate

    calls = []
    _counting(monkeypatch, evaluate, "evaluate", calls, lambda args, kwargs: type(args[1]).__name__)
    _fake_sweep(monkeypatch, [])
    one = dict(scale=SWEPT, sets=("A",), models=("A0", "A1"), stages=["evaluate", "sweep"])  # committed runs

    def scored() -> int:
        return calls.count("SweepSamples")

    def clone(name: str, seeds: tuple[int, ...], **kwargs) -> dict[str, bytes]:
        shutil.rmtree(tmp_path / name / "runs", ignore_errors=True)  # no per-run scores on this machine
        _run(tmp_path / name, seeds=seeds, **one, **kwargs)
        out = tmp_path / name / "results" / SWEPT.name / "sweep"
        return {p.relative_to(out).as_posix(): p.read_bytes() for p in out.rglob("*.csv")}

    first = clone("grown", (0,))
    assert scored() == 2
    grown = clone("grown", (0, 1))
    assert scored() == 4  # seed 1 of A0 and of A1 only
    assert all(grown[name] == data for name, data in first.items() if name.startswith("eval/"))
    assert clone("fresh", (0, 1)) == grown and scored() == 8  # every run scored: the same bytes

    tampered = tmp_path / "grown" / "results" / SWEPT.name / "sweep" / "eval" / "A_A0_seed0_per_sample.csv"
    tampered.write_text(tampered.read_text().replace("night", "day", 1))
    assert clone("grown", (0, 1)) == grown and scored() == 9  # that run alone, scored again
    assert clone("grown", (0, 1), force=["sweep"]) == grown and scored() == 13


def _sweep_verb(argv: list[str]) -> None:
    import argparse

    from rgbdvs.cli import sweep as verb

    verb.run(verb.add_parser(argparse.ArgumentParser().add_subparsers()).parse_args(argv))


@pytest.mark.parametrize("scale, stage, model, tables", [
    (SWEPT, "sweep_ablation", "A1", ("A_dvs_ablation_snr.csv", "A_dvs_ablation_night_light.csv")),
    (ARMED, "sweep_class_ablation", "A1-classmean", ("A_classmean_dvs_ablation.csv",)),
])
def test_the_workflow_verbs_write_the_stages_sweep_ablation_tables(tmp_path, stand_ins, monkeypatch,  # noqa: F811
                                                                    scale, stage, model, tables):
    """`sweep ablate` per run, then `sweep ablation` (the workflow's sweep_ablate and sweep_ablation
    rules) on the stage's committed runs and sweep set: the stage's tables, byte for byte."""
    from rgbdvs.scales import SCALES

    monkeypatch.setitem(SCALES, scale.name, scale)
    _fake_sweep(monkeypatch, [])
    _run(tmp_path, scale=scale, sets=("A",), stages=[stage, "evaluate"])  # evaluate commits the runs
    results = tmp_path / "results" / scale.name
    out = results / "sweep"
    (sweep_root,) = {p.parent for p in (tmp_path / "runs").rglob("sweep.json")}
    runs = sorted(p.parent.name for p in (results / "runs").glob(f"A_{model}_seed*/manifest.json"))
    assert runs, "the stage committed no run of the model"
    verbs = tmp_path / "verbs"
    shutil.copytree(results / "runs", verbs / "runs")
    common = ["--scale", scale.name, "--set", "A", "--results", str(verbs), "--ablations", str(tmp_path / "ablations")]
    for tag in runs:
        _sweep_verb(["ablate", *common, "--run", tag, "--sweep", str(sweep_root), "--quiet"])
    _sweep_verb(["ablation", *common, "--model", model, "--runs", *runs])
    for name in tables:
        assert (verbs / "sweep" / name).read_bytes() == (out / name).read_bytes(), name

"""The sweep's verbs (``python -m rgbdvs sweep …``) as the workflow's rules call them, on committed
tiny runs and a stand-in sweep set: each run's scores, the pairs' gap tables, the DVS ablations
and their tables, a darker-night scale's pair against its baseline's, and the same tables from a
fresh clone's committed runs."""

from __future__ import annotations

import dataclasses
import json
import shutil
import sys
import types
from pathlib import Path

import pandas as pd
import pytest
from pipeline import Machine, planned, verb
from standins import TINY, RandomSamples, install_models, install_scales

from rgbdvs.analysis.sweep_outputs import ablation_modes, ablation_outputs, dark_pair_outputs, pair_outputs
from rgbdvs.cli import sweep as sweep_verb
from rgbdvs.constants import CLASSMEAN_ARM
from rgbdvs.runs import RunTag

SWEPT = dataclasses.replace(TINY, name="tiny-swept", seeds=(0, 1), classmean_seeds=(0,), sweep_samples=48,
                            sets=("A",))
# a darker-night scale's stand-in: the same A0/A1 runs trained otherwise (one epoch), set against SWEPT's
DARK = dataclasses.replace(SWEPT, name="tiny-swept-dark", max_epochs=1, classmean_seeds=(), baseline=SWEPT.name)
SWEEP_MODELS = ("A0", "A1", "A0-classmean", CLASSMEAN_ARM)  # the models the sweep scores (no W-Net)
RUNS = {SWEPT.name: planned(SWEPT, ("A",), SWEEP_MODELS), DARK.name: planned(DARK, ("A",), ("A0", "A1"))}
ABLATED = {"A1": [t for t in RUNS[SWEPT.name] if t.model == "A1"],
           CLASSMEAN_ARM: [t for t in RUNS[SWEPT.name] if t.model == CLASSMEAN_ARM]}
NIGHT_LIGHT = (1.0, 1 / 3, 0.1)
READ_NOISE = (6.0, 24.0)  # 8 scenes per (light, noise) of 48: too few for per-light cells, 24 pooled


class SweepSamples(RandomSamples):
    """Random samples with the sweep's metadata: one DVS model, moving ego, every sample a night,
    16 at each light level."""

    def __init__(self, n: int, size: int) -> None:
        super().__init__(n, size=size, seed=99)
        for i, item in enumerate(self.items):
            item["meta"].update(time_of_day="night", ego_speed=5.0, dvs_model="carla", boundary_cnr=8.0 * i / n,
                                night_light=NIGHT_LIGHT[i % 3], read_noise=READ_NOISE[(i // 3) % 2])


def fake_sweep(monkeypatch) -> list[tuple]:
    """A stand-in sweep generator (its sets serve ``SweepSamples``); returns the calls it gets."""
    import rgbdvs.data as data

    calls: list[tuple] = []

    def write_sweep_set(root, set_name, n, *, seed, image_size, workers, progress):
        Path(root).mkdir(parents=True, exist_ok=True)
        (Path(root) / "sweep.json").write_text(json.dumps({"n": n, "image_size": image_size}))
        calls.append((set_name, n, seed, image_size))

    fake = types.ModuleType("rgbdvs.synthetic.sweep")
    fake.write_sweep_set = write_sweep_set
    monkeypatch.setitem(sys.modules, "rgbdvs.synthetic.sweep", fake)
    ordinary = data.AuthorsLayoutDataset

    def dataset(root, folder):
        if (Path(root) / "sweep.json").exists():
            info = json.loads((Path(root) / "sweep.json").read_text())
            return SweepSamples(info["n"], info["image_size"])
        return ordinary(root, folder)

    monkeypatch.setattr(data, "AuthorsLayoutDataset", dataset)
    return calls


def sweep(action: str, scale, root: Path, *args: str) -> None:
    verb(sweep_verb, [action, "--scale", scale.name, "--set", "A", "--results", str(root / "results" / scale.name),
                      *args])


def sweep_folder(root: Path, scale) -> Path:
    return root / "runs" / scale.name / "sweep" / "A"


def ablations(root: Path) -> Path:
    return root / "runs" / SWEPT.name / "sweep" / "ablation"


def run_sweep(root: Path) -> None:
    """The sweep rules' jobs of both scales, in order: the set, each run's score, the pairs, each
    A1 and arm run's ablation and each model's table, the dark pair."""
    for scale in (SWEPT, DARK):
        folder = ["--sweep", str(sweep_folder(root, scale))]
        verb(sweep_verb, ["set", "--scale", scale.name, "--set", "A", *folder, "--quiet"])
        for tag in RUNS[scale.name]:
            sweep("score", scale, root, "--run", str(tag), *folder, "--quiet")
    sweep("pair", SWEPT, root, "--runs", *(str(t) for t in RUNS[SWEPT.name] if t.model in ("A0", "A1")))
    arms = [str(t) for t in RUNS[SWEPT.name] if t.model in ("A0-classmean", CLASSMEAN_ARM)]
    sweep("pair", SWEPT, root, "--pair", "arms_", "--runs", *arms)
    for model, tags in ABLATED.items():
        for tag in tags:
            sweep("ablate", SWEPT, root, "--run", str(tag), "--sweep", str(sweep_folder(root, SWEPT)),
                  "--ablations", str(ablations(root)), "--quiet")
        sweep("ablation", SWEPT, root, "--model", model, "--ablations", str(ablations(root)),
              "--runs", *map(str, tags))
    sweep("dark-pair", DARK, root, "--baseline-results", str(root / "results" / SWEPT.name),
          "--runs", *map(str, RUNS[DARK.name]))


@dataclasses.dataclass
class Swept:
    root: Path
    made: tuple[tuple, ...]  # the sweep generator's calls while the fixture swept
    generated: list[tuple]  # its calls so far

    def out(self, scale=SWEPT) -> Path:
        return self.root / "results" / scale.name / "sweep"

    def scores(self, tag: RunTag, scale=SWEPT) -> pd.DataFrame:
        return pd.read_csv(self.out(scale) / "eval" / f"{tag}_per_sample.csv")


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """Both scales trained and committed on one machine, then swept."""
    with pytest.MonkeyPatch.context() as patch:
        install_models(patch)
        install_scales(patch, SWEPT, DARK)
        generated = fake_sweep(patch)
        root = tmp_path_factory.mktemp("trained")
        for scale in (SWEPT, DARK):
            Machine(root, scale).run_scale(RUNS[scale.name], aggregates=())
        run_sweep(root)
        yield Swept(root, tuple(generated), generated)


def mean_tm(swept: Swept, scale, model: str, keep=slice(None)) -> float:
    """``model``'s TM on the sweep scenes ``keep`` selects (a mask of the 48), mean over its seeds."""
    tags = [t for t in RUNS[scale.name] if t.model == model]
    return sum(swept.scores(t, scale)["tm"][keep].mean() for t in tags) / len(tags)


def test_the_sweep_set_is_made_once_per_scale_with_its_size_and_keyed(swept):
    assert swept.made == (("A", 48, 0, 8),) * 2  # SWEPT's, DARK's
    keys = [json.loads((sweep_folder(swept.root, s) / sweep_verb.KEY_FILE).read_text()) for s in (SWEPT, DARK)]
    assert keys == [{"set": "A", "n": 48, "seed": 0, "image_size": 8}] * 2  # the same scenes: the dark pair pairs


def test_every_run_is_scored_on_every_sweep_scene(swept):
    files = sorted(p.name for p in (swept.out() / "eval").glob("*_per_sample.csv"))
    assert files == sorted(f"{t}_per_sample.csv" for t in RUNS[SWEPT.name])
    for tag in RUNS[SWEPT.name]:
        scores = swept.scores(tag)
        assert scores["index"].tolist() == list(range(48)) and set(scores["time_of_day"]) == {"night"}
        assert scores["night_light"].tolist() == [NIGHT_LIGHT[i % 3] for i in range(48)]
    a1 = [swept.scores(t)["tm"] for t in ABLATED["A1"]]
    assert not a1[0].equals(a1[1])  # two seeds' weights, two score files


@pytest.mark.parametrize("prefix, model_a, model_b, seeds", [("", "A1", "A0", 2),
                                                              ("arms_", CLASSMEAN_ARM, "A0-classmean", 1)])
def test_a_pairs_gaps_by_snr_and_night_light(swept, prefix, model_a, model_b, seeds):
    snr_csv, night_csv, *pngs = pair_outputs(swept.out(), "A", prefix)
    snr = pd.read_csv(snr_csv)
    assert set(zip(snr["model_a"], snr["model_b"])) == {(model_a, model_b)}  # the other pair's scores left out
    assert set(snr["metric"]) == {"tm", "iou_pole", "iou_vehicle", "iou_pedestrian"} and snr["x_bin"].nunique() == 4
    assert set(snr["seeds_a"]) == {seeds} and (snr.groupby("metric")["n_samples"].sum() == 48).all()
    night = pd.read_csv(night_csv).query("metric == 'tm'").set_index("x_mid")
    assert sorted(night.index) == sorted(NIGHT_LIGHT) and set(night["n_samples"]) == {16}
    for level in NIGHT_LIGHT:  # the gap of the scenes at that light, from the score files
        at = [NIGHT_LIGHT[i % 3] == level for i in range(48)]
        assert night.loc[level, "difference"] == pytest.approx(mean_tm(swept, SWEPT, model_a, at)
                                                               - mean_tm(swept, SWEPT, model_b, at))
    assert all(Path(p).stat().st_size > 0 for p in pngs)


def test_the_sweep_ablation_changes_every_a1_run_by_snr_and_night_light(swept):
    for tag in ABLATED["A1"]:
        folder = ablations(swept.root) / str(tag)
        intact = pd.read_csv(folder / "intact_per_sample.csv")
        pd.testing.assert_frame_equal(intact, swept.scores(tag)[intact.columns])  # the run's own sweep scores
        for mode in ("zero", "swap", "swap_matched"):
            assert not pd.read_csv(folder / f"{mode}_per_sample.csv")["tm"].equals(intact["tm"]), (tag, mode)
    snr_csv, night_csv, *pngs = ablation_outputs(swept.out(), "A", "A1")
    snr = pd.read_csv(snr_csv)
    assert set(snr["mode"]) == {"zero", "swap", "swap_matched"}
    assert set(snr["model_a"]) == {"A1-zero", "A1-swap", "A1-swap_matched"} and set(snr["model_b"]) == {"A1"}
    assert set(snr["seeds"]) == {2} and set(snr["metric"]) == {"tm", "mae", "iou"} and snr["x_bin"].nunique() == 4
    assert (snr.groupby(["mode", "metric"])["n_samples"].sum() == 48).all()
    night = pd.read_csv(night_csv).query("metric == 'tm' and mode == 'zero'").set_index("x_mid")
    assert sorted(night.index) == sorted(NIGHT_LIGHT) and set(night["n_samples"]) == {16}
    for level in NIGHT_LIGHT:  # the mean change of the scenes at that light, from the per-run tables
        changes = []
        for tag in ABLATED["A1"]:
            folder = ablations(swept.root) / str(tag)
            intact, zero = (pd.read_csv(folder / f"{name}_per_sample.csv") for name in ("intact", "zero"))
            changes.append((zero["tm"] - intact["tm"])[intact["night_light"] == level].mean())
        assert night.loc[level, "difference"] == pytest.approx(sum(changes) / len(changes))
    assert [Path(p).name for p in pngs] == [f"A_dvs_ablation_{m}.png" for m in ("zero", "swap", "swap_matched")]
    assert all(Path(p).stat().st_size > 0 for p in pngs)


def test_the_class_ablation_runs_only_the_class_mean_arm(swept):
    (tag,) = ABLATED[CLASSMEAN_ARM]
    folder = ablations(swept.root) / str(tag)
    assert sorted(p.name for p in folder.glob("*_per_sample.csv")) == [
        "intact_per_sample.csv", "swap_matched_per_sample.csv", "zero_per_sample.csv"]
    with pytest.raises(KeyError, match="no sweep ablation of 'A0-classmean'"):
        ablation_modes("A0-classmean")
    csv, png = ablation_outputs(swept.out(), "A", CLASSMEAN_ARM)
    table = pd.read_csv(csv)
    assert set(table["model"]) == {CLASSMEAN_ARM} and set(table["mode"]) == {"zero", "swap_matched"}
    # the stand-in sweep: every scene a moving CARLA-DVS night, 16 at each light level
    assert set(table["dvs_model"]) == {"all", "carla"} and set(table["n_samples"]) == {16}
    assert set(table["condition"]) == {"night, light 1", "night, light 1/3", "night, light 1/10"}
    assert {"iou_pole", "iou_vehicle", "tm"} <= set(table["metric"]) and (table["ci_low"] <= table["ci_high"]).all()
    intact, zero = (pd.read_csv(folder / f"{name}_per_sample.csv") for name in ("intact", "zero"))
    row = table.query("mode == 'zero' and dvs_model == 'all' and condition == 'night, light 1/3' and metric == 'tm'")
    at = intact["night_light"] == 1 / 3
    assert row["change"].item() == pytest.approx((zero["tm"] - intact["tm"])[at].mean())
    assert Path(png).stat().st_size > 0


@pytest.mark.parametrize("model", ["A1", CLASSMEAN_ARM])
def test_a_models_ablation_tables_read_its_runs_alone(swept, tmp_path, model):
    """Given every ablated run, ``sweep ablation --model`` writes that model's tables alone, the
    bytes of the tables of its own runs."""
    every = [str(t) for tags in ABLATED.values() for t in tags]
    verb(sweep_verb, ["ablation", "--scale", SWEPT.name, "--set", "A", "--results", str(tmp_path), "--model", model,
                      "--ablations", str(ablations(swept.root)), "--runs", *every])
    written = sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*") if p.is_file())
    outputs = ablation_outputs(tmp_path / "sweep", "A", model)
    assert written == sorted(p.relative_to(tmp_path).as_posix() for p in outputs)
    for mine in outputs:
        if mine.suffix == ".csv":
            assert mine.read_bytes() == (swept.out() / mine.name).read_bytes(), mine.name


def test_the_dark_pair_sets_a_dark_scales_pair_against_its_baselines_scene_by_scene(swept):
    time_csv, light_csv, snr_csv, noise_csv, png, noise_png = dark_pair_outputs(swept.out(DARK), "A")
    # every stand-in sweep scene is a night: the night row holds them all
    night = pd.read_csv(time_csv).query("metric == 'tm'").set_index("quantity")
    today = mean_tm(swept, SWEPT, "A1") - mean_tm(swept, SWEPT, "A0")
    dark = mean_tm(swept, DARK, "A1") - mean_tm(swept, DARK, "A0")
    assert set(night["n_samples"]) == {48} and set(night["time_of_day"]) == {"night"}
    assert abs(dark - today) > 1e-6  # two pairs of differing weights
    assert night.loc["gap_today", "estimate"] == pytest.approx(today)
    assert night.loc["gap_dark", "estimate"] == pytest.approx(dark)
    assert night.loc["gap_shift", "estimate"] == pytest.approx(dark - today)
    assert night.loc["A1_shift", "estimate"] == pytest.approx(mean_tm(swept, DARK, "A1") - mean_tm(swept, SWEPT, "A1"))
    light = pd.read_csv(light_csv)
    assert set(light["dvs_model"]) == {"all", "carla"} and sorted(light["x_mid"].unique()) == sorted(NIGHT_LIGHT)
    assert set(light["n_samples"]) == {16} and pd.read_csv(snr_csv)["x_bin"].nunique() == 4
    noise = pd.read_csv(noise_csv).query("metric == 'tm' and quantity == 'gap_dark'").set_index("x_bin")
    assert set(noise["night_light"]) == {"all"} and set(noise["n_samples"]) == {24}  # 8-scene cells left out
    for level in READ_NOISE:  # the gap of the scenes at that noise, from the score files
        at = [READ_NOISE[(i // 3) % 2] == level for i in range(48)]
        assert noise.loc[level, "estimate"] == pytest.approx(mean_tm(swept, DARK, "A1", at)
                                                             - mean_tm(swept, DARK, "A0", at))
    assert Path(png).stat().st_size > 0 and Path(noise_png).stat().st_size > 0


def test_the_dark_pair_needs_the_baselines_sweep_scores(swept, tmp_path):
    with pytest.raises(FileNotFoundError, match=f"no \\*_per_sample.csv under {tmp_path}"):
        sweep("dark-pair", DARK, swept.root, "--baseline-results", str(tmp_path), "--runs", *map(str, RUNS[DARK.name]))


def test_a_rescoring_without_the_sweep_set_makes_it_and_writes_the_same_scores(swept, tmp_path):
    tag = ABLATED["A1"][0]
    shutil.copytree(swept.root / "results" / SWEPT.name / "runs", tmp_path / "results" / SWEPT.name / "runs")
    generated = len(swept.generated)
    sweep("score", SWEPT, tmp_path, "--run", str(tag), "--sweep", str(sweep_folder(tmp_path, SWEPT)), "--quiet")
    assert swept.generated[generated:] == [("A", 48, 0, 8)]
    name = f"eval/{tag}_per_sample.csv"
    assert (tmp_path / "results" / SWEPT.name / "sweep" / name).read_bytes() == (swept.out() / name).read_bytes()


def test_a_fresh_clone_computes_the_sweep_tables_of_the_machine_that_trained(swept, tmp_path):
    """With only the committed runs (no runs/ folder, no sweep output), every sweep CSV comes out
    byte for byte as on the machine that trained."""
    for scale in (SWEPT, DARK):
        shutil.copytree(swept.root / "results" / scale.name / "runs", tmp_path / "results" / scale.name / "runs")
    run_sweep(tmp_path)

    def tables(root: Path) -> dict[str, bytes]:
        return {p.relative_to(root).as_posix(): p.read_bytes() for p in (root / "results").glob("*/sweep/**/*.csv")}

    trained, fresh = tables(swept.root), tables(tmp_path)
    assert len(trained) == 6 + 2 + 2 + 2 + 1 + 4 + 4  # scores, the pairs, the ablations; the dark scores and pair
    assert fresh == trained


@pytest.mark.parametrize("action, missing", [
    ("set", "--sweep"), ("score", "--sweep, --results, --run"), ("pair", "--results"),
    ("dark-pair", "--results, --baseline-results"), ("ablate", "--sweep, --results, --run, --ablations"),
    ("ablation", "--results, --ablations, --model")])
def test_each_action_names_the_arguments_it_lacks(action, missing):
    with pytest.raises(ValueError, match=f"^sweep {action}: give {missing}$"):
        verb(sweep_verb, [action, "--scale", "ci", "--set", "A"])

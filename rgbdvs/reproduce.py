"""The whole experiment of the paper, end to end, at a named scale (``rgbdvs.scales``).

Stages, in order: ``data`` (synthetic sets A and B in the authors' layout), ``train`` (A0 and
A1 per seed, W-Net), ``evaluate`` (test metrics at batch size 1, FPS), ``table1``, ``figure3``,
``figure4``. Checkpoints and data go under ``runs/<scale>/`` (not committed), everything the
report cites under ``results/<scale>/``.

Stage cache: every stage's outputs are keyed by a hash of its configuration and of the hashes of
the stages it reads. A stage whose outputs exist under the same hash is skipped ("cached"), so
notebooks that call ``run(scale=...)`` or ``load_results(scale)`` share the trained runs instead
of training again. The hash covers configurations, not source code: after changing the code a
stage depends on, pass ``force=[stage, ...]`` (``--force train,evaluate``); a cached stage
whose package sources changed since it ran is flagged in the progress line and in
provenance.json. Training runs live in a folder named by their hash, so an interrupted run
resumes from its last epoch when called again with the same settings. A run restricted to some
models or sets (``--only``, ``--sets``) rewrites Table 1 and the figures with just those.

Layout: the pipeline is ``STAGES_LIST``, one ``Stage`` record per stage (its name, the stages it
needs, its source modules, and per unit its key, outputs, run and publish functions), and
``run`` loops over it. Adding a stage is one record and its module-level functions. Provenance
lives in ``rgbdvs.provenance``, run tags and reading results back in ``rgbdvs.runs``.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import torch

from rgbdvs import provenance
from rgbdvs.constants import PAPER_MODELS
from rgbdvs.fileio import write_text
from rgbdvs.runs import ROOT, RunTag, collect_test_results, group_logs, load_results  # noqa: F401 (load_results: old home)
from rgbdvs.scales import Scale, get_scale
from rgbdvs.splits import SETS
from rgbdvs.train import TrainConfig

# Figure 4 of the paper: a night sample of test set B and a cloudy-day sample of test set A.
FIGURE4_SAMPLES = (("B", {"time_of_day": "night"}, "test B, night"),
                   ("A", {"weather": "cloudy", "time_of_day": ("morning", "noon")}, "test A, cloudy day"))
FIGURE3_MODELS = ("A0", "A1")
# The package sources each stage's outputs depend on (STAGE.code). Not part of the cache key
# (editing a model would otherwise force hours of retraining): a cached stage whose sources
# changed since it ran is reported, and `force` reruns it.
_DATA_CODE = ("constants.py", "splits.py", "encoding.py", "events.py", "data.py", "synthetic")
_TRAIN_CODE = _DATA_CODE + ("models", "losses.py", "metrics.py", "batching.py", "checkpoint.py", "rng.py", "train.py")


def _hash(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]


# --- the plan -------------------------------------------------------------------------------


@dataclass
class Plan:
    """Everything one reproduction depends on, resolved from the scale and the overrides."""

    scale: Scale
    seeds: tuple[int, ...]
    wnet_seeds: tuple[int, ...]
    models: tuple[str, ...]
    sets: tuple[str, ...]
    device: str
    runs: Path  # runs/<scale>
    out: Path  # results/<scale>
    data_root: Path | None = None  # an existing set in the authors' layout (e.g. their release)
    progress: bool = True

    def train_config(self, model: str, seed: int) -> TrainConfig:
        s = self.scale
        common = dict(seed=seed, device=self.device, num_workers=s.workers)
        if model == "W-Net":
            return TrainConfig.for_wnet(model_options={"width": s.wnet_width}, batch_size=s.wnet_batch_size,
                                        max_epochs=s.wnet_max_epochs, **common)
        return TrainConfig(model=model, batch_size=s.batch_size, max_epochs=s.max_epochs, **common)

    def runs_of(self, model: str) -> tuple[int, ...]:
        return self.wnet_seeds if model == "W-Net" else self.seeds

    def run_list(self) -> list[RunTag]:
        return [RunTag(st, m, seed) for st in self.sets for m in self.models for seed in self.runs_of(m)]


class Context:
    """What the stages share in one invocation: the plan, the opened datasets, the stage hashes."""

    def __init__(self, plan: Plan) -> None:
        self.plan = plan
        self.hashes: dict[str, str] = {}  # unit label ("train/A/A1/seed0") → its stage hash
        self._open: dict[tuple[str, str], Any] = {}

    def data_root(self, set_name: str) -> Path:
        # The authors' release holds both sets in one root (Tr1/Va2/Te2 = A, Tr2/Va1/Te1 = B).
        return self.plan.data_root or self.plan.runs / "data" / set_name

    def dataset(self, set_name: str, split: str):
        """The authors'-layout dataset of one split, opened once, on demand."""
        from rgbdvs.data import AuthorsLayoutDataset

        if (set_name, split) not in self._open:
            self._open[(set_name, split)] = AuthorsLayoutDataset(self.data_root(set_name), (set_name, split))
        return self._open[(set_name, split)]


# --- the stages: one unit at a time (a set, a run, or the whole stage) ----------------------


def _data_units(ctx: Context) -> list[str]:
    return list(ctx.plan.sets)


def _data_key(ctx: Context, set_name: str) -> dict[str, Any]:
    if ctx.plan.data_root:
        return {"set": set_name, "data_root": str(ctx.plan.data_root)}
    s = ctx.plan.scale
    return {"set": set_name, "sizes": s.sizes, "seed": s.data_seed, "image_size": s.image_size, **_dvs_source(s)}


def _dvs_source(scale: Scale) -> dict[str, str]:
    """The generator's DVS model for the key and the writer; "linear" (the only source before the
    setting existed) stays implicit, so that the keys and data of ci and medium are unchanged."""
    return {} if scale.dvs_source == "linear" else {"dvs_source": scale.dvs_source}


def _data_outputs(ctx: Context, set_name: str) -> list[Path]:
    return [ctx.data_root(set_name)]


def run_data(ctx: Context, set_name: str) -> None:
    """Generate the synthetic set in the authors' layout, or open a given one once to check it."""
    if ctx.plan.data_root:
        for split in ("train", "val", "test"):
            ctx.dataset(set_name, split)
        return
    from rgbdvs.data import write_dataset

    root, key, scale = ctx.data_root(set_name), _data_key(ctx, set_name), ctx.plan.scale
    marker = root / "reproduce_key.json"
    if root.exists() and (not marker.is_file() or json.loads(marker.read_text()) != key):
        shutil.rmtree(root)  # a set of another configuration
    root.mkdir(parents=True, exist_ok=True)
    marker.write_text(json.dumps(key, sort_keys=True))
    # write_dataset skips samples already on disk, so an interrupted set resumes; the stamp is
    # written only after it returns, so a half-written set reruns.
    write_dataset(root, set_name, sizes=dict(scale.sizes), seed=scale.data_seed, image_size=scale.image_size,
                  workers=scale.data_workers, progress=ctx.plan.progress, **_dvs_source(scale))


def _train_key(ctx: Context, tag: RunTag) -> dict[str, Any]:
    config = ctx.plan.train_config(tag.model, tag.seed).to_dict()
    # Settings that do not change the result stay out of the hash.
    settings = {k: v for k, v in config.items() if k not in ("progress", "num_workers")}
    return {"train": settings, "data": ctx.hashes[f"data/{tag.set}"]}


def train_dir(ctx: Context, tag: RunTag) -> Path:
    """A run's folder, named by its hash: an interrupted run with the same settings resumes there."""
    return ctx.plan.runs / "train" / tag.set / tag.model / f"seed{tag.seed}-{_hash(_train_key(ctx, tag))[:8]}"


def _train_outputs(ctx: Context, tag: RunTag) -> list[Path]:
    return [train_dir(ctx, tag) / "best.pt", train_dir(ctx, tag) / "log.csv"]


def run_train(ctx: Context, tag: RunTag) -> None:
    from rgbdvs.train import train

    config = ctx.plan.train_config(tag.model, tag.seed)
    config.progress = ctx.plan.progress
    train(config, ctx.dataset(tag.set, "train"), ctx.dataset(tag.set, "val"), train_dir(ctx, tag))


def publish_train(ctx: Context, tag: RunTag) -> None:
    shutil.copyfile(train_dir(ctx, tag) / "log.csv", _mkdir(ctx.plan.out / "logs") / f"{tag}.csv")


def _eval_key(ctx: Context, tag: RunTag) -> dict[str, Any]:
    s = ctx.plan.scale
    return {"train": ctx.hashes[_label("train", tag)], "data": ctx.hashes[f"data/{tag.set}"],
            "limit": s.eval_samples, "fps": [s.fps_warmup, s.fps_repeats], "device": ctx.plan.device}


def _eval_outputs(ctx: Context, tag: RunTag) -> list[Path]:
    folder = ctx.plan.runs / "eval" / str(tag)
    return [folder / "summary.csv", folder / "fps.json"]


def run_evaluate(ctx: Context, tag: RunTag) -> None:
    """Test metrics at batch size 1 and FPS of a run's best checkpoint."""
    from rgbdvs.checkpoint import load_checkpoint, model_from_checkpoint
    from rgbdvs.evaluate import evaluate, measure_fps

    plan, test_set = ctx.plan, ctx.dataset(tag.set, "test")
    best = load_checkpoint(train_dir(ctx, tag) / "best.pt", map_location=plan.device)
    model = model_from_checkpoint(best, device=plan.device)
    evaluation = evaluate(model, test_set, device=plan.device, limit=plan.scale.eval_samples, progress=plan.progress)
    fps = measure_fps(model, test_set[0], device=plan.device, warmup=plan.scale.fps_warmup,
                      repeats=plan.scale.fps_repeats)
    folder = _eval_outputs(ctx, tag)[0].parent
    evaluation.save(folder)
    write_text(folder / "fps.json", json.dumps({**fps.to_dict(), "best_epoch": best["epoch"],
                                                "best_val_tm": best["val_tm"]}, indent=1))


def publish_evaluate(ctx: Context, tag: RunTag) -> None:
    dest = _mkdir(ctx.plan.out / "eval")
    for f in (ctx.plan.runs / "eval" / str(tag)).iterdir():
        shutil.copyfile(f, dest / f"{tag}_{f.name}")


def _table1_outputs(ctx: Context, _: None) -> list[Path]:
    return [ctx.plan.out / name for name in ("table1.csv", "table1.md", "test_results.csv")]


def run_table1(ctx: Context, _: None) -> None:
    from rgbdvs.tables import write_table1

    results = collect_test_results(ctx.plan.out / "eval", ctx.plan.run_list())
    write_text(ctx.plan.out / "test_results.csv", results.to_csv(index=False))
    write_table1(results, ctx.plan.out)


def _figure3_runs(ctx: Context) -> list[RunTag]:
    return [t for t in ctx.plan.run_list() if t.model in FIGURE3_MODELS]


def run_figure3(ctx: Context, _: None) -> None:
    from rgbdvs.figures import figure3

    logs = {tag: ctx.plan.out / "logs" / f"{tag}.csv" for tag in _figure3_runs(ctx)}
    figure3(group_logs(logs), path=ctx.plan.out / "figure3.png")


def _figure4_picks(ctx: Context) -> list[tuple]:
    return [(s, c, t) for s, c, t in FIGURE4_SAMPLES if s in ctx.plan.sets]


def _figure4_runs(ctx: Context) -> dict[str, RunTag]:
    """The first seed of each (set, model): the runs Figure 4 shows."""
    plan = ctx.plan
    return {f"{s}/{m}": RunTag(s, m, plan.runs_of(m)[0]) for s in plan.sets for m in plan.models}


def run_figure4(ctx: Context, _: None) -> None:
    from rgbdvs.checkpoint import model_from_checkpoint
    from rgbdvs.figures import figure4, pick_sample

    plan, picks, first = ctx.plan, _figure4_picks(ctx), _figure4_runs(ctx)
    samples, chosen = [], {}
    for set_name, conditions, title in picks:
        test = ctx.dataset(set_name, "test")
        i = pick_sample(test, describe=title, **conditions)
        samples.append((title, test[i]))
        chosen[title] = {"set": set_name, "index": i, "meta": test[i].get("meta")}
    # Each sample is predicted by the models trained on its own set, as in the paper.
    models = {m: [model_from_checkpoint(train_dir(ctx, first[f"{s}/{m}"]) / "best.pt", device=plan.device)
                  for s, _, _ in picks] for m in plan.models}
    figure4(models, samples, device=plan.device, path=plan.out / "figure4.png")
    write_text(plan.out / "figure4_samples.json", json.dumps(chosen, indent=1, default=str))


def _gap_runs(ctx: Context) -> list[RunTag]:
    return [t for t in ctx.plan.run_list() if t.model in ("A0", "A1", "W-Net")]


def _gaps_outputs(ctx: Context, _: None) -> list[Path]:
    return [ctx.plan.out / "gaps.csv", ctx.plan.out / "gaps.png"]


def run_gaps(ctx: Context, _: None) -> None:
    """Paired A1 − A0 and A1 − W-Net gaps with hierarchical-bootstrap CIs (rgbdvs.stats), and their figure."""
    from rgbdvs.gap_figure import gap_figure
    from rgbdvs.stats import compare_pairs, load_per_sample, write_csv

    table = load_per_sample(ctx.plan.out / "eval")
    wanted = {(t.set, t.model, t.seed) for t in _gap_runs(ctx)}  # not stale files of other runs
    table = table[[key in wanted for key in zip(table["set"].astype(str), table["model"], table["run_seed"])]]
    gaps_csv, gaps_png = _gaps_outputs(ctx, None)
    gaps = compare_pairs(table)
    write_csv(gaps, gaps_csv)
    gap_figure(gaps, path=gaps_png)


def _ablation_runs(ctx: Context) -> list[RunTag]:
    return [t for t in ctx.plan.run_list() if t.model == "A1"]


def run_ablation(ctx: Context, _: None) -> None:
    """A1 with its DVS zeroed and swapped (rgbdvs.ablation), every A1 run, one table."""
    import pandas as pd

    from rgbdvs.ablation import ablate_dvs
    from rgbdvs.checkpoint import model_from_checkpoint

    plan, frames = ctx.plan, []
    for tag in _ablation_runs(ctx):
        model = model_from_checkpoint(train_dir(ctx, tag) / "best.pt", device=plan.device)
        result = ablate_dvs(model, ctx.dataset(tag.set, "test"), seed=tag.seed, device=plan.device,
                            limit=plan.scale.eval_samples)
        frames.append(result.changes.assign(set=tag.set, model=tag.model, run_seed=tag.seed))
    write_text(plan.out / "ablation.csv", pd.concat(frames, ignore_index=True).to_csv(index=False))


def _mkdir(path: Path) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    return path


def _label(stage: str, tag: RunTag) -> str:
    return f"train/{tag.set}/{tag.model}/seed{tag.seed}" if stage == "train" else f"{stage}/{tag}"


@dataclass(frozen=True)
class Stage:
    """One step of the pipeline. ``units(ctx)`` lists what it runs on (sets, runs, or [None] for the
    whole stage); per unit, ``key`` is hashed for the cache, ``outputs`` must exist for a cache hit,
    ``run`` makes them and ``publish`` copies them into results/ (cached or not)."""

    name: str
    needs: tuple[str, ...]
    code: tuple[str, ...]  # package sources (files or folders) the outputs depend on
    units: Callable[[Context], list]
    key: Callable[[Context, Any], dict[str, Any]]
    outputs: Callable[[Context, Any], list[Path]]
    run: Callable[[Context, Any], None]
    publish: Callable[[Context, Any], None] | None = None
    label: Callable[[Any], str] = lambda unit: ""  # the unit's part of the stamp name

    def unit_label(self, unit: Any) -> str:
        return f"{self.name}/{self.label(unit)}" if self.label(unit) else self.name


def _whole(ctx: Context) -> list[None]:
    return [None]


STAGES_LIST = (
    Stage("data", (), _DATA_CODE, _data_units, _data_key, _data_outputs, run_data, label=str),
    Stage("train", ("data",), _TRAIN_CODE, lambda ctx: ctx.plan.run_list(), _train_key, _train_outputs,
          run_train, publish_train, label=lambda t: f"{t.set}/{t.model}/seed{t.seed}"),
    Stage("evaluate", ("train",), _TRAIN_CODE + ("evaluate.py",), lambda ctx: ctx.plan.run_list(), _eval_key,
          _eval_outputs, run_evaluate, publish_evaluate, label=str),
    Stage("table1", ("evaluate",), ("runs.py", "tables.py"), _whole,
          lambda ctx, _: {"eval": {str(t): ctx.hashes[_label("evaluate", t)] for t in ctx.plan.run_list()}},
          _table1_outputs, run_table1),
    Stage("figure3", ("train",), ("runs.py", "figures.py"), lambda ctx: [None] if _figure3_runs(ctx) else [],
          lambda ctx, _: {"train": {str(t): ctx.hashes[_label("train", t)] for t in _figure3_runs(ctx)}},
          lambda ctx, _: [ctx.plan.out / "figure3.png"], run_figure3),
    Stage("figure4", ("train",), _TRAIN_CODE + ("figures.py",), _whole,
          lambda ctx, _: {"train": {k: ctx.hashes[_label("train", t)] for k, t in _figure4_runs(ctx).items()},
                          "picks": _figure4_picks(ctx)},
          lambda ctx, _: [ctx.plan.out / "figure4.png"], run_figure4),
    Stage("gaps", ("evaluate",), ("runs.py", "stats.py", "gap_figure.py"),
          lambda ctx: [None] if {"A0", "A1"} <= {t.model for t in _gap_runs(ctx)} else [],
          lambda ctx, _: {"eval": {str(t): ctx.hashes[_label("evaluate", t)] for t in _gap_runs(ctx)}},
          _gaps_outputs, run_gaps),
    Stage("ablation", ("train",), _TRAIN_CODE + ("evaluate.py", "ablation.py"),
          lambda ctx: [None] if _ablation_runs(ctx) else [],
          lambda ctx, _: {"train": {str(t): ctx.hashes[_label("train", t)] for t in _ablation_runs(ctx)},
                          "limit": ctx.plan.scale.eval_samples},
          lambda ctx, _: [ctx.plan.out / "ablation.csv"], run_ablation),
)
STAGE = {stage.name: stage for stage in STAGES_LIST}
STAGES = tuple(STAGE)


# --- stage cache ----------------------------------------------------------------------------


def code_fingerprint(stage: str) -> dict[str, str]:
    """sha256 (16 hex) of every package source file ``stage`` depends on, keyed by path."""
    return provenance.code_fingerprint(STAGE[stage].code)


@dataclass
class StageRecord:
    name: str
    hash: str
    cached: bool
    seconds: float
    produced_by: dict[str, Any]  # git state when the outputs were made
    code_changed: list[str] = field(default_factory=list)  # sources edited since (cached stages)


class StageCache:
    """Skip a stage whose outputs exist and whose stamp carries the same hash."""

    def __init__(self, stamp_dir: Path, *, force: bool | Sequence[str] = False, verbose: bool = True) -> None:
        # force: True = rerun every stage; a list of stage kinds ("train", "figure4") = those.
        self.force = set(STAGES) if force is True else set(force or ())
        self.stamp_dir, self.verbose = Path(stamp_dir), verbose
        self.records: list[StageRecord] = []

    def stamp_path(self, name: str) -> Path:
        return self.stamp_dir / (name.replace("/", "__") + ".json")

    def cached_record(self, name: str, digest: str, outputs: Sequence[Path]) -> StageRecord | None:
        """The record of a valid earlier run of ``name`` under ``digest``, or None to run it."""
        kind, stamp = name.split("/")[0], self.stamp_path(name)
        if kind in self.force or not stamp.exists() or not all(Path(p).exists() for p in outputs):
            return None
        saved = json.loads(stamp.read_text())
        if saved["hash"] != digest:
            return None
        code, old = code_fingerprint(kind), saved.get("code")
        changed = (["(not recorded)"] if old is None else
                   sorted(f for f in set(code) | set(old) if code.get(f) != old.get(f)))
        # seconds: what the stage cost when it ran, so provenance keeps the compute time.
        return StageRecord(name, digest, True, float(saved.get("seconds", 0.0)), saved.get("produced_by", {}), changed)

    def run(self, name: str, key: dict[str, Any], outputs: Sequence[Path], fn: Callable[[], Any]) -> str:
        """Run ``fn`` unless cached; return the stage's hash."""
        kind = name.split("/")[0]
        digest = _hash({"stage": kind, "key": key})
        record = self.cached_record(name, digest, outputs)
        if record is not None:
            self.records.append(record)
            note = (f"; sources changed since it ran: {', '.join(record.code_changed)} (force={kind!r} reruns it)"
                    if record.code_changed else "")
            self.say(f"{name}: cached ({digest}){note}")
            return digest
        self.say(f"{name}: running ({digest}) ...")
        start = time.perf_counter()
        fn()
        seconds = time.perf_counter() - start
        produced_by = provenance.git_state()
        write_text(self.stamp_path(name), json.dumps(
            {"name": name, "hash": digest, "key": key, "seconds": seconds, "produced_by": produced_by,
             "code": code_fingerprint(kind), "outputs": [str(p) for p in outputs]}, indent=1, default=str))
        self.records.append(StageRecord(name, digest, False, seconds, produced_by))
        self.say(f"{name}: done in {seconds:.1f} s")
        return digest

    def say(self, text: str) -> None:
        if self.verbose:
            print(f"[reproduce] {text}", flush=True)


# --- the pipeline ---------------------------------------------------------------------------


@dataclass
class ReproduceResult:
    out: Path
    runs: Path
    paths: dict[str, Any] = field(default_factory=dict)
    stages: list[StageRecord] = field(default_factory=list)
    seconds: float = 0.0


def _with_needs(stages: Sequence[str] | None) -> list[str]:
    """The requested stages and every stage they need, in pipeline order."""
    wanted = set(stages or STAGES)
    while True:
        grown = wanted | {n for s in wanted for n in STAGE[s].needs}
        if grown == wanted:
            return [s for s in STAGES if s in wanted]
        wanted = grown


def make_plan(scale: str | Scale | None, *, seeds: Sequence[int] | None, models: Sequence[str],
              sets: Sequence[str], device: str | None, out: str | Path, runs: str | Path,
              data_root: str | Path | None, progress: bool) -> Plan:
    """Resolve a scale and the overrides of ``run`` into a Plan; unknown names raise."""
    scale = scale if isinstance(scale, Scale) else get_scale(scale)
    unknown = (set(models) - set(PAPER_MODELS)) | (set(sets) - set(SETS))
    if unknown:
        raise ValueError(f"reproduce.run: unknown names {sorted(unknown)}; models {PAPER_MODELS}, sets {SETS}")
    return Plan(scale=scale, seeds=tuple(seeds) if seeds else scale.seeds,
                wnet_seeds=(tuple(seeds)[:1] if seeds else scale.wnet_seeds),
                models=tuple(m for m in PAPER_MODELS if m in models), sets=tuple(s for s in SETS if s in sets),
                device=device or ("cuda" if torch.cuda.is_available() else "cpu"),
                runs=Path(runs) / scale.name, out=Path(out) / scale.name,
                data_root=Path(data_root).resolve() if data_root else None, progress=progress)


def _result_paths(ctx: Context, wanted: Sequence[str]) -> dict[str, Any]:
    plan, paths = ctx.plan, {"data": {s: ctx.data_root(s) for s in ctx.plan.sets}}
    if "train" in wanted:
        paths.update(train={str(t): train_dir(ctx, t) for t in plan.run_list()}, logs=plan.out / "logs")
    if "evaluate" in wanted:
        paths["eval"] = plan.out / "eval"
    if "table1" in wanted:
        paths["table1"] = dict(zip(("csv", "md", "test_results"), _table1_outputs(ctx, None)))
    for name in ("figure3", "figure4"):
        if name in wanted and STAGE[name].units(ctx):
            paths[name] = plan.out / f"{name}.png"
    return paths


def _provenance_settings(plan: Plan) -> dict[str, Any]:
    return {"scale": plan.scale.to_dict(), "seeds": list(plan.seeds), "wnet_seeds": list(plan.wnet_seeds),
            "models": list(plan.models), "sets": list(plan.sets), "device": plan.device,
            "data": str(plan.data_root) if plan.data_root else "synthetic (rgbdvs.synthetic)",
            "train_configs": {str(t): plan.train_config(t.model, t.seed).to_dict() for t in plan.run_list()}}


def run(
    scale: str | Scale | None = None,
    *,
    seeds: Sequence[int] | None = None,
    models: Sequence[str] = PAPER_MODELS,
    sets: Sequence[str] = SETS,
    stages: Sequence[str] | None = None,
    device: str | None = None,
    out: str | Path = ROOT / "results",
    runs: str | Path = ROOT / "runs",
    data_root: str | Path | None = None,
    force: bool | Sequence[str] = False,
    progress: bool = True,
    verbose: bool = True,
    command: Sequence[str] | None = None,
) -> ReproduceResult:
    """Run (or reuse from the cache) the requested stages and those they need; return the paths.

    ``stages=None`` runs them all. ``seeds`` overrides the scale's A0/A1 seeds (W-Net then uses
    the first of them). ``device`` defaults to CUDA when available. ``force``: True reruns every
    stage, a list of stage names only those (e.g. ["figure4"] after changing the figure code:
    the cache keys hold configurations, not code). ``progress``: tqdm bars and per-epoch lines;
    ``verbose``: one line per stage.
    """
    start = time.perf_counter()
    unknown = (set(stages or ()) | set(() if isinstance(force, bool) else force)) - set(STAGES)
    if unknown:
        raise ValueError(f"reproduce.run: unknown stages {sorted(unknown)}; stages {STAGES}")
    plan = make_plan(scale, seeds=seeds, models=models, sets=sets, device=device, out=out, runs=runs,
                     data_root=data_root, progress=progress)
    wanted = _with_needs(stages)
    _mkdir(plan.out)
    cache, ctx = StageCache(plan.runs / "stages", force=force, verbose=verbose), Context(plan)
    cache.say(f"scale {plan.scale.name}: sets {plan.sets}, models {plan.models}, seeds {plan.seeds} "
              f"(W-Net {plan.wnet_seeds}), device {plan.device}; stages {wanted}")
    for stage in (STAGE[name] for name in wanted):
        for unit in stage.units(ctx):
            label = stage.unit_label(unit)
            ctx.hashes[label] = cache.run(label, stage.key(ctx, unit), stage.outputs(ctx, unit),
                                          lambda: stage.run(ctx, unit))  # noqa: B023 (called at once)
            if stage.publish is not None:
                stage.publish(ctx, unit)
    result = ReproduceResult(out=plan.out, runs=plan.runs, paths=_result_paths(ctx, wanted), stages=cache.records,
                             seconds=time.perf_counter() - start)
    result.paths["provenance"] = provenance.write_provenance(
        plan.out / "provenance.json", command=command if command is not None else sys.argv,
        stages=[vars(r) for r in cache.records], total_seconds=result.seconds, **_provenance_settings(plan))
    cache.say(f"finished in {result.seconds:.1f} s; results in {plan.out}")
    return result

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
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any, Callable, Sequence

import pandas as pd
import torch

import rgbdvs
from rgbdvs.scales import Scale, get_scale
from rgbdvs.train import TrainConfig

STAGES = ("data", "train", "evaluate", "table1", "figure3", "figure4")
NEEDS = {"data": (), "train": ("data",), "evaluate": ("train",), "table1": ("evaluate",),
         "figure3": ("train",), "figure4": ("train",)}
MODELS = ("A0", "A1", "W-Net")
SETS = ("A", "B")
PACKAGES = ("torch", "numpy", "pandas", "matplotlib", "PyYAML", "tqdm", "opencv-python-headless")
# Figure 4 of the paper: a night sample of test set B and a cloudy-day sample of test set A.
FIGURE4_SAMPLES = (("B", {"time_of_day": "night"}, "test B, night"),
                   ("A", {"weather": "cloudy", "time_of_day": ("morning", "noon")}, "test A, cloudy day"))
ROOT = Path(__file__).resolve().parents[1]
PACKAGE = Path(__file__).resolve().parent
# The package sources each stage's outputs depend on. Not part of the cache key (editing a
# model would otherwise force hours of retraining): a cached stage whose sources changed since
# it ran is reported, and `force` reruns it.
_DATA_CODE = ("constants.py", "encoding.py", "events.py", "data.py", "synthetic")
_TRAIN_CODE = _DATA_CODE + ("models", "losses.py", "metrics.py", "train.py")
STAGE_CODE = {"data": _DATA_CODE, "train": _TRAIN_CODE, "evaluate": _TRAIN_CODE + ("evaluate.py",),
              "table1": ("tables.py",), "figure3": ("figures.py",), "figure4": _TRAIN_CODE + ("figures.py",)}


def _hash(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]


def git_state() -> dict[str, Any]:
    """Commit and dirty flag of the checkout the package runs from (None outside git)."""
    def git(*args: str) -> str | None:
        try:
            return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=True,
                                  timeout=20).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return None

    commit = git("rev-parse", "HEAD")
    status = git("status", "--porcelain", "--untracked-files=no")
    return {"commit": commit, "dirty": bool(status) if status is not None else None}


def environment() -> dict[str, Any]:
    from rgbdvs.evaluate import cpu_description

    versions = {"python": platform.python_version(), "rgbdvs": rgbdvs.__version__}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {
        "packages": versions, "platform": platform.platform(), "cpu": cpu_description(),
        "logical_cpus": os.cpu_count(), "torch_threads": torch.get_num_threads(),
        "gpu": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
    }


# --- stage cache ----------------------------------------------------------------------------


def code_fingerprint(stage: str) -> dict[str, str]:
    """sha256 (16 hex) of every package source file ``stage`` depends on, keyed by path."""
    out = {}
    for entry in STAGE_CODE[stage]:
        path = PACKAGE / entry
        for f in sorted(path.rglob("*.py")) if path.is_dir() else [path]:
            if f.exists():
                out[str(f.relative_to(PACKAGE))] = hashlib.sha256(f.read_bytes()).hexdigest()[:16]
    return out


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

    def _stamp(self, name: str) -> Path:
        return self.stamp_dir / (name.replace("/", "__") + ".json")

    def run(self, name: str, key: dict[str, Any], outputs: Sequence[Path], fn: Callable[[], Any]) -> str:
        """Run ``fn`` unless cached; return the stage's hash."""
        kind = name.split("/")[0]
        digest = _hash({"stage": kind, "key": key})
        stamp = self._stamp(name)
        code = code_fingerprint(kind)
        if kind not in self.force and stamp.exists() and all(Path(p).exists() for p in outputs):
            saved = json.loads(stamp.read_text())
            if saved["hash"] == digest:
                old = saved.get("code")
                changed = (["(not recorded)"] if old is None else
                           sorted(f for f in set(code) | set(old) if code.get(f) != old.get(f)))
                # seconds: what the stage cost when it ran, so provenance keeps the compute time.
                self.records.append(StageRecord(name, digest, True, float(saved.get("seconds", 0.0)),
                                                saved.get("produced_by", {}), changed))
                note = f"; sources changed since it ran: {', '.join(changed)} (force={kind!r} reruns it)" if changed else ""
                self.say(f"{name}: cached ({digest}){note}")
                return digest
        self.say(f"{name}: running ({digest}) ...")
        start = time.perf_counter()
        fn()
        seconds = time.perf_counter() - start
        produced_by = git_state()
        stamp.parent.mkdir(parents=True, exist_ok=True)
        stamp.write_text(json.dumps({"name": name, "hash": digest, "key": key, "seconds": seconds,
                                     "produced_by": produced_by, "code": code,
                                     "outputs": [str(p) for p in outputs]},
                                    indent=1, default=str))
        self.records.append(StageRecord(name, digest, False, seconds, produced_by))
        self.say(f"{name}: done in {seconds:.1f} s")
        return digest

    def say(self, text: str) -> None:
        if self.verbose:
            print(f"[reproduce] {text}", flush=True)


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
    precision: str = "fp32"  # rgbdvs.precision; in every TrainConfig, hence in the stage-cache keys

    def train_config(self, model: str, seed: int) -> TrainConfig:
        s = self.scale
        common = dict(seed=seed, device=self.device, num_workers=s.workers, precision=self.precision)
        if model == "W-Net":
            return TrainConfig.for_wnet(model_options={"width": s.wnet_width}, batch_size=s.wnet_batch_size,
                                        max_epochs=s.wnet_max_epochs, **common)
        return TrainConfig(model=model, batch_size=s.batch_size, max_epochs=s.max_epochs, **common)

    def runs_of(self, model: str) -> tuple[int, ...]:
        return self.wnet_seeds if model == "W-Net" else self.seeds

    def run_list(self) -> list[tuple[str, str, int]]:
        return [(st, m, seed) for st in self.sets for m in self.models for seed in self.runs_of(m)]


def _train_key(config: TrainConfig) -> dict[str, Any]:
    # Settings that do not change the result stay out of the hash.
    return {k: v for k, v in config.to_dict().items() if k not in ("progress", "num_workers")}


def _tag(set_name: str, model: str, seed: int) -> str:
    return f"{set_name}_{model}_seed{seed}"


@dataclass
class ReproduceResult:
    out: Path
    runs: Path
    paths: dict[str, Any] = field(default_factory=dict)
    stages: list[StageRecord] = field(default_factory=list)
    seconds: float = 0.0


class _Data:
    """The authors'-layout datasets of one scale, opened once, on demand."""

    def __init__(self, plan: Plan) -> None:
        self.plan = plan
        self._open: dict[tuple[str, str], Any] = {}

    def root(self, set_name: str) -> Path:
        # The authors' release holds both sets in one root (Tr1/Va2/Te2 = A, Tr2/Va1/Te1 = B).
        return self.plan.data_root or self.plan.runs / "data" / set_name

    def get(self, set_name: str, split: str):
        from rgbdvs.data import AuthorsLayoutDataset

        if (set_name, split) not in self._open:
            self._open[(set_name, split)] = AuthorsLayoutDataset(self.root(set_name), (set_name, split))
        return self._open[(set_name, split)]


def run(
    scale: str | Scale | None = None,
    *,
    seeds: Sequence[int] | None = None,
    models: Sequence[str] = MODELS,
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
    precision: str = "fp32",
) -> ReproduceResult:
    """Run (or reuse from the cache) the requested stages and those they need; return the paths.

    ``stages=None`` runs them all. ``seeds`` overrides the scale's A0/A1 seeds (W-Net then uses
    the first of them). ``device`` defaults to CUDA when available. ``force``: True reruns every
    stage, a list of stage names only those (e.g. ["figure4"] after changing the figure code:
    the cache keys hold configurations, not code). ``progress``: tqdm bars and per-epoch lines;
    ``verbose``: one line per stage.
    """
    start = time.perf_counter()
    scale = scale if isinstance(scale, Scale) else get_scale(scale)
    forced = () if isinstance(force, bool) else tuple(force)
    unknown = ((set(models) - set(MODELS)) | (set(sets) - set(SETS))
               | (set(stages or ()) - set(STAGES)) | (set(forced) - set(STAGES)))
    if unknown:
        raise ValueError(f"reproduce.run: unknown names {sorted(unknown)}; models {MODELS}, sets {SETS}, stages {STAGES}")
    wanted = set(stages or STAGES)
    while True:  # add what the wanted stages need
        grown = wanted | {n for s in wanted for n in NEEDS[s]}
        if grown == wanted:
            break
        wanted = grown
    plan = Plan(scale=scale, seeds=tuple(seeds) if seeds else scale.seeds,
                wnet_seeds=(tuple(seeds)[:1] if seeds else scale.wnet_seeds),
                models=tuple(m for m in MODELS if m in models), sets=tuple(s for s in SETS if s in sets),
                device=device or ("cuda" if torch.cuda.is_available() else "cpu"),
                runs=Path(runs) / scale.name, out=Path(out) / scale.name,
                data_root=Path(data_root).resolve() if data_root else None, precision=precision)
    plan.out.mkdir(parents=True, exist_ok=True)
    cache = StageCache(plan.runs / "stages", force=force, verbose=verbose)
    data = _Data(plan)
    result = ReproduceResult(out=plan.out, runs=plan.runs)
    say = cache.say
    say(f"scale {scale.name}: sets {plan.sets}, models {plan.models}, seeds {plan.seeds} "
        f"(W-Net {plan.wnet_seeds}), device {plan.device}; stages {[s for s in STAGES if s in wanted]}")

    # data ---------------------------------------------------------------------------------
    data_hash = {}
    for set_name in plan.sets:
        root = data.root(set_name)
        key = {"set": set_name, "sizes": scale.sizes, "seed": scale.data_seed, "image_size": scale.image_size}

        if plan.data_root:  # use the given set as it is: open every split once to check it
            key = {"set": set_name, "data_root": str(plan.data_root)}

            def make(set_name=set_name):
                for split in ("train", "val", "test"):
                    data.get(set_name, split)

            data_hash[set_name] = cache.run(f"data/{set_name}", key, [plan.data_root], make)
            continue

        def make(root=root, set_name=set_name):
            from rgbdvs.data import write_dataset

            marker = root / "reproduce_key.json"
            if root.exists() and (not marker.is_file() or json.loads(marker.read_text()) != key):
                shutil.rmtree(root)  # a set of another configuration
            root.mkdir(parents=True, exist_ok=True)
            marker.write_text(json.dumps(key, sort_keys=True))
            # write_dataset skips samples already on disk, so an interrupted set resumes.
            write_dataset(root, set_name, sizes=dict(scale.sizes), seed=scale.data_seed,
                          image_size=scale.image_size, workers=scale.data_workers, progress=progress)

        # The stamp is written only after write_dataset returns, so a half-written set reruns.
        data_hash[set_name] = cache.run(f"data/{set_name}", key, [root], make)
    result.paths["data"] = {s: data.root(s) for s in plan.sets}

    # train --------------------------------------------------------------------------------
    train_hash, train_dirs = {}, {}
    if "train" in wanted:
        from rgbdvs.train import train

        for set_name, model, seed in plan.run_list():
            config = plan.train_config(model, seed)
            key = {"train": _train_key(config), "data": data_hash[set_name]}
            run_dir = plan.runs / "train" / set_name / model / f"seed{seed}-{_hash(key)[:8]}"
            config.progress = progress
            tag = _tag(set_name, model, seed)
            train_dirs[tag] = run_dir

            def fit(config=config, set_name=set_name, run_dir=run_dir):
                train(config, data.get(set_name, "train"), data.get(set_name, "val"), run_dir)

            train_hash[tag] = cache.run(f"train/{set_name}/{model}/seed{seed}", key,
                                        [run_dir / "best.pt", run_dir / "log.csv"], fit)
            logs = plan.out / "logs"
            logs.mkdir(exist_ok=True)
            shutil.copyfile(run_dir / "log.csv", logs / f"{tag}.csv")
        result.paths["train"] = train_dirs
        result.paths["logs"] = plan.out / "logs"

    # evaluate -----------------------------------------------------------------------------
    eval_hash = {}
    if "evaluate" in wanted:
        for set_name, model, seed in plan.run_list():
            tag = _tag(set_name, model, seed)
            key = {"train": train_hash[tag], "data": data_hash[set_name], "limit": scale.eval_samples,
                   "fps": [scale.fps_warmup, scale.fps_repeats], "device": plan.device, "precision": plan.precision}
            eval_dir = plan.runs / "eval" / tag

            def score(tag=tag, set_name=set_name, eval_dir=eval_dir):
                _evaluate_run(train_dirs[tag] / "best.pt", data.get(set_name, "test"), eval_dir, plan=plan,
                              progress=progress)

            eval_hash[tag] = cache.run(f"evaluate/{tag}", key, [eval_dir / "summary.csv", eval_dir / "fps.json"], score)
            dest = plan.out / "eval"
            dest.mkdir(exist_ok=True)
            for f in eval_dir.iterdir():
                shutil.copyfile(f, dest / f"{tag}_{f.name}")
        result.paths["eval"] = plan.out / "eval"

    # table 1 ------------------------------------------------------------------------------
    if "table1" in wanted:
        table_paths = {"csv": plan.out / "table1.csv", "md": plan.out / "table1.md",
                       "test_results": plan.out / "test_results.csv"}

        def tabulate():
            from rgbdvs.tables import write_table1

            results = collect_test_results(plan.out / "eval", plan.run_list())
            results.to_csv(table_paths["test_results"], index=False)
            write_table1(results, plan.out)

        cache.run("table1", {"eval": eval_hash}, list(table_paths.values()), tabulate)
        result.paths["table1"] = table_paths

    # figure 3 -----------------------------------------------------------------------------
    fig3_runs = [r for r in plan.run_list() if r[1] in ("A0", "A1")]
    if "figure3" in wanted and fig3_runs:
        path = plan.out / "figure3.png"

        def draw3():
            from rgbdvs.figures import figure3

            logs: dict[tuple[str, str], list] = {}
            for set_name, model, seed in fig3_runs:
                logs.setdefault((set_name, model), []).append(plan.out / "logs" / f"{_tag(set_name, model, seed)}.csv")
            figure3(logs, path=path)

        cache.run("figure3", {"train": {_tag(*r): train_hash[_tag(*r)] for r in fig3_runs}}, [path], draw3)
        result.paths["figure3"] = path

    # figure 4 -----------------------------------------------------------------------------
    if "figure4" in wanted:
        path = plan.out / "figure4.png"
        picks = [(s, c, t) for s, c, t in FIGURE4_SAMPLES if s in plan.sets]
        first = {(s, m): _tag(s, m, plan.runs_of(m)[0]) for s in plan.sets for m in plan.models}

        def draw4():
            from rgbdvs.figures import figure4, pick_sample
            from rgbdvs.train import load_checkpoint_model

            samples, chosen = [], {}
            for set_name, conditions, title in picks:
                test = data.get(set_name, "test")
                i = pick_sample(test, describe=title, **conditions)
                samples.append((title, test[i]))
                chosen[title] = {"set": set_name, "index": i, "meta": test[i].get("meta")}
            # Each sample is predicted by the models trained on its own set, as in the paper.
            models = {m: [load_checkpoint_model(train_dirs[first[(s, m)]] / "best.pt", device=plan.device)
                          for s, _, _ in picks] for m in plan.models}
            figure4(models, samples, device=plan.device, path=path)
            (plan.out / "figure4_samples.json").write_text(json.dumps(chosen, indent=1, default=str))

        key = {"train": {f"{s}/{m}": train_hash[tag] for (s, m), tag in first.items()}, "picks": picks}
        cache.run("figure4", key, [path], draw4)
        result.paths["figure4"] = path

    result.stages = cache.records
    result.seconds = time.perf_counter() - start
    result.paths["provenance"] = write_provenance(plan, cache.records, seconds=result.seconds,
                                                  command=command if command is not None else sys.argv)
    say(f"finished in {result.seconds:.1f} s; results in {plan.out}")
    return result


def _evaluate_run(checkpoint: Path, test_set, eval_dir: Path, *, plan: Plan, progress: bool) -> None:
    from rgbdvs.evaluate import evaluate, measure_fps
    from rgbdvs.train import load_checkpoint_model

    model = load_checkpoint_model(checkpoint, device=plan.device)
    evaluation = evaluate(model, test_set, device=plan.device, limit=plan.scale.eval_samples, progress=progress,
                          precision=plan.precision)
    fps = measure_fps(model, test_set[0], device=plan.device, warmup=plan.scale.fps_warmup,
                      repeats=plan.scale.fps_repeats, precision=plan.precision)
    eval_dir.mkdir(parents=True, exist_ok=True)
    evaluation.save(eval_dir)
    best = torch.load(checkpoint, map_location="cpu", weights_only=False)
    (eval_dir / "fps.json").write_text(json.dumps({**fps.to_dict(), "best_epoch": best["epoch"],
                                                   "best_val_tm": best["val_tm"]}, indent=1))


def collect_test_results(eval_dir: Path, runs: Sequence[tuple[str, str, int]]) -> pd.DataFrame:
    """One row per (dataset, model, seed): test means, per-sample variances, FPS, best epoch."""
    rows = []
    for set_name, model, seed in runs:
        tag = _tag(set_name, model, seed)
        summary = pd.read_csv(eval_dir / f"{tag}_summary.csv").iloc[0].to_dict()
        fps = json.loads((eval_dir / f"{tag}_fps.json").read_text())
        rows.append({"dataset": f"test_{set_name}", "model": model, "seed": seed, **summary,
                     "fps": fps["fps"], "fps_device": fps["device"], "best_epoch": fps["best_epoch"],
                     "best_val_tm": fps["best_val_tm"]})
    return pd.DataFrame(rows)


def write_provenance(plan: Plan, records: list[StageRecord], *, seconds: float, command: Sequence[str]) -> Path:
    path = plan.out / "provenance.json"
    provenance = {
        "command": list(command),
        "scale": plan.scale.to_dict(),
        "seeds": list(plan.seeds), "wnet_seeds": list(plan.wnet_seeds),
        "models": list(plan.models), "sets": list(plan.sets), "device": plan.device, "precision": plan.precision,
        "data": str(plan.data_root) if plan.data_root else "synthetic (rgbdvs.synthetic)",
        "train_configs": {_tag(*r): plan.train_config(r[1], r[2]).to_dict() for r in plan.run_list()},
        "git": git_state(),
        "environment": environment(),
        "stages": [vars(r) for r in records],
        "total_seconds": seconds,  # this invocation's wall time
        "stage_seconds": sum(r.seconds for r in records),  # every stage's own run, cached ones included
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    path.write_text(json.dumps(provenance, indent=1, default=str))
    return path


# --- reading results back -------------------------------------------------------------------


@dataclass
class Results:
    """What a reproduction left in ``results/<scale>/``: read-only, no training."""

    scale: str
    path: Path
    table1: pd.DataFrame | None
    test_results: pd.DataFrame | None
    logs: dict[tuple[str, str, int], pd.DataFrame]
    eval: dict[str, pd.DataFrame]  # file stem (e.g. "A_A1_seed0_per_sample") → table
    provenance: dict[str, Any] | None


def load_results(scale: str | None = None, *, out: str | Path = ROOT / "results") -> Results:
    """Load ``results/<scale>/`` as written by ``run``; raise if nothing is there yet."""
    name = get_scale(scale).name
    path = Path(out) / name
    if not path.exists():
        raise FileNotFoundError(f"no results for scale {name!r} in {path}; run `python -m rgbdvs reproduce --scale {name}`")

    def csv(p: Path) -> pd.DataFrame | None:
        return pd.read_csv(p) if p.exists() else None

    logs = {}
    for p in sorted((path / "logs").glob("*.csv")):
        set_name, model, seed = p.stem.split("_")
        logs[(set_name, model, int(seed.removeprefix("seed")))] = pd.read_csv(p)
    evals = {p.stem: pd.read_csv(p) for p in sorted((path / "eval").glob("*.csv"))}
    prov = path / "provenance.json"
    return Results(scale=name, path=path, table1=csv(path / "table1.csv"), test_results=csv(path / "test_results.csv"),
                   logs=logs, eval=evals, provenance=json.loads(prov.read_text()) if prov.exists() else None)

"""The whole experiment of the paper, end to end, at a named scale (``rgbdvs.scales``).

Stages, in order: ``data`` (synthetic sets A and B in the authors' layout), ``train`` (A0 and
A1 per seed, W-Net), ``evaluate`` (test metrics at batch size 1, FPS), ``table1``, ``figure3``,
``figure4``, then the analyses beyond Table 1: ``gaps``, ``claims``, ``ablation``, ``sweep``,
``sweep_ablation`` (A1's DVS ablation on the sweep set), ``sweep_arms`` (the class-mean arms'
A1 − A0 gap on it), ``sweep_class_ablation`` (the class-mean A1 arm's DVS ablation, per
class) and ``dark_pair`` (a scale trained on darker nights: its A0/A1 pair against its
``Scale.baseline``'s, scene by scene on the shared sweep set). Checkpoints and data go under
``runs/<scale>/`` (not committed), everything the report cites under ``results/<scale>/``.

Stage cache: every stage's unit is keyed by a hash of its configuration and of the *content* of
what the stages it reads wrote. Its stamp (``runs/<scale>/stages/``) records the size and blake2b
of every output (a folder: of a listing of its files); a unit is "cached" only when its stamp has
the same hash and every output still matches. The stamp is removed before a unit reruns and
written (atomically) after its outputs, so a failed or killed run is redone, never trusted; an
empty or corrupt stamp counts as "not cached". With ``--data ROOT`` the data key is
``validate.fingerprint_dataset`` of ROOT (its content), and ROOT is validated before any training.
The hash covers configurations, not source code: after changing the code a stage depends on,
pass ``force=[stage, ...]`` (``--force train,evaluate``): a forced stage reruns from scratch (a
fresh training, a regenerated set) and every stage that needs it reruns too; a cached stage whose
package sources changed since it ran is flagged in the progress line and in provenance.json.
Training runs live in a folder named by their hash, so an interrupted run resumes from its last
epoch; a deleted best.pt is rebuilt from the best weights kept in last.pt. A run restricted to
some models or sets (``--only``, ``--sets``) rewrites Table 1 and the figures with just those.
One run at a time per runs folder (``rgbdvs.locking.RunsLock``; ``wait=True`` waits).
Inside the stages that score every run anew (``ablation`` and the sweeps), each run's scores are
also kept under ``runs/<scale>/per_run/`` (``_per_run``: keyed by its weights, the data, the
stage's sources and the machine), so a stage rerun because one run joined scores only that one.
A sweep stage also takes a run's committed per-sample scores as they are where the stage's
committed record vouches for them under the same weights, sweep set, precision and sources
(``_committed_scores``), so a fresh clone to which one run is added scores only that run.

Committed runs: after its evaluation, each finished run is also stored small under
``results/<scale>/runs/<tag>/`` (log, evaluation files, ``best.compact.pt``: float16 weights, and a
manifest of sha256s written last). Where no run of that tag exists under runs/ (a fresh clone),
a committed run whose files match its manifest and whose configuration matches is taken as done
for train and evaluate ("committed"); its compact checkpoint's sha256 goes into provenance.json.
A stage that reads only runs (Table 1, figures, gaps, claims, ablation, the sweeps) also leaves a
record under ``results/<scale>/stages/`` (its key over the committed runs' manifests, its outputs' sha256), taken
as "committed" on a fresh clone; a set that only committed stages read is then not generated.
``committed_only`` (``--committed-only``) restricts the plan to the runs committed so far.
An unfinished run saved by ``rgbdvs.partial`` (``results/<scale>/partial/<tag>/``) is resumed from
there by ``run_train`` where runs/ has no ``last.pt`` of it; ``commit_run`` deletes that state.

Layout: the pipeline is ``STAGES_LIST``, one ``Stage`` record per stage (its name, the stages it
needs, its source modules, and per unit its key, outputs, run and publish functions), and
``run`` loops over it. Adding a stage is one record and its module-level functions. Provenance
lives in ``rgbdvs.provenance``, run tags and reading results back in ``rgbdvs.runs``.
"""

from __future__ import annotations

import copy
import hashlib
import io
import json
import pickle
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence, TypeVar

import pandas as pd
import torch

from rgbdvs import committed, partial, provenance
from rgbdvs.device import check_device
from rgbdvs.analysis import aggregate
from rgbdvs.analysis.aggregate import CLAIMS_BOOT, CLAIMS_SEED, FIGURE3_MODELS, FIGURE4_SAMPLES, GAP_PAIRS
from rgbdvs.committed import COMPACT_NAME, EVAL_TABLES, MANIFEST, CommittedRunError
from rgbdvs.constants import ARMS, CLASSMEAN_ARM, CLASSMEAN_ARMS, PAPER_MODELS
from rgbdvs.fileio import atomic_write, copy_file, write_text
from rgbdvs.precision import PRECISIONS
from rgbdvs.locking import RunsLock
from rgbdvs.runs import ROOT, RunTag, collect_test_results, group_logs
from rgbdvs.scales import Scale, get_scale
from rgbdvs.splits import SETS
from rgbdvs.train import TrainConfig

# The package sources each stage's outputs depend on (STAGE.code). Not part of the cache key
# (editing a model would otherwise force hours of retraining): a cached stage whose sources
# changed since it ran is reported, and `force` reruns it.
_DATA_CODE = ("constants.py", "splits.py", "encoding.py", "events.py", "data.py", "synthetic")
_TRAIN_CODE = _DATA_CODE + ("models", "losses.py", "metrics.py", "batching.py", "checkpoint.py", "rng.py", "train.py")


_hash = committed.key_hash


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
    precision: str = "fp32"  # rgbdvs.precision; in every TrainConfig, hence in the stage-cache keys
    classmean_seeds: tuple[int, ...] | dict[str, tuple[int, ...]] = ()  # scale.classmean_seeds
    only: frozenset[str] | None = None  # --committed-only: the run tags kept (those committed)

    def precision_of(self, model: str) -> str:
        """The precision ``model`` trains and is tested in: the plan's, or the scale's (``Scale.precision``,
        ``Scale.wnet_precision``)."""
        return self.scale.precision_of(model, self.precision)

    def train_config(self, model: str, seed: int) -> TrainConfig:
        return self.scale.train_config(model, seed, precision=self.precision, device=self.device)

    def runs_of(self, set_name: str, model: str) -> tuple[int, ...]:
        if model in CLASSMEAN_ARMS:
            if isinstance(self.classmean_seeds, dict):
                return tuple(self.classmean_seeds.get(f"{set_name}/{model}", ()))
            return self.classmean_seeds
        return self.wnet_seeds if model == "W-Net" else self.seeds

    def run_list(self) -> list[RunTag]:
        tags = [RunTag(st, m, seed) for st in self.sets for m in self.models for seed in self.runs_of(st, m)]
        return [t for t in tags if self.only is None or str(t) in self.only]


class Context:
    """What the stages share in one invocation: the plan, the opened datasets, the stage hashes."""

    def __init__(self, plan: Plan) -> None:
        self.plan = plan
        self.hashes: dict[str, str] = {}  # unit label ("train/A/A1/seed0") → its content hash
        self.committed: dict[RunTag, dict[str, Any]] = {}  # runs taken from results/<scale>/runs/ (manifests)
        self.fingerprints: dict[str, str] = {}  # set → fingerprint_dataset of --data ROOT
        self.manifests: dict[RunTag, dict[str, Any] | None] = {}  # read_committed, read once per tag
        self.not_committed: dict[RunTag, str] = {}  # why a committed run folder is not taken as done
        self.wanted: list[str] = []  # the stages of this invocation
        self.unneeded_data: set[str] = set()  # sets whose every reader is committed: not generated
        self.rerun: set[str] = set()  # the stage kinds this invocation reruns (--force and their dependents)
        self.force: set[str] = set()  # the stage kinds named by --force: they keep no per-run scores (_per_run)
        self.superseded: dict[str, dict[str, Any] | None] = {}  # unit label → its committed record, read before a rerun removed it
        self.say: Callable[[str], None] = print
        self._open: dict[tuple[str, str], Any] = {}

    def data_root(self, set_name: str) -> Path:
        # The authors' release holds both sets in one root (Tr1/Va2/Te2 = A, Tr2/Va1/Te1 = B).
        return self.plan.data_root or self.plan.runs / "data" / set_name

    def dataset(self, set_name: str, split: str):
        """The authors'-layout dataset of one split, opened once, on demand."""
        from rgbdvs.data import AuthorsLayoutDataset

        if set_name in self.unneeded_data:
            raise RuntimeError(f"set {set_name} was not generated (every stage reading it was committed); "
                               "rerun with --force data")
        if (set_name, split) not in self._open:
            self._open[(set_name, split)] = AuthorsLayoutDataset(self.data_root(set_name), (set_name, split))
        return self._open[(set_name, split)]


# --- the stages: one unit at a time (a set, a run, or the whole stage) ----------------------


def _data_units(ctx: Context) -> list[str]:
    return list(ctx.plan.sets)


def _data_key(ctx: Context, set_name: str) -> dict[str, Any]:
    fingerprint = dataset_fingerprint(ctx, set_name) if ctx.plan.data_root else None  # by content
    return committed.data_key(ctx.plan.scale, set_name, fingerprint)


def dataset_fingerprint(ctx: Context, set_name: str) -> str:
    """``validate.fingerprint_dataset`` of one set of ``--data ROOT`` (its digests cached under runs/)."""
    from rgbdvs.validate import fingerprint_dataset

    if set_name not in ctx.fingerprints:
        ctx.fingerprints[set_name] = fingerprint_dataset(ctx.plan.data_root, sets=(set_name,),
                                                         cache_dir=ctx.plan.runs / "fingerprints")
    return ctx.fingerprints[set_name]


def _data_outputs(ctx: Context, set_name: str) -> list[Path]:
    return [] if ctx.plan.data_root else [ctx.data_root(set_name)]  # --data ROOT is the user's, keyed by content


def _remove_set(root: Path) -> None:
    """A generated set and the journal write_dataset keeps beside it."""
    from rgbdvs.data import journal_path

    shutil.rmtree(root, ignore_errors=True)
    journal_path(root).unlink(missing_ok=True)


def fresh_data(ctx: Context, set_name: str) -> None:
    """--force data: regenerate every sample (write_dataset skips verified samples on disk); never touches --data ROOT."""
    if not ctx.plan.data_root and ctx.data_root(set_name).exists():
        _remove_set(ctx.data_root(set_name))


def run_data(ctx: Context, set_name: str) -> None:
    """Generate the synthetic set in the authors' layout, or open a given one once to check it."""
    if ctx.plan.data_root:
        for split in ("train", "val", "test"):
            ctx.dataset(set_name, split)
        return
    if ctx.plan.only is not None:
        readers = ", ".join(_uncommitted_readers(ctx, _data_readers(ctx, set_name)))
        raise PlanError(f"--committed-only generates no data, but set {set_name} would be read by {readers}, "
                        f"not committed for this plan; leave those stages out (--stages) or run without "
                        f"--committed-only")
    # write_set keeps only the stored samples whose files match their journal and generates the
    # rest (an interrupted set resumes, a damaged sample is rewritten); the stamp is written after
    # it returns, so it vouches only for files checked or written now.
    ctx.plan.scale.write_set(set_name, ctx.data_root(set_name), progress=ctx.plan.progress)


def _train_key(ctx: Context, tag: RunTag) -> dict[str, Any]:
    config = ctx.plan.train_config(tag.model, tag.seed).to_dict()
    # Settings that do not change the result stay out of the hash.
    settings = {k: v for k, v in config.items() if k not in ("progress", "num_workers")}
    return {"train": settings, "data": ctx.hashes[f"data/{tag.set}"]}


def train_dir(ctx: Context, tag: RunTag) -> Path:
    """A run's folder, named by its hash: an interrupted run with the same settings resumes there."""
    return ctx.plan.runs / "train" / tag.set / tag.model / f"seed{tag.seed}-{_hash(_train_key(ctx, tag))[:8]}"


def resume_context(scale: str | Scale, tag: RunTag, *, precision: str = "fp32", device: str | None = None,
                   runs: str | Path = ROOT / "runs", out: str | Path = ROOT / "results") -> Context | None:
    """A Context of ``tag`` alone whose data hash is that of the set's stamp, as ``run`` would have
    it while the set's outputs match the stamp; None where the set has no stamp of this scale's
    configuration. Reads no data (for the queue's time estimate)."""
    plan = make_plan(scale, seeds=(tag.seed,), models=(tag.model,), sets=(tag.set,), device=device, out=out,
                     runs=runs, data_root=None, progress=False, precision=precision)
    ctx, label = Context(plan), f"data/{tag.set}"
    stamp = StageCache(plan.runs / "stages", verbose=False)._read_stamp(label)
    if stamp is None or stamp["hash"] != stage_digest("data", _data_key(ctx, tag.set)):
        return None
    ctx.hashes[label] = stamp["content"]
    return ctx


def resume_dir(scale: str | Scale, tag: RunTag, *, precision: str = "fp32", device: str | None = None,
               runs: str | Path = ROOT / "runs", out: str | Path = ROOT / "results") -> Path | None:
    """The folder under ``runs`` in which ``run(scale, precision=...)`` would resume ``tag``, when it
    exists (``resume_context``'s ``train_dir``); None where the set has no stamp or the run no folder."""
    ctx = resume_context(scale, tag, precision=precision, device=device, runs=runs, out=out)
    folder = None if ctx is None else train_dir(ctx, tag)
    return folder if folder is not None and folder.is_dir() else None


def _train_outputs(ctx: Context, tag: RunTag) -> list[Path]:
    return [train_dir(ctx, tag) / "best.pt", train_dir(ctx, tag) / "log.csv"]


def fresh_train(ctx: Context, tag: RunTag) -> None:
    """--force train: a fresh run, not a resumption of the finished one; its committed form is stale too."""
    folder = train_dir(ctx, tag)
    for path in (folder / "last.pt", folder / "best.pt", folder / "log.csv", committed_dir(ctx, tag) / MANIFEST):
        path.unlink(missing_ok=True)
    partial.discard(partial.saved_dir(ctx.plan.out, tag))  # nor of a state an earlier machine saved


def run_train(ctx: Context, tag: RunTag) -> None:
    from rgbdvs.train import train

    config = ctx.plan.train_config(tag.model, tag.seed)
    config.progress = ctx.plan.progress
    # an unfinished run an earlier machine saved (rgbdvs.partial)
    partial.adopt(partial.saved_dir(ctx.plan.out, tag), train_dir(ctx, tag), _committed_key(ctx, tag),
                  say=lambda line: ctx.say(f"{_label('train', tag)}: {line}"))
    train(config, ctx.dataset(tag.set, "train"), ctx.dataset(tag.set, "val"), train_dir(ctx, tag))


def publish_train(ctx: Context, tag: RunTag) -> None:
    source = committed_dir(ctx, tag) if tag in ctx.committed else train_dir(ctx, tag)
    copy_file(source / "log.csv", ctx.plan.out / "logs" / f"{tag}.csv")


def best_checkpoint(ctx: Context, tag: RunTag, *, own: bool = False) -> dict[str, Any]:
    """A run's best checkpoint as the stages after its evaluation read it: its committed float16 form
    wherever it has one, even where runs/ still holds the full best.pt, so that this machine and a
    fresh clone (which has only the float16 form) score the same weights. ``own``: the run's own
    evaluation, which reads the full best.pt where the run trained here (its committed files came
    from those weights)."""
    from rgbdvs.checkpoint import load_checkpoint, load_compact

    full = train_dir(ctx, tag) / "best.pt"
    if tag in ctx.committed or (not (own and full.is_file()) and read_committed(ctx, tag) is not None):
        return load_compact(committed_dir(ctx, tag) / COMPACT_NAME, map_location=ctx.plan.device)
    return load_checkpoint(full, map_location=ctx.plan.device)


def _eval_key(ctx: Context, tag: RunTag) -> dict[str, Any]:
    s = ctx.plan.scale
    return {"train": ctx.hashes[_label("train", tag)], "data": ctx.hashes[f"data/{tag.set}"],
            "limit": s.eval_samples, "fps": [s.fps_warmup, s.fps_repeats], "device": ctx.plan.device,
            **({"precision": precision} if (precision := ctx.plan.precision_of(tag.model)) != "fp32" else {})}  # fp32 keys as before


def _eval_outputs(ctx: Context, tag: RunTag) -> list[Path]:
    folder = ctx.plan.runs / "eval" / str(tag)
    return [folder / f"{name}.csv" for name in EVAL_TABLES] + [folder / "fps.json"]


def run_evaluate(ctx: Context, tag: RunTag) -> None:
    """Test metrics at batch size 1 and FPS of a run's best checkpoint."""
    from rgbdvs.checkpoint import model_from_checkpoint
    from rgbdvs.evaluate import evaluate, measure_fps

    plan, test_set = ctx.plan, ctx.dataset(tag.set, "test")
    best = best_checkpoint(ctx, tag, own=True)
    model = model_from_checkpoint(best, device=plan.device)
    precision = plan.precision_of(tag.model)
    evaluation = evaluate(model, test_set, device=plan.device, limit=plan.scale.eval_samples, progress=plan.progress,
                          precision=precision)
    fps = measure_fps(model, test_set[0], device=plan.device, warmup=plan.scale.fps_warmup,
                      repeats=plan.scale.fps_repeats, precision=precision)
    folder = _eval_outputs(ctx, tag)[0].parent
    evaluation.save(folder)
    write_text(folder / "fps.json", json.dumps({**fps.to_dict(), "best_epoch": best["epoch"],
                                                "best_val_tm": best["val_tm"]}, indent=1))


def publish_evaluate(ctx: Context, tag: RunTag) -> None:
    """Copy the evaluation into results/<scale>/eval/, and commit the finished run (``commit_run``)."""
    committed = tag in ctx.committed
    source = committed_dir(ctx, tag) / "eval" if committed else _eval_outputs(ctx, tag)[0].parent
    for f in _eval_outputs(ctx, tag):
        copy_file(source / f.name, ctx.plan.out / "eval" / f"{tag}_{f.name}")
    if not committed:
        commit_run(ctx, tag)


def _table1_outputs(ctx: Context, _: None) -> list[Path]:
    return [ctx.plan.out / name for name in ("table1.csv", "table1.md", "test_results.csv")]


def _one_machine_fps(ctx: Context) -> pd.DataFrame | None:
    return aggregate.one_machine_fps(ctx.plan.out, ctx.plan.run_list())


def _fps_key(ctx: Context) -> str | None:
    """The one-machine FPS file's content hash, so that Table 1 and the claims redo when it changes."""
    from rgbdvs.analysis.tables import FPS_ONE_MACHINE

    path = ctx.plan.out / FPS_ONE_MACHINE
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16] if path.is_file() else None


def run_table1(ctx: Context, _: None) -> None:
    aggregate.table1(ctx.plan.out, ctx.plan.run_list())


def _figure3_runs(ctx: Context) -> list[RunTag]:
    return aggregate.figure3_runs(ctx.plan.run_list())


def run_figure3(ctx: Context, _: None) -> None:
    aggregate.figure3(ctx.plan.out, ctx.plan.run_list())


def _figure4_picks(ctx: Context) -> list[tuple]:
    return aggregate.figure4_picks(ctx.plan.sets)


def _figure4_runs(ctx: Context) -> dict[str, RunTag]:
    return aggregate.figure4_runs(ctx.plan.run_list())


def run_figure4(ctx: Context, _: None) -> None:
    aggregate.figure4(ctx.plan.out, ctx.plan.run_list(), dataset=lambda s: ctx.dataset(s, "test"),
                      checkpoint=lambda tag: best_checkpoint(ctx, tag), device=ctx.plan.device)


def _gap_runs(ctx: Context) -> list[RunTag]:
    return ctx.plan.run_list()  # every model of the plan is one of ARMS


_rows_of = aggregate.rows_of


def _gaps_outputs(ctx: Context, _: None) -> list[Path]:
    return [ctx.plan.out / "gaps.csv", ctx.plan.out / "gaps.png"]


def run_gaps(ctx: Context, _: None) -> None:
    aggregate.gaps(ctx.plan.out, _gap_runs(ctx))


def _claims_units(ctx: Context) -> list[None]:
    return [None] if aggregate.has_claims(ctx.plan.run_list()) else []


def _claims_outputs(ctx: Context, _: None) -> list[Path]:
    return [ctx.plan.out / "claims.csv", ctx.plan.out / "claims.md"]


def run_claims(ctx: Context, _: None) -> None:
    runs = ctx.plan.run_list()
    stops = {tag: (config.early_stop_patience, config.max_epochs)
             for tag, config in ((t, ctx.plan.train_config(t.model, t.seed)) for t in runs)}
    aggregate.claims(ctx.plan.out, runs, stops)


def _ablation_runs(ctx: Context) -> list[RunTag]:
    # the class-mean A1 arm too: it segments the thin classes, so its per-class change can say
    # whether the events help on poles and vehicles (A0 and its arm read no DVS)
    return [t for t in ctx.plan.run_list() if t.model in ("A1", CLASSMEAN_ARM)]


def _ablation_key(ctx: Context, _: None) -> dict[str, Any]:
    from rgbdvs.analysis.ablation import ABLATIONS

    return {"train": _hashes_of(ctx, "train", _ablation_runs(ctx)), "limit": ctx.plan.scale.eval_samples,
            "modes": ABLATIONS, "n_boot": CLAIMS_BOOT, "seed": CLAIMS_SEED}


Scores = TypeVar("Scores")


def _machine(device: str | torch.device) -> dict[str, Any]:
    """What one run's scores depend on besides its weights and data: the order of float sums differs
    between CPUs, kernels and thread counts."""
    from rgbdvs.evaluate import device_description
    from rgbdvs.precision import bf16_kernels

    return {"device": device_description(device), "torch": torch.__version__, "threads": torch.get_num_threads(),
            "bf16_kernels": bf16_kernels(device)}


# What a per-run scores file may name: pandas tables (numpy arrays inside) and the evaluations that
# group them. Loading allows these constructors only (pickle's "restricting globals"), so a crafted
# file runs no code; a table of other dtypes is simply computed again.
_SCORES_GLOBALS = frozenset({
    ("builtins", "slice"), ("numpy", "dtype"), ("numpy", "ndarray"), ("numpy._core.multiarray", "_reconstruct"),
    ("pandas", "DataFrame"), ("pandas", "Index"), ("pandas", "RangeIndex"), ("pandas", "StringDtype"),
    ("pandas.arrays", "StringArray"), ("pandas._libs.arrays", "__pyx_unpickle_NDArrayBacked"),
    ("pandas._libs.internals", "_unpickle_block"), ("pandas.core.indexes.base", "_new_Index"),
    ("pandas.core.internals.managers", "BlockManager"),
    ("rgbdvs.evaluate", "Evaluation"), ("rgbdvs.analysis.ablation", "AblationResult")})


class _UnsafeScores(pickle.UnpicklingError):
    pass


class _ScoresUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        if (module, name) not in _SCORES_GLOBALS:
            raise _UnsafeScores(f"names {module}.{name}, which per-run scores never hold")
        return super().find_class(module, name)


def _per_run(ctx: Context, stage: str, tag: RunTag, what: dict[str, Any], compute: Callable[[], Scores]) -> Scores:
    """``compute()``, one run's scores inside an aggregate stage, kept under runs/<scale>/per_run/, so
    that a stage rerun because another run joined it scores only that run (an A1 landing rescored
    every A1 run on the sweep set: about 20 min on two cores). Keyed by the run's trained weights,
    ``what`` (its data and options), the stage's sources and this machine; a stage named by
    --force computes every run afresh; an unreadable file is computed again."""
    key = {"stage": stage, "run": str(tag), "train": ctx.hashes[_label("train", tag)], "what": what,
           "code": code_fingerprint(stage), "machine": _machine(ctx.plan.device)}
    folder = ctx.plan.runs / "per_run" / stage
    path = folder / f"{tag}-{_hash(key)}.pkl"
    if stage not in ctx.force and path.is_file():
        try:
            result = _ScoresUnpickler(io.BytesIO(path.read_bytes())).load()
            ctx.say(f"  {stage}: {tag}'s scores from {path.relative_to(ctx.plan.runs)}")
            return result
        except _UnsafeScores as exc:
            ctx.say(f"  {stage}: {path} {exc}; not loaded (nothing in it was run), computing {tag}'s scores again")
        except (pickle.UnpicklingError, EOFError, AttributeError, ImportError, IndexError, TypeError):
            pass
    result = compute()
    atomic_write(path, lambda tmp: tmp.write_bytes(pickle.dumps(result)))
    for old in folder.glob(f"{tag}-*.pkl"):  # the run's scores under an older key: never read again
        if old != path:
            old.unlink(missing_ok=True)
    return result


def _ablated(ctx: Context, stage: str, tag: RunTag, dataset, data: Any, **options):
    """``tag``'s best weights (a committed run's too) under ``ablation.ablate_dvs`` on ``dataset``
    (``data``: what identifies it, for ``_per_run``)."""
    from rgbdvs.analysis.ablation import ablate_dvs
    from rgbdvs.checkpoint import model_from_checkpoint

    def compute():
        model = model_from_checkpoint(best_checkpoint(ctx, tag), device=ctx.plan.device)
        return ablate_dvs(model, dataset, seed=tag.seed, device=ctx.plan.device, progress=ctx.plan.progress,
                          **options)

    return _per_run(ctx, stage, tag, {"data": data, "options": options}, compute)


def _ablation_outputs(ctx: Context, _: None) -> list[Path]:
    return [ctx.plan.out / "ablation.csv", ctx.plan.out / "ablation_ci.csv"]


def run_ablation(ctx: Context, _: None) -> None:
    """A1 with its DVS zeroed, swapped and swapped with a donor of the same kind (rgbdvs.analysis.ablation),
    every A1 and class-mean arm run: each run's changes with CIs over the test samples
    (ablation.csv), and A1's change in TM / MAE / joint IoU with a CI over its seeds, then the
    samples (ablation_ci.csv: rgbdvs.analysis.sweep_ablation.change_cis, overall and by time of day, ego
    and weather)."""
    from rgbdvs.analysis.ablation_outputs import write_tables

    results = {tag: _ablated(ctx, "ablation", tag, ctx.dataset(tag.set, "test"), ctx.hashes[f"data/{tag.set}"],
                             limit=ctx.plan.scale.eval_samples) for tag in _ablation_runs(ctx)}
    write_tables(results, *_ablation_outputs(ctx, None), n_boot=CLAIMS_BOOT, seed=CLAIMS_SEED)


# --- the degradation sweep beyond the paper (rgbdvs.synthetic.sweep, rgbdvs.analysis.sweep_gaps) ----------------
SWEEP_MODELS = ("A0", "A1")


def _sweep_units(ctx: Context) -> list[str]:
    plan = ctx.plan
    if not plan.scale.sweep_samples or plan.data_root:
        return []
    return [s for s in plan.sets if set(SWEEP_MODELS) <= {t.model for t in _sweep_runs(ctx, s)}]


def _set_runs(ctx: Context, set_name: str, models: Sequence[str]) -> list[RunTag]:
    """The plan's runs of ``set_name`` whose model is one of ``models``."""
    return [t for t in ctx.plan.run_list() if t.set == set_name and t.model in models]


def _sweep_runs(ctx: Context, set_name: str) -> list[RunTag]:
    return _set_runs(ctx, set_name, SWEEP_MODELS)


def _scored_precision(ctx: Context, models: Sequence[str]) -> str:
    """The one precision ``models`` are tested in (``Plan.precision_of``), for a stage that scores them all."""
    found = sorted({ctx.plan.precision_of(m) for m in models})
    if len(found) != 1:
        raise ValueError(f"reproduce: {', '.join(models)} are tested in different precisions ({found}); "
                         f"a stage that compares them needs one")
    return found[0]


def _sweep_recipe(ctx: Context, set_name: str) -> dict[str, Any]:
    """What the set's sweep test set is made from: the part of every sweep stage's key that names it."""
    from rgbdvs.synthetic.sweep import DVS_MODELS, SWEEP_LEVELS, SWEEP_STREAM

    s = ctx.plan.scale
    return {"set": set_name, "n": s.sweep_samples, "seed": s.data_seed, "image_size": s.image_size,
            "stream": SWEEP_STREAM, "levels": SWEEP_LEVELS, "dvs_models": DVS_MODELS}


def _sweep_key(ctx: Context, set_name: str) -> dict[str, Any]:
    return {"sweep": _sweep_recipe(ctx, set_name),
            "train": _hashes_of(ctx, "train", _sweep_runs(ctx, set_name)),
            "precision": _scored_precision(ctx, SWEEP_MODELS)}


def _sweep_tables(ctx: Context, set_name: str, prefix: str = "") -> tuple[Path, Path, Path, Path]:
    """The set's gaps by RGB SNR and by night light, and their figures (``prefix``: "arms_" for the
    class-mean arms' pair)."""
    folder = ctx.plan.out / "sweep"
    return (folder / f"{set_name}_{prefix}gaps_snr.csv", folder / f"{set_name}_{prefix}gaps_night_light.csv",
            folder / f"{set_name}_{prefix}sweep.png", folder / f"{set_name}_{prefix}sweep_night_light.png")


def _sweep_outputs(ctx: Context, set_name: str) -> list[Path]:
    """``_sweep_tables``, then each run's per-sample scores on the sweep set (in the committed
    record too, so a changed score file reruns the stage)."""
    eval_dir = ctx.plan.out / "sweep" / "eval"
    return [*_sweep_tables(ctx, set_name), *(eval_dir / f"{tag}_per_sample.csv" for tag in _sweep_runs(ctx, set_name))]


def _sweep_test_set(ctx: Context, set_name: str):
    """The set's sweep test set, written first where it is not stored yet (resumable)."""
    from rgbdvs.data import AuthorsLayoutDataset
    from rgbdvs.synthetic.sweep import write_sweep_set

    plan, scale = ctx.plan, ctx.plan.scale
    root = plan.runs / "sweep" / set_name
    write_sweep_set(root, set_name, scale.sweep_samples, seed=scale.data_seed, image_size=scale.image_size,
                    workers=scale.data_workers, progress=plan.progress)
    return AuthorsLayoutDataset(root, (set_name, "test"))


def run_sweep(ctx: Context, set_name: str) -> None:
    """Write the set's sweep test set, score every A0/A1 run on it, and the gaps by RGB SNR
    (boundary contrast-to-noise; DVS model × ego) and, at night, by night light level."""
    _score_sweep(ctx, "sweep", set_name, _sweep_runs(ctx, set_name), model_a="A1", model_b="A0", tables=_sweep_tables(ctx, set_name))


def _committed_scores(ctx: Context, stage: str, set_name: str, sweep: dict[str, Any]) -> Callable[[RunTag, str, Path], bool]:
    """Whether a run's per-sample file already holds its scores as the stage's committed record
    (``results/<scale>/stages/``, as it was before this rerun) vouches for them: the run's committed
    weights (its manifest), the same sweep set, precision and sources, the file's recorded sha256.
    Another machine may have scored them (float sums differ between CPUs at rounding level); a
    stage named by --force scores every run afresh."""
    record = ctx.superseded.get(STAGE[stage].unit_label(set_name))
    key = record.get("key", {}) if record is not None else {}
    if (stage in ctx.force or record is None or record.get("format") != STAGE_RECORD_FORMAT
            or _hash(key.get("sweep")) != _hash(sweep) or record.get("code") != code_fingerprint(stage)):
        return lambda tag, precision, path: False  # another sweep set or other sources: nothing vouched
    outputs, weights, out = record.get("outputs", {}), portable_hashes(ctx), ctx.plan.out.resolve()

    def vouched(tag: RunTag, precision: str, path: Path) -> bool:
        train = weights.get(_label("train", tag))
        entry = outputs.get(path.resolve().relative_to(out).as_posix())
        return bool(train is not None and key.get("train", {}).get(str(tag)) == train
                    and key.get("precision") == precision and entry and path.is_file()
                    and _file_entry(path) == entry)

    return vouched


def _score_sweep(ctx: Context, stage: str, set_name: str, tags: Sequence[RunTag], *, model_a: str, model_b: str,
                 tables: tuple[Path, Path, Path, Path]) -> None:
    """Score ``tags`` on the set's sweep test set and write ``model_a`` − ``model_b`` by RGB SNR and,
    at night, by night light level (``tables``: the two CSVs and their figures)."""
    from rgbdvs.analysis.sweep_outputs import write_pair
    from rgbdvs.checkpoint import model_from_checkpoint
    from rgbdvs.evaluate import evaluate

    plan = ctx.plan
    test, eval_dir = _sweep_test_set(ctx, set_name), plan.out / "sweep" / "eval"
    sweep = _sweep_recipe(ctx, set_name)
    committed = _committed_scores(ctx, stage, set_name, sweep)
    for tag in tags:
        precision = plan.precision_of(tag.model)  # as the model's own test (run_evaluate)
        path = eval_dir / f"{tag}_per_sample.csv"
        if committed(tag, precision, path):
            ctx.say(f"  {stage}: {tag}'s scores as committed in {path.relative_to(plan.out)}")
            continue

        def compute(tag=tag, precision=precision) -> pd.DataFrame:
            model = model_from_checkpoint(best_checkpoint(ctx, tag), device=plan.device)
            return evaluate(model, test, device=plan.device, progress=plan.progress, precision=precision).per_sample

        frame = _per_run(ctx, stage, tag, {"sweep": sweep, "precision": precision}, compute)
        write_text(path, frame.to_csv(index=False))
    write_pair(eval_dir, tags, set_name, model_a=model_a, model_b=model_b, outputs=tables)


# --- the class-mean arms on the sweep: the thin-object gap of two models that learn thin objects -
SWEEP_ARMS = (CLASSMEAN_ARM, "A0-classmean")  # A − B, the paper's claim direction


def _sweep_arms_units(ctx: Context) -> list[str]:
    return [s for s in _sweep_units(ctx) if set(SWEEP_ARMS) <= {t.model for t in _set_runs(ctx, s, SWEEP_ARMS)}]


def _sweep_arms_key(ctx: Context, set_name: str) -> dict[str, Any]:
    return {"sweep": _sweep_recipe(ctx, set_name), "pair": SWEEP_ARMS,
            "train": _hashes_of(ctx, "train", _set_runs(ctx, set_name, SWEEP_ARMS)),
            "precision": _scored_precision(ctx, SWEEP_ARMS)}


def _sweep_arms_outputs(ctx: Context, set_name: str) -> list[Path]:
    eval_dir = ctx.plan.out / "sweep" / "eval"
    return [*_sweep_tables(ctx, set_name, "arms_"),
            *(eval_dir / f"{tag}_per_sample.csv" for tag in _set_runs(ctx, set_name, SWEEP_ARMS))]


def run_sweep_arms(ctx: Context, set_name: str) -> None:
    """The class-mean arms (A1 and A0 with the class-mean Dice) scored on the sweep set: their gap,
    thin classes included, by RGB SNR and at night by night light level."""
    _score_sweep(ctx, "sweep_arms", set_name, _set_runs(ctx, set_name, SWEEP_ARMS), model_a=SWEEP_ARMS[0], model_b=SWEEP_ARMS[1],
                 tables=_sweep_tables(ctx, set_name, "arms_"))


# --- does A1 lean on its DVS more where the RGB is poorer? (rgbdvs.analysis.sweep_ablation) -------------
def _sweep_ablation_key(ctx: Context, set_name: str) -> dict[str, Any]:
    from rgbdvs.analysis.ablation import ABLATIONS

    return {"sweep": _sweep_recipe(ctx, set_name), "modes": ABLATIONS,
            "train": _hashes_of(ctx, "train", _set_runs(ctx, set_name, ("A1",)))}


def _sweep_ablation_outputs(ctx: Context, set_name: str) -> list[Path]:
    from rgbdvs.analysis.ablation import ABLATIONS

    folder = ctx.plan.out / "sweep"
    return [folder / f"{set_name}_dvs_ablation_snr.csv", folder / f"{set_name}_dvs_ablation_night_light.csv",
            *(folder / f"{set_name}_dvs_ablation_{mode}.png" for mode in ABLATIONS)]


def run_sweep_ablation(ctx: Context, set_name: str) -> None:
    """Every A1 run of the set on the sweep set intact, with its DVS zeroed, swapped and swapped
    with a donor of the same kind; the change by RGB SNR (DVS model × ego) and, at night, by night
    light; a figure per ablation (``sweep_outputs.write_ablation_tables``)."""
    from rgbdvs.analysis.sweep_outputs import write_ablation_tables

    test = _sweep_test_set(ctx, set_name)
    sweep = _sweep_recipe(ctx, set_name)
    results = {tag.seed: _ablated(ctx, "sweep_ablation", tag, test, sweep) for tag in _set_runs(ctx, set_name, ("A1",))}
    write_ablation_tables(results, set_name, "A1", outputs=_sweep_ablation_outputs(ctx, set_name))


# --- do the events carry the thin classes as the night darkens? (rgbdvs.analysis.sweep_class_ablation) ----
def _sweep_class_key(ctx: Context, set_name: str) -> dict[str, Any]:
    from rgbdvs.analysis.sweep_class_ablation import ARM_ABLATIONS

    return {"sweep": _sweep_recipe(ctx, set_name), "modes": ARM_ABLATIONS,
            "train": _hashes_of(ctx, "train", _set_runs(ctx, set_name, (CLASSMEAN_ARM,)))}


def _sweep_class_outputs(ctx: Context, set_name: str) -> list[Path]:
    folder = ctx.plan.out / "sweep"
    return [folder / f"{set_name}_classmean_dvs_ablation.csv", folder / f"{set_name}_classmean_dvs_ablation.png"]


def run_sweep_class_ablation(ctx: Context, set_name: str) -> None:
    """The class-mean A1 arm on the sweep set intact, with its DVS zeroed and with a matched donor's:
    each class's IoU change by day and at each night light level, per DVS model, and its figure."""
    from rgbdvs.analysis.sweep_class_ablation import ARM_ABLATIONS
    from rgbdvs.analysis.sweep_outputs import write_ablation_tables

    test = _sweep_test_set(ctx, set_name)
    sweep = _sweep_recipe(ctx, set_name)
    results = {tag.seed: _ablated(ctx, "sweep_class_ablation", tag, test, sweep, modes=ARM_ABLATIONS)
               for tag in _set_runs(ctx, set_name, (CLASSMEAN_ARM,))}
    write_ablation_tables(results, set_name, CLASSMEAN_ARM, outputs=_sweep_class_outputs(ctx, set_name))


# --- a dark scale's pair against its baseline's, scene by scene (rgbdvs.analysis.dark_pair) ---------------
from rgbdvs.analysis.sweep_outputs import DARK_PAIR_BOOT, DARK_PAIR_SEED  # noqa: E402 (in the dark-pair key)


def _dark_pair_units(ctx: Context) -> list[str]:
    return _sweep_units(ctx) if ctx.plan.scale.baseline else []


def _baseline_scores(ctx: Context, set_name: str) -> list[Path]:
    """The baseline scale's sweep scores of the same runs (results/<baseline>/sweep/eval/), which
    must exist: the pair is set against them."""
    baseline = get_scale(ctx.plan.scale.baseline)  # an unknown name raises, listing the known ones
    folder = ctx.plan.out.parent / baseline.name / "sweep" / "eval"
    paths = [folder / f"{tag}_per_sample.csv" for tag in _sweep_runs(ctx, set_name)]
    missing = [p for p in paths if not p.is_file()]
    if missing:
        raise FileNotFoundError(f"dark_pair/{set_name}: {', '.join(map(str, missing))} not found: the scale "
                                f"{ctx.plan.scale.name!r} is set against {baseline.name!r}, whose same runs must be "
                                f"scored on the sweep set first (reproduce --scale {baseline.name} --stages sweep)")
    return paths


def _dark_scores(ctx: Context, set_name: str) -> list[Path]:
    """The scale's own sweep scores of its A0/A1 runs (the sweep stage's)."""
    return [ctx.plan.out / "sweep" / "eval" / f"{tag}_per_sample.csv" for tag in _sweep_runs(ctx, set_name)]


def _dark_pair_key(ctx: Context, set_name: str) -> dict[str, Any]:
    # the sha256 of both scales' score files it reads, not the sweep stage's hash: a machine that
    # takes the sweep as committed computes the same key (and the runs' hashes, so that only
    # committed runs leave a record)
    from rgbdvs.checkpoint import sha256_of

    return {"train": _hashes_of(ctx, "train", _sweep_runs(ctx, set_name)), "baseline": ctx.plan.scale.baseline,
            "scores": {p.name: sha256_of(p) for p in _dark_scores(ctx, set_name)},
            "baseline_scores": {p.name: sha256_of(p) for p in _baseline_scores(ctx, set_name)},
            "n_boot": DARK_PAIR_BOOT, "seed": DARK_PAIR_SEED}


def _dark_pair_outputs(ctx: Context, set_name: str) -> list[Path]:
    folder = ctx.plan.out / "sweep"
    tables = ("time_of_day", "night_light", "snr", "read_noise")
    return [folder / f"{set_name}_dark_pair_{what}.csv" for what in tables] + [
        folder / f"{set_name}_dark_pair.png", folder / f"{set_name}_dark_pair_read_noise.png"]


def run_dark_pair(ctx: Context, set_name: str) -> None:
    """The scale's A0/A1 pair against its baseline's on the shared sweep set: the A1 − A0 gap of
    both, its shift and each model's shift, by time of day (and "day": morning, noon and evening
    pooled), at night by night light (per DVS model and pooled), and by RGB SNR (DVS model × ego);
    the figure."""
    from rgbdvs.analysis.sweep_outputs import write_dark_pair

    write_dark_pair(_dark_scores(ctx, set_name)[0].parent, _baseline_scores(ctx, set_name)[0].parent,
                    _sweep_runs(ctx, set_name), set_name, night_light=ctx.plan.scale.generator_settings().night_light,
                    outputs=_dark_pair_outputs(ctx, set_name))


# --- committed runs: a finished run stored small under results/<scale>/runs/<tag>/ ---------------
# log.csv, eval/<EVAL_TABLES>.csv + eval/fps.json, best.compact.pt (float16 weights: checkpoint.save_compact)
# and manifest.json (written last: the run's key and each file's size and sha256). A fresh clone
# takes a run whose files match its manifest as done for train and evaluate ("committed").

def committed_dir(ctx: Context, tag: RunTag) -> Path:
    return ctx.plan.out / "runs" / str(tag)


def portable_settings(ctx: Context, tag: RunTag) -> dict[str, Any]:
    return committed.portable_settings(ctx.plan.scale, tag.model, tag.seed, ctx.plan.precision)


def _committed_key(ctx: Context, tag: RunTag) -> dict[str, Any]:
    fingerprint = dataset_fingerprint(ctx, tag.set) if ctx.plan.data_root else None
    return committed.run_key(ctx.plan.scale, tag, ctx.plan.precision, fingerprint=fingerprint)


def read_committed(ctx: Context, tag: RunTag) -> dict[str, Any] | None:
    """The manifest of ``tag``'s committed run when it is of this configuration and every file
    matches (checked once per invocation; ``commit_run`` updates it)."""
    if tag not in ctx.manifests:
        ctx.manifests[tag] = _check_committed(ctx, tag)
    return ctx.manifests[tag]


_read_manifest = committed.read_manifest


def _check_committed(ctx: Context, tag: RunTag) -> dict[str, Any] | None:
    manifest, why = committed.check(committed_dir(ctx, tag), _committed_key(ctx, tag))
    if why is not None:
        ctx.not_committed[tag] = why
        ctx.say(f"committed run {why}; not used")
    return manifest


def refuse_uncommitted(ctx: Context) -> None:
    """--committed-only trains nothing: every run of the plan must be taken as committed, else the
    plan is refused naming each run that is not and why (the key field that differs, the file)."""
    problems = [f"{tag}: {ctx.not_committed.get(tag, 'not committed')}" for tag in ctx.plan.run_list()
                if read_committed(ctx, tag) is None]
    if problems:
        raise PlanError("--committed-only trains nothing, but these runs are not committed as this plan needs "
                        "them:\n  " + "\n  ".join(problems))


def committed_content(ctx: Context, tag: RunTag, stage: str) -> str | None:
    """The content hash of a committed finished run for ``stage`` (train first; evaluate only then).
    A run that has a last.pt here is this machine's own: it is resumed or rebuilt, not replaced."""
    if stage == "train" and tag not in ctx.committed and not (train_dir(ctx, tag) / "last.pt").exists():
        manifest = read_committed(ctx, tag)
        if manifest is None:
            return None
        ctx.committed[tag] = manifest
    return _manifest_content(ctx.committed[tag], stage) if tag in ctx.committed else None


_manifest_content = committed.content_hash


def _committed_hashes(ctx: Context) -> dict[str, dict[str, Any]]:
    """For provenance: every run of the plan that has a committed form (taken as done here or
    written by this run), with its manifest and the sha256 of its shipped weights."""
    out = {}
    for tag in ctx.plan.run_list():
        path = committed_dir(ctx, tag) / MANIFEST
        if path.is_file():
            files = json.loads(path.read_text())["files"]
            out[str(tag)] = {"manifest": str(path), "best_compact_sha256": files[COMPACT_NAME]["sha256"],
                             "taken_as_done": tag in ctx.committed}
    return out


def committed_on(ctx: Context, tag: RunTag) -> dict[str, Any]:
    return committed.committed_on(ctx.plan.device, ctx.plan.precision_of(tag.model))


def commit_run(ctx: Context, tag: RunTag) -> Path:
    """Write ``tag``'s committed form from runs/ (after its evaluation): the manifest last, atomically."""
    run = train_dir(ctx, tag)
    log_epochs = len(pd.read_csv(run / "log.csv"))
    segments = (partial.run_segments(run, log_epochs, committed_on(ctx, tag))
                if partial.read_record(run) is not None else None)
    folder = committed_dir(ctx, tag)
    ctx.manifests[tag] = committed.write(folder, tag, run_dir=run, eval_dir=_eval_outputs(ctx, tag)[0].parent,
                                         key=_committed_key(ctx, tag), committed_on=committed_on(ctx, tag),
                                         segments=segments)
    partial.discard(partial.saved_dir(ctx.plan.out, tag))
    return folder / MANIFEST


# --- committed stages: Table 1, the figures, gaps, ablation and sweep of committed runs ------------
# A stage that only reads runs writes results/<scale>/stages/<unit>.json beside its outputs: its key
# computed from the committed runs' manifests (not from this machine's stamps, so a fresh clone
# computes the same key) and each output's sha256. A fresh clone takes such a unit as done
# ("committed") when the key is the same and every output matches; a set none of whose readers runs
# is then not generated either.

STAGE_RECORD_FORMAT = "rgbdvs-committed-stage-1"


def portable_hashes(ctx: Context) -> dict[str, str]:
    """Stand-ins for ``ctx.hashes`` that every machine computes alike: a data set's configuration
    (or --data content), a committed run's manifest. Runs without a valid committed form are absent."""
    hashes = {f"data/{s}": _hash(_data_key(ctx, s)) for s in ctx.plan.sets}
    for tag in ctx.plan.run_list():
        manifest = read_committed(ctx, tag)
        if manifest is not None:
            hashes.update({_label(stage, tag): _manifest_content(manifest, stage) for stage in ("train", "evaluate")})
    return hashes


def portable_key(ctx: Context, stage: Stage, unit: Any) -> dict[str, Any] | None:
    """``stage``'s key of ``unit`` over committed inputs; None when one of its runs is not committed."""
    view = copy.copy(ctx)
    view.hashes = portable_hashes(ctx)
    try:
        return stage.key(view, unit)
    except KeyError:
        return None


def stage_record_path(ctx: Context, stage: Stage, unit: Any) -> Path:
    return ctx.plan.out / "stages" / (stage.unit_label(unit).replace("/", "__") + ".json")


def _file_entry(path: Path) -> dict[str, Any]:
    """One output as a committed stage record lists it."""
    from rgbdvs.checkpoint import sha256_of

    return {"size": path.stat().st_size, "sha256": sha256_of(path)}


def _record_outputs(ctx: Context, stage: Stage, unit: Any) -> dict[str, dict[str, Any]] | None:
    out, files = ctx.plan.out.resolve(), {}
    for path in stage.outputs(ctx, unit):
        path = Path(path).resolve()
        if not path.is_file() or not path.is_relative_to(out):
            return None
        files[path.relative_to(out).as_posix()] = _file_entry(path)
    return files


def record_stage(ctx: Context, stage: Stage, unit: Any, record: StageRecord, code: dict[str, str]) -> None:
    """Write ``unit``'s committed record when all its inputs are committed runs (kept when current).
    ``code``: the fingerprint of the sources when the outputs were made (the stamp's)."""
    key = portable_key(ctx, stage, unit)
    files = _record_outputs(ctx, stage, unit) if key is not None else None
    path = stage_record_path(ctx, stage, unit)
    if files is None:
        path.unlink(missing_ok=True)  # outputs of runs not committed: no record may vouch for them
        return
    old = _read_json(path)
    if old and (old.get("key_hash"), old.get("outputs"), old.get("code")) == (_hash(key), files, code):
        return
    write_text(path, json.dumps({"format": STAGE_RECORD_FORMAT, "name": stage.unit_label(unit), "key_hash": _hash(key),
                                 "key": key, "outputs": files, "code": code,
                                 "produced_by": record.produced_by, "seconds": record.seconds},
                                indent=1, sort_keys=True, default=str))


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def committed_stage(ctx: Context, stage: Stage, unit: Any) -> dict[str, Any] | None:
    """A committed unit of an aggregate stage, when its record's key is this one's and its outputs match."""
    path = stage_record_path(ctx, stage, unit)
    record, key = _read_json(path), portable_key(ctx, stage, unit)
    if record is None or key is None or record.get("format") != STAGE_RECORD_FORMAT:
        return None
    if record.get("key_hash") != _hash(key):
        ctx.say(f"{stage.unit_label(unit)}: committed record {path} is of other runs or settings; not used")
        return None
    files = record.get("outputs", {})
    if _record_outputs(ctx, stage, unit) != files:  # the same outputs, each of the recorded size and sha256
        ctx.say(f"{stage.unit_label(unit)}: an output does not match its committed record {path}; not used")
        return None
    code, old = code_fingerprint(stage.name), record.get("code", {})
    return {"content": _hash({"committed": record["key_hash"], "outputs": files}),
            "produced_by": record.get("produced_by", {}), "seconds": float(record.get("seconds", 0.0)),
            "code_changed": changed_sources(code, old)}


# The stages that read a set's samples (DataLoader, figure 4's pictures, the ablation), by set.
def _data_readers(ctx: Context, set_name: str) -> list[tuple[Stage, Any]]:
    readers = [(STAGE[kind], tag) for kind in ("train", "evaluate") if kind in ctx.wanted
               for tag in ctx.plan.run_list() if tag.set == set_name]
    for kind, reads in (("figure4", lambda: any(s == set_name for s, _, _ in _figure4_picks(ctx))),
                        ("ablation", lambda: any(t.set == set_name for t in _ablation_runs(ctx)))):
        if kind in ctx.wanted and reads():
            readers += [(STAGE[kind], unit) for unit in STAGE[kind].units(ctx)]
    return readers


def _uncommitted_readers(ctx: Context, readers: list[tuple[Stage, Any]]) -> list[str]:
    """The units among ``readers`` that will read the set: forced ones, and those not committed."""
    return [stage.unit_label(unit) for stage, unit in readers if stage.name in ctx.rerun or (
        read_committed(ctx, unit) is None if stage.name in ("train", "evaluate") else
        committed_stage(ctx, stage, unit) is None)]


def committed_data(ctx: Context, set_name: str) -> dict[str, Any] | None:
    """A set is not generated when it has readers and every one is committed (a fresh clone of a
    finished scale); its hash is then its configuration (``portable_hashes``)."""
    if ctx.plan.data_root:
        return None  # --data ROOT is opened and checked, never generated
    readers = _data_readers(ctx, set_name)
    # --committed-only: a set no committed run reads is not generated either
    if not (readers or ctx.plan.only is not None) or _uncommitted_readers(ctx, readers):
        return None
    ctx.unneeded_data.add(set_name)
    return {"content": portable_hashes(ctx)[f"data/{set_name}"],
            "message": "not generated: every stage that reads it is committed"}


def _hashes_of(ctx: Context, stage: str, tags: Sequence[RunTag]) -> dict[str, str]:
    """The content hashes of ``stage`` ("train" or "evaluate") for ``tags``, keyed by run tag: the
    part of an aggregate stage's key that says which runs it read."""
    return {str(t): ctx.hashes[_label(stage, t)] for t in tags}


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
    # --force: what to delete before rerunning, so that nothing is resumed or skipped (None: the
    # stage rewrites its outputs whole, each atomically; the old ones stay until replaced).
    fresh: Callable[[Context, Any], None] | None = None
    # The content hash of a committed finished unit (results/<scale>/runs/), or None: run it.
    committed: Callable[[Context, Any], str | dict | None] | None = None
    # It reads only runs and writes only under results/<scale>/: a record of it is committed too
    # (``record_stage``), and a fresh clone takes a matching one as done.
    shareable: bool = False

    def clear(self, ctx: Context, unit: Any) -> None:
        if self.fresh is not None:
            self.fresh(ctx, unit)

    def unit_label(self, unit: Any) -> str:
        return f"{self.name}/{self.label(unit)}" if self.label(unit) else self.name


def _whole(ctx: Context) -> list[None]:
    return [None]


STAGES_LIST = (
    Stage("data", (), _DATA_CODE, _data_units, _data_key, _data_outputs, run_data, label=str, fresh=fresh_data,
          committed=committed_data),
    Stage("train", ("data",), _TRAIN_CODE, lambda ctx: ctx.plan.run_list(), _train_key, _train_outputs,
          run_train, publish_train, label=lambda t: f"{t.set}/{t.model}/seed{t.seed}", fresh=fresh_train,
          committed=lambda ctx, t: committed_content(ctx, t, "train")),
    Stage("evaluate", ("train",), _TRAIN_CODE + ("evaluate.py",), lambda ctx: ctx.plan.run_list(), _eval_key,
          _eval_outputs, run_evaluate, publish_evaluate, label=str,
          committed=lambda ctx, t: committed_content(ctx, t, "evaluate")),
    Stage("table1", ("evaluate",), ("runs.py", "analysis/tables.py"), _whole,
          lambda ctx, _: {"eval": _hashes_of(ctx, "evaluate", ctx.plan.run_list()), "fps": _fps_key(ctx)},
          _table1_outputs, run_table1, shareable=True),
    Stage("figure3", ("train",), ("runs.py", "analysis/figures.py"), lambda ctx: [None] if _figure3_runs(ctx) else [],
          lambda ctx, _: {"train": _hashes_of(ctx, "train", _figure3_runs(ctx))},
          lambda ctx, _: [ctx.plan.out / "figure3.png"], run_figure3, shareable=True),
    Stage("figure4", ("train",), _TRAIN_CODE + ("analysis/figures.py",), _whole,
          lambda ctx, _: {"train": {k: ctx.hashes[_label("train", t)] for k, t in _figure4_runs(ctx).items()},
                          "picks": _figure4_picks(ctx)},
          lambda ctx, _: [ctx.plan.out / "figure4.png", ctx.plan.out / "figure4_samples.json"], run_figure4,
          shareable=True),
    Stage("gaps", ("evaluate",), ("runs.py", "analysis/stats.py", "analysis/welch.py", "analysis/gap_figure.py"),
          lambda ctx: [None] if {"A0", "A1"} <= {t.model for t in _gap_runs(ctx)} else [],
          lambda ctx, _: {"eval": _hashes_of(ctx, "evaluate", _gap_runs(ctx))},
          _gaps_outputs, run_gaps, shareable=True),
    Stage("claims", ("table1",), ("runs.py", "analysis/stats.py", "analysis/welch.py", "analysis/tables.py", "analysis/claims.py", "train.py"), _claims_units,
          lambda ctx, _: {"eval": _hashes_of(ctx, "evaluate", ctx.plan.run_list()), "fps": _fps_key(ctx),
                          "n_boot": CLAIMS_BOOT, "seed": CLAIMS_SEED},
          _claims_outputs, run_claims, shareable=True),
    Stage("ablation", ("train",), _TRAIN_CODE + ("evaluate.py", "analysis/ablation.py", "analysis/stats.py", "analysis/sweep_ablation.py"),
          lambda ctx: [None] if _ablation_runs(ctx) else [],
          _ablation_key, _ablation_outputs, run_ablation, shareable=True),
    Stage("sweep", ("train",), _TRAIN_CODE + ("evaluate.py", "synthetic/degradation.py", "synthetic/sweep.py", "synthetic/rgb_signal.py",
                                             "analysis/stats.py", "analysis/sweep_gaps.py"),
          _sweep_units, _sweep_key, _sweep_outputs, run_sweep, label=str, shareable=True,
          fresh=lambda ctx, set_name: shutil.rmtree(ctx.plan.runs / "sweep" / set_name, ignore_errors=True)),
    Stage("sweep_ablation", ("train",), _TRAIN_CODE + ("evaluate.py", "analysis/ablation.py", "synthetic/degradation.py", "synthetic/sweep.py",
                                                      "synthetic/rgb_signal.py", "analysis/stats.py", "analysis/sweep_gaps.py",
                                                      "analysis/sweep_ablation.py"),
          lambda ctx: [s for s in _sweep_units(ctx) if _set_runs(ctx, s, ("A1",))], _sweep_ablation_key,
          _sweep_ablation_outputs, run_sweep_ablation, label=str, shareable=True),
    Stage("sweep_arms", ("train",), _TRAIN_CODE + ("evaluate.py", "synthetic/degradation.py", "synthetic/sweep.py", "synthetic/rgb_signal.py",
                                                  "analysis/stats.py", "analysis/sweep_gaps.py"),
          _sweep_arms_units, _sweep_arms_key, _sweep_arms_outputs, run_sweep_arms, label=str, shareable=True),
    Stage("sweep_class_ablation", ("train",), _TRAIN_CODE + ("evaluate.py", "analysis/ablation.py", "synthetic/degradation.py",
                                                            "synthetic/sweep.py", "synthetic/rgb_signal.py", "analysis/sweep_gaps.py",
                                                            "analysis/sweep_class_ablation.py"),
          lambda ctx: [s for s in _sweep_units(ctx) if _set_runs(ctx, s, (CLASSMEAN_ARM,))], _sweep_class_key,
          _sweep_class_outputs, run_sweep_class_ablation, label=str, shareable=True),
    Stage("dark_pair", ("sweep",), ("analysis/stats.py", "analysis/sweep_gaps.py", "analysis/dark_pair.py"), _dark_pair_units, _dark_pair_key,
          _dark_pair_outputs, run_dark_pair, label=str, shareable=True),
)
STAGE = {stage.name: stage for stage in STAGES_LIST}
STAGES = tuple(STAGE)


# --- stage cache ----------------------------------------------------------------------------


def code_fingerprint(stage: str) -> dict[str, str]:
    """sha256 (16 hex) of every package source file ``stage`` depends on, keyed by path."""
    return provenance.code_fingerprint(STAGE[stage].code)


def changed_sources(now: dict[str, str], then: dict[str, str]) -> list[str]:
    """The source files whose fingerprint differs between two ``code_fingerprint``s (added or removed too)."""
    return sorted(f for f in set(now) | set(then) if now.get(f) != then.get(f))


@dataclass
class StageRecord:
    name: str
    hash: str
    cached: bool
    seconds: float
    produced_by: dict[str, Any]  # git state when the outputs were made
    code_changed: list[str] = field(default_factory=list)  # sources edited since (cached stages)
    source: str = "stamp"  # "stamp" (ran here, or cached by its stamp) or "committed" (results/<scale>/runs/)
    content: str = ""  # the hash later stages key on: this hash and the content of the outputs
    code: dict[str, str] | None = None  # the sources' fingerprint when the outputs were made (None: not recorded)

    def note(self) -> str:
        kind = self.name.split("/")[0]
        return (f"; sources changed since it ran: {', '.join(self.code_changed)} (force={kind!r} reruns it)"
                if self.code_changed else "")


def _is_temp(path: Path) -> bool:
    return path.name.startswith(".") and path.name.endswith(".tmp")  # fileio.temp_path's names


def _file_state(path: Path, old: dict | None) -> dict[str, Any]:
    """Size and blake2b of a file. The digest of ``old`` is reused when size, mtime, ctime and inode
    are unchanged (ctime cannot be set back: a rewrite always shows), so a big data folder costs a stat."""
    st = path.stat()
    stat = [st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino]
    if old and old.get("stat") == stat and "blake2b" in old:
        return old
    h = hashlib.blake2b(digest_size=16)
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            h.update(chunk)
    return {"size": st.st_size, "blake2b": h.hexdigest(), "stat": stat}


def output_state(path: str | Path, old: dict | None = None) -> dict[str, Any] | None:
    """What a stamp records of one output: a file's size and blake2b; a folder's blake2b over the
    listing of its files' relative paths, sizes and blake2b (temporary files left out). None: missing."""
    path = Path(path)
    if path.is_file():
        return _file_state(path, old)
    if not path.is_dir():
        return None
    old_files = (old or {}).get("files", {})
    files = {f.relative_to(path).as_posix(): f for f in sorted(path.rglob("*")) if f.is_file() and not _is_temp(f)}
    states = {rel: _file_state(f, old_files.get(rel)) for rel, f in files.items()}
    listing = "".join(f"{rel}\t{st['size']}\t{st['blake2b']}\n" for rel, st in states.items())
    return {"size": len(states), "blake2b": hashlib.blake2b(listing.encode(), digest_size=16).hexdigest(),
            "files": states}


def _same_output(a: dict | None, b: dict | None) -> bool:
    return a is not None and b is not None and (a["size"], a["blake2b"]) == (b["size"], b["blake2b"])


def _content_hash(digest: str, states: Sequence[dict]) -> str:
    """What later stages key on: the stage's hash and the content of what it wrote."""
    return _hash({"hash": digest, "outputs": [(st["size"], st["blake2b"]) for st in states]})


def with_dependents(names: Sequence[str]) -> set[str]:
    """``names`` and every stage that needs one of them, directly or not (walks ``Stage.needs``)."""
    closure = set(names)
    for stage in STAGES_LIST:  # in pipeline order: a stage's needs come before it
        if closure & set(stage.needs):
            closure.add(stage.name)
    return closure


def stage_digest(kind: str, key: dict[str, Any]) -> str:
    """The hash a stage's stamp carries for a unit of key ``key`` (``StageCache.run``)."""
    return _hash({"stage": kind, "key": key})


class StageCache:
    """Skip a stage whose stamp carries the same hash and whose outputs all match the stamp.

    The stamp (``<stamp_dir>/<unit>.json``) records each output's size and blake2b; it is removed
    before the stage reruns and written atomically after its outputs, so a failed or killed run
    leaves no stamp that could vouch for half-written outputs. ``force``: the stages rerun from
    scratch (their ``fresh`` step first), and every stage that depends on them reruns too.
    """

    def __init__(self, stamp_dir: Path, *, force: bool | Sequence[str] = False, verbose: bool = True) -> None:
        # force: True = rerun every stage; a list of stage kinds ("train", "figure4") = those.
        self.force = set(STAGES) if force is True else set(force or ())
        self.rerun = with_dependents(sorted(self.force))
        self.stamp_dir, self.verbose = Path(stamp_dir), verbose
        self.records: list[StageRecord] = []

    def stamp_path(self, name: str) -> Path:
        return self.stamp_dir / (name.replace("/", "__") + ".json")

    def _read_stamp(self, name: str) -> dict[str, Any] | None:
        stamp = self.stamp_path(name)
        if not stamp.exists():
            return None
        try:
            saved = json.loads(stamp.read_text())
            if not isinstance(saved, dict) or not {"hash", "outputs", "content"} <= set(saved):
                raise ValueError(f"not a stage stamp (keys {sorted(saved) if isinstance(saved, dict) else saved!r})")
            return saved
        except (OSError, ValueError) as exc:
            self.say(f"{name}: stamp {stamp} is empty or corrupt ({exc}); treated as not cached")
            return None

    def cached_record(self, name: str, digest: str, outputs: Sequence[Path]) -> StageRecord | None:
        """The record of a valid earlier run of ``name`` under ``digest``, or None to run it."""
        kind = name.split("/")[0]
        saved = None if kind in self.rerun else self._read_stamp(name)
        if saved is None or saved["hash"] != digest:
            return None
        recorded = saved["outputs"]
        if sorted(recorded) != sorted(str(p) for p in outputs):
            return None
        states = []
        for path in outputs:
            state = output_state(path, recorded[str(path)])
            if not _same_output(state, recorded[str(path)]):
                self.say(f"{name}: {path} is {'missing' if state is None else 'not what its stamp records'}; "
                         "running the stage again")
                return None
            states.append(state)
        code, old = code_fingerprint(kind), saved.get("code")
        changed = (["(not recorded)"] if old is None else
                   changed_sources(code, old))
        # seconds: what the stage cost when it ran, so provenance keeps the compute time.
        return StageRecord(name, digest, True, float(saved.get("seconds", 0.0)), saved.get("produced_by", {}),
                           changed, content=_content_hash(digest, states), code=old)

    def run(self, name: str, key: dict[str, Any], outputs: Sequence[Path], fn: Callable[[], Any], *,
            fresh: Callable[[], Any] | None = None, committed: Callable[[], str | dict | None] | None = None) -> str:
        """Run ``fn`` unless cached (or, when not cached, ``committed()`` vouches for the unit: it
        returns the committed content hash, or a dict with "content" and optionally "produced_by",
        "seconds", "code_changed" and "message"; None: run it); return the hash later stages key on."""
        kind = name.split("/")[0]
        digest = stage_digest(kind, key)
        record = self.cached_record(name, digest, outputs)
        if record is not None:
            self.records.append(record)
            self.say(f"{name}: cached ({digest}){record.note()}")
            return record.content
        found = committed() if committed is not None and kind not in self.rerun else None
        if found is not None:
            found = {"content": found} if isinstance(found, str) else found
            record = StageRecord(name, digest, True, found.get("seconds", 0.0), found.get("produced_by", {}),
                                 found.get("code_changed", []), source="committed", content=found["content"])
            self.records.append(record)
            self.say(f"{name}: committed ({digest}), {found.get('message', 'taken from the committed files')}{record.note()}")
            return record.content
        self.stamp_path(name).unlink(missing_ok=True)  # no stamp may outlive a failed or killed rerun
        if kind in self.force and fresh is not None:
            fresh()
        why = "forced" if kind in self.force else "needs a forced stage" if kind in self.rerun else "running"
        self.say(f"{name}: {why} ({digest}) ...")
        start = time.perf_counter()
        fn()
        seconds = time.perf_counter() - start
        states = [output_state(p) for p in outputs]
        missing = [str(p) for p, st in zip(outputs, states) if st is None]
        if missing:
            raise RuntimeError(f"reproduce: stage {name} finished without writing {missing}")
        produced_by, content, code = provenance.git_state(), _content_hash(digest, states), code_fingerprint(kind)
        write_text(self.stamp_path(name), json.dumps(
            {"name": name, "hash": digest, "key": key, "seconds": seconds, "produced_by": produced_by,
             "code": code, "outputs": {str(p): st for p, st in zip(outputs, states)},
             "content": content}, indent=1, default=str))
        self.records.append(StageRecord(name, digest, False, seconds, produced_by, content=content, code=code))
        self.say(f"{name}: done in {seconds:.1f} s")
        return content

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


def _check_names(what: str, names: Sequence[str] | None, allowed: Sequence[str], *, empty_ok: bool = False) -> None:
    if names is None:
        return
    names = [names] if isinstance(names, str) else list(names)
    if not names and not empty_ok:
        raise ValueError(f"empty list of {what}; allowed: {', '.join(allowed)}")
    unknown = [n for n in names if n not in allowed]
    if unknown:
        raise ValueError(f"unknown {what} {unknown}; allowed: {', '.join(allowed)}")
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise ValueError(f"{what} {duplicates} given more than once")


def check_arguments(*, seeds: Sequence[int] | None = None, models: Sequence[str] | None = None,
                    sets: Sequence[str] | None = None, stages: Sequence[str] | None = None,
                    force: bool | Sequence[str] = False, device: str | None = None) -> None:
    """Raise ValueError, saying what is allowed, for any bad argument of ``run`` (the CLI turns it
    into a usage error): unknown or repeated names, empty lists, repeated or negative seeds, a device
    this build lacks."""
    _check_names("models", models, ARMS)
    _check_names("sets", sets, SETS)
    _check_names("stages", stages, STAGES)
    if not isinstance(force, bool):
        _check_names("stages to force", force, STAGES)
    if seeds is not None:
        seeds = list(seeds)
        if not seeds:
            raise ValueError("empty list of seeds; give one or more integers ≥ 0")
        bad = [x for x in seeds if not isinstance(x, int) or isinstance(x, bool) or x < 0]
        if bad:
            raise ValueError(f"seeds must be integers ≥ 0, got {bad}")
        repeated = sorted({x for x in seeds if seeds.count(x) > 1})
        if repeated:
            raise ValueError(f"seeds {repeated} given more than once (Table 1 would count them twice)")
    check_device(device)


class PlanError(ValueError):
    """A plan with nothing to do (e.g. --committed-only where nothing is committed): a usage error."""


def make_plan(scale: str | Scale | None, *, seeds: Sequence[int] | None, models: Sequence[str],
              sets: Sequence[str], device: str | None, out: str | Path, runs: str | Path,
              data_root: str | Path | None, progress: bool, precision: str = "fp32",
              committed_only: bool = False) -> Plan:
    """Resolve a scale and the overrides of ``run`` into a Plan; bad arguments raise (``check_arguments``).
    ``committed_only``: keep only the runs committed under results/<scale>/runs/ (a scale in progress)."""
    scale = scale if isinstance(scale, Scale) else get_scale(scale)
    check_arguments(seeds=seeds, models=models, sets=sets, device=device)
    if precision not in PRECISIONS:
        raise ValueError(f"reproduce: precision must be one of {PRECISIONS}, got {precision!r}")
    if data_root is not None and not Path(data_root).is_dir():
        raise PlanError(f"--data {data_root}: no such folder")
    if models is None:  # the paper's models, and the class-mean arms where the scale trains them
        models = PAPER_MODELS + (tuple(CLASSMEAN_ARMS) if scale.trains_classmean() else ())
    elif not (seeds or scale.trains_classmean()) and (arms := [m for m in models if m in CLASSMEAN_ARMS]):
        raise PlanError(f"scale {scale.name} trains no {', '.join(arms)} arm (classmean_seeds is empty); "
                         f"give --seeds to train it anyway")
    first = tuple(seeds)[:1] if seeds else None  # W-Net and the arms: the first of the given seeds
    only = None
    if committed_only:
        folder = Path(out) / scale.name / "runs"
        for tag_dir in sorted(p for p in folder.glob("*") if p.is_dir()):
            _read_manifest(tag_dir)  # a folder without a readable manifest is named, not left out
        only = frozenset(p.parent.name for p in folder.glob(f"*/{MANIFEST}"))
        if not only:
            raise PlanError(f"--committed-only: no committed run under {folder}")
    return Plan(scale=scale, only=only, seeds=tuple(seeds) if seeds else scale.seeds,
                wnet_seeds=first or scale.wnet_seeds, classmean_seeds=first or scale.classmean_seeds,
                models=tuple(m for m in ARMS if m in models), sets=tuple(s for s in SETS if s in sets),
                device=device or ("cuda" if torch.cuda.is_available() else "cpu"),
                runs=Path(runs) / scale.name, out=Path(out) / scale.name,
                data_root=Path(data_root).resolve() if data_root else None, progress=progress, precision=precision)


def validate_data_root(ctx: Context, *, again: bool = False) -> None:
    """--data: every file of the used sets checked up front, all problems at once, before any training.
    A fingerprint already validated (a marker under runs/<scale>/validated/) is not checked again
    unless ``again`` (--force data)."""
    from rgbdvs.validate import raise_if_problems, validate_dataset

    plan = ctx.plan
    fingerprints = {s: dataset_fingerprint(ctx, s) for s in plan.sets}
    marker = plan.runs / "validated" / f"{_hash(fingerprints)}.json"
    if marker.is_file() and not again:
        return
    ctx.say(f"validating {plan.data_root} (sets {', '.join(plan.sets)}) ...")
    raise_if_problems(validate_dataset(plan.data_root, sets=plan.sets), root=plan.data_root)
    write_text(marker, json.dumps({"root": str(plan.data_root), "fingerprints": fingerprints}))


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
            "runs": [str(t) for t in plan.run_list()],
            "models": list(plan.models), "sets": list(plan.sets), "device": plan.device,
            "precision": plan.precision, "data": str(plan.data_root) if plan.data_root else "synthetic (rgbdvs.synthetic)",
            "train_configs": {str(t): plan.train_config(t.model, t.seed).to_dict() for t in plan.run_list()}}


def scale_line(plan: Plan, stages: Sequence[str]) -> str:
    """The line ``run`` starts with: what it will do. Only the models with a seed to run are named
    (a darker-night scale has no W-Net seeds), and W-Net's seeds only where W-Net is run."""
    models = tuple(m for m in plan.models if any(plan.runs_of(s, m) for s in plan.sets))
    wnet = f" (W-Net {plan.wnet_seeds})" if "W-Net" in models else ""
    return (f"scale {plan.scale.name}: sets {plan.sets}, models {models}, seeds {plan.seeds}{wnet}, "
            f"device {plan.device}; stages {list(stages)}")


def run(
    scale: str | Scale | None = None,
    *,
    seeds: Sequence[int] | None = None,
    models: Sequence[str] | None = None,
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
    wait: bool = False,
    precision: str = "fp32",
    committed_only: bool = False,
) -> ReproduceResult:
    """Run (or reuse from the cache) the requested stages and those they need; return the paths.

    ``stages=None`` runs them all. ``seeds`` overrides the scale's A0/A1 seeds (W-Net then uses
    the first of them). ``device`` defaults to CUDA when available. ``force``: True reruns every
    stage, a list of stage names only those (e.g. ["figure4"] after changing the figure code:
    the cache keys hold configurations, not code). ``progress``: tqdm bars and per-epoch lines;
    ``verbose``: one line per stage. The runs folder is locked for the whole run
    (``rgbdvs.locking.RunsLock``): a second run on it raises ``RunsLocked``, or waits with ``wait``.
    Bad arguments raise ValueError before any work; with ``data_root`` the dataset is validated up
    front (``validate.DatasetProblems`` lists every bad file).
    """
    start = time.perf_counter()
    check_arguments(stages=stages, force=force)
    plan = make_plan(scale, seeds=seeds, models=models, sets=sets, device=device, out=out, runs=runs,
                     data_root=data_root, progress=progress, precision=precision, committed_only=committed_only)
    if not plan.run_list():
        raise PlanError(f"no run left to do: sets {plan.sets}, models {plan.models}"
                         + (f", committed {sorted(plan.only)}" if plan.only is not None else ""))
    wanted = _with_needs(stages)
    cache, ctx = StageCache(plan.runs / "stages", force=force, verbose=verbose), Context(plan)
    ctx.rerun, ctx.force = cache.rerun, cache.force
    ctx.say, ctx.wanted = cache.say, wanted
    with RunsLock(plan.runs, wait=wait, log=cache.say):
        if plan.only is not None:
            refuse_uncommitted(ctx)
        _mkdir(plan.out)
        cache.say(scale_line(plan, wanted))
        if plan.data_root:
            validate_data_root(ctx, again="data" in cache.force)
        for stage in (STAGE[name] for name in wanted):
            for unit in stage.units(ctx):
                _run_unit(ctx, cache, stage, unit)
        result = ReproduceResult(out=plan.out, runs=plan.runs, paths=_result_paths(ctx, wanted),
                                 stages=cache.records, seconds=time.perf_counter() - start)
        result.paths["provenance"] = plan.out / "provenance.json"
        # Nothing ran (all cached or committed): the provenance of the outputs stays as it is.
        if any(not r.cached for r in cache.records) or not result.paths["provenance"].is_file():
            provenance.write_provenance(
                result.paths["provenance"], command=command if command is not None else sys.argv,
                stages=[{k: v for k, v in vars(r).items() if k != "code"} for r in cache.records],  # fingerprints: in the stamps
                total_seconds=result.seconds,
                committed_runs=_committed_hashes(ctx), **_provenance_settings(plan))
    cache.say(f"finished in {result.seconds:.1f} s; results in {plan.out}")
    return result


def _run_unit(ctx: Context, cache: StageCache, stage: Stage, unit: Any) -> None:
    label = stage.unit_label(unit)
    committed = ((lambda: stage.committed(ctx, unit)) if stage.committed is not None else
                 (lambda: committed_stage(ctx, stage, unit)) if stage.shareable else None)
    def run_it() -> None:
        if stage.shareable:  # like the stamp: no record may outlive a failed or killed rerun
            path = stage_record_path(ctx, stage, unit)
            ctx.superseded[label] = _read_json(path)  # what it vouched for, until the rerun replaces it
            path.unlink(missing_ok=True)
        stage.run(ctx, unit)

    ctx.hashes[label] = cache.run(label, stage.key(ctx, unit), stage.outputs(ctx, unit), run_it,
                                  fresh=lambda: stage.clear(ctx, unit), committed=committed)
    if stage.publish is not None:
        stage.publish(ctx, unit)
    record = cache.records[-1]
    if stage.shareable and record.source != "committed":
        record_stage(ctx, stage, unit, record, record.code or code_fingerprint(stage.name))

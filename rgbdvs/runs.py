"""Names and files of a scale's runs: the run tag, and reading results back.

A run is one (set, model, seed); its tag ``A_A1_seed0`` names its log (``logs/<tag>.csv``) and
its evaluation files (``eval/<tag>_<kind>.csv``) under ``results/<scale>/``. ``RunTag`` builds
and parses that string in one place; ``load_results`` reads a scale's folder back.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import pandas as pd

from rgbdvs.scales import get_scale
from rgbdvs.splits import SETS, dataset_label

_TAG = re.compile(r"^(?P<set>[^_]+)_(?P<model>[^_]+)_seed(?P<seed>\d+)$")
_EVAL_STEM = re.compile(r"^(?P<tag>[^_]+_[^_]+_seed\d+)_(?P<kind>[a-z_]+)$")


@dataclass(frozen=True, order=True)
class RunTag:
    """One training run: set "A"/"B", model name, seed. ``str(tag)`` is ``A_A1_seed0``."""

    set: str
    model: str
    seed: int

    def __post_init__(self) -> None:
        if self.set not in SETS or "_" in self.model or not self.model or int(self.seed) < 0:
            raise ValueError(f"RunTag: invalid set {self.set!r} (one of {SETS}), model {self.model!r} "
                             f"(no '_') or seed {self.seed!r} (≥ 0)")

    def __str__(self) -> str:
        return f"{self.set}_{self.model}_seed{self.seed}"

    @classmethod
    def parse(cls, text: str) -> "RunTag":
        """Inverse of ``str``: "A_W-Net_seed0" → RunTag("A", "W-Net", 0)."""
        match = _TAG.match(text)
        if match is None:
            raise ValueError(f"RunTag.parse: {text!r} is not <set>_<model>_seed<n> (e.g. 'A_A1_seed0')")
        return cls(match["set"], match["model"], int(match["seed"]))

    @property
    def dataset(self) -> str:
        """Table 1's name of the test split this run is scored on ("test_A")."""
        return dataset_label(self.set)


def parse_eval_stem(stem: str) -> tuple[RunTag, str]:
    """"A_A1_seed0_per_sample" → (RunTag("A", "A1", 0), "per_sample")."""
    match = _EVAL_STEM.match(stem)
    if match is None:
        raise ValueError(f"parse_eval_stem: {stem!r} is not <tag>_<kind> (e.g. 'A_A1_seed0_per_sample')")
    return RunTag.parse(match["tag"]), match["kind"]


def group_logs(logs: Mapping[RunTag, Any], models: Iterable[str] | None = None) -> dict[tuple[str, str], list]:
    """Logs by (set, model), each list in seed order: the input of ``figures.figure3``."""
    wanted = None if models is None else set(models)
    grouped: dict[tuple[str, str], list] = {}
    for tag in sorted(logs):
        if wanted is None or tag.model in wanted:
            grouped.setdefault((tag.set, tag.model), []).append(logs[tag])
    return grouped


@dataclass
class Results:
    """What a scale's finished runs left in ``results/<scale>/``: read-only, no training."""

    scale: str
    path: Path
    table1: pd.DataFrame | None
    test_results: pd.DataFrame | None
    logs: dict[RunTag, pd.DataFrame]
    eval: dict[str, pd.DataFrame]  # file stem (e.g. "A_A1_seed0_per_sample") → table

    def eval_tables(self, kind: str, *, set_name: str | None = None,
                    model: str | None = None) -> dict[RunTag, pd.DataFrame]:
        """The ``kind`` tables ("per_sample", "per_class", "by_condition", "summary") by run, seed order."""
        out = {}
        for stem, frame in self.eval.items():
            tag, found = parse_eval_stem(stem)
            if found == kind and set_name in (None, tag.set) and model in (None, tag.model):
                out[tag] = frame
        return dict(sorted(out.items()))


def _csv(path: Path) -> pd.DataFrame | None:
    return pd.read_csv(path) if path.exists() else None


def load_results(scale: str | None, *, out: str | Path) -> Results:
    """Load ``<out>/<scale>/`` (e.g. ``results/ci``) as the workflow wrote it; raise if nothing is there yet."""
    name = get_scale(scale).name
    path = Path(out) / name
    if not path.exists():
        raise FileNotFoundError(f"no results for scale {name!r} in {path}; run `snakemake --cores 2 {name}`")
    logs = {RunTag.parse(p.stem): pd.read_csv(p) for p in sorted((path / "logs").glob("*.csv"))}
    evals = {p.stem: pd.read_csv(p) for p in sorted((path / "eval").glob("*.csv"))}
    return Results(scale=name, path=path, table1=_csv(path / "table1.csv"), test_results=_csv(path / "test_results.csv"),
                   logs=logs, eval=evals)


def collect_test_results(eval_dir: Path, runs: Sequence[RunTag]) -> pd.DataFrame:
    """One row per run (dataset, model, seed): test means, per-sample variances, FPS, best epoch."""
    rows = []
    for tag in runs:
        summary = pd.read_csv(eval_dir / f"{tag}_summary.csv").iloc[0].to_dict()
        fps = json.loads((eval_dir / f"{tag}_fps.json").read_text())
        rows.append({"dataset": tag.dataset, "model": tag.model, "seed": tag.seed, **summary,
                     "fps": fps["fps"], "fps_device": fps["device"], "best_epoch": fps["best_epoch"],
                     "best_val_tm": fps["best_val_tm"]})
    return pd.DataFrame(rows)


def committed_runs(runs_dir: str | Path) -> list[RunTag]:
    """The finished runs committed under ``runs_dir`` (``results/<scale>/runs``: a ``manifest.json``
    is written last), in tag order."""
    return sorted(RunTag.parse(m.parent.name) for m in Path(runs_dir).glob("*_seed*/manifest.json"))


def longest_run_minutes(runs_dir: str | Path, model: str | None = None) -> float | None:
    """The longest training, in minutes (sum of its log's epoch ``seconds``), among the committed runs
    of ``model`` (None: of any model) under ``runs_dir`` (``results/<scale>/runs``); None when there is
    none. The workflow's training jobs ask a cluster for 1.5 times as long."""
    minutes = [float(log["seconds"].sum()) / 60 for log in committed_logs(runs_dir, model).values()]
    return max(minutes) if minutes else None


def committed_logs(runs_dir: str | Path, model: str | None = None) -> dict[RunTag, pd.DataFrame]:
    """The training logs of the committed runs of ``model`` (None: of every model) under ``runs_dir``."""
    return {tag: pd.read_csv(Path(runs_dir) / str(tag) / "log.csv")
            for tag in committed_runs(runs_dir) if model in (None, tag.model)}


def stopping_note(manifest: Mapping[str, Any]) -> str:
    """How a committed run ended, from its ``manifest.json`` (``committed.write``'s): its
    learning-rate schedule, and whether the early stop or the epoch cap ended it. The commit verb
    prints it for the run's git commit message, so a run the cap stopped is not called trained to
    the paper's rule."""
    from rgbdvs.train import stop_reason

    train, epochs, best = manifest["key"]["train"], int(manifest["epochs"]), int(manifest["best_epoch"])
    patience, cap, since_best = train["early_stop_patience"], train["max_epochs"], epochs - best
    schedule = (f"plateau halving (patience {train['plateau_patience']}) down to {train['min_lr']:g}"
                if train["plateau"] else f"constant learning rate {train['lr']:g}")
    reason = stop_reason(epochs, since_best, patience=patience, max_epochs=cap)
    if reason == "early_stop":
        end = f"early stop at epoch {epochs}, {since_best} epochs after the best ({best})"
    elif reason == "max_epochs":
        end = (f"stopped by the {cap}-epoch cap, {since_best} epoch{'s' * (since_best != 1)} after the best "
               f"({best}), before the early stop's {patience}")
    else:
        end = f"ended at epoch {epochs}, best {best}"
    return f"{schedule}; {end}"

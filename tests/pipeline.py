"""The workflow's jobs, run in this process through the verbs as its rules call them, so that a
test can put stand-ins (tiny models, tiny scales, fake data) under the real names.

``run_scale`` runs a scale's jobs for the given runs: data per set, then per run train, evaluate
and commit (workflow/rules/runs.smk), then the aggregates (rules/aggregates.smk); ``ablate`` runs the
DVS ablation's jobs (rules/ablation.smk). Folders follow
the workflow's: ``<root>/runs/<scale>/…`` (scratch) and ``<root>/results/<scale>/…``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Iterable, Sequence

from rgbdvs import partial
from rgbdvs.analysis.aggregate import AGGREGATES, figure4_runs, has_claims
from rgbdvs.cli import ablate as ablate_verb
from rgbdvs.cli import aggregate as aggregate_verb
from rgbdvs.cli import commit as commit_verb
from rgbdvs.cli import data as data_verb
from rgbdvs.cli import evaluate as evaluate_verb
from rgbdvs.cli import train as train_verb
from rgbdvs.runs import RunTag
from rgbdvs.scales import Scale


def verb(module, argv: Sequence[str]) -> int:
    """``python -m rgbdvs <verb> ARGV`` of one verb module, in this process."""
    return module.run(module.add_parser(argparse.ArgumentParser().add_subparsers()).parse_args(list(argv)))


def planned(scale: Scale, sets: Iterable[str] = ("A", "B"), models: Iterable[str] | None = None) -> list[RunTag]:
    """The runs of a scale in the order its tables list them (``Scale.planned_runs``, as the workflow's), of ``models``."""
    return [t for t in scale.planned_runs(tuple(sets)) if models is None or t.model in set(models)]


class Machine:
    """One machine's folders for ``scale``: ``root/runs`` (scratch) and ``root/results``."""

    def __init__(self, root: Path, scale: Scale, *, precision: str = "fp32") -> None:
        self.root, self.scale, self.precision = Path(root), scale, precision

    @property
    def results(self) -> Path:
        return self.root / "results" / self.scale.name

    @property
    def scratch(self) -> Path:
        return self.root / "runs" / self.scale.name

    def data(self, set_name: str) -> Path:
        return self.scratch / "data" / set_name

    def train_dir(self, tag: RunTag) -> Path:
        return partial.run_folder(self.root / "runs", self.scale, tag, self.precision)

    def eval_dir(self, tag: RunTag) -> Path:
        return self.scratch / "eval" / str(tag)

    def _run_args(self, tag: RunTag) -> list[str]:
        return ["--scale", self.scale.name, "--run", str(tag), "--precision", self.precision, "--device", "cpu"]

    def write_data(self, set_name: str) -> Path:
        """The data job of one set."""
        verb(data_verb, ["--scale", self.scale.name, "--set", set_name, "--out", str(self.data(set_name)), "--quiet"])
        return self.data(set_name)

    def train(self, tag: RunTag) -> Path:
        """The train job of one run (resuming a state saved under results/partial/, as the rule does)."""
        verb(train_verb, ["--scale", self.scale.name, "--model", tag.model, "--set", tag.set, "--seed", str(tag.seed),
                          "--precision", self.precision, "--device", "cpu", "--data", str(self.data(tag.set)),
                          "--out", str(self.train_dir(tag)), "--partial", str(partial.saved_dir(self.results, tag)),
                          "--quiet"])
        return self.train_dir(tag)

    def evaluate(self, tag: RunTag) -> Path:
        verb(evaluate_verb, [*self._run_args(tag), "--checkpoint", str(self.train_dir(tag) / "best.pt"),
                             "--data", str(self.data(tag.set)), "--out", str(self.eval_dir(tag)), "--quiet"])
        return self.eval_dir(tag)

    def commit(self, tag: RunTag) -> Path:
        """The commit job; returns the committed run folder."""
        verb(commit_verb, [*self._run_args(tag), "--train-dir", str(self.train_dir(tag)),
                           "--eval-dir", str(self.eval_dir(tag)), "--results", str(self.results)])
        return self.results / "runs" / str(tag)

    def aggregate(self, name: str, tags: Sequence[RunTag]) -> None:
        """One aggregate job over ``tags`` (figure4 reads its first seeds' test sets)."""
        data = []
        if name == "figure4":
            data = ["--data", *(f"{s}={self.data(s)}" for s in sorted({t.set for t in figure4_runs(tags).values()}))]
        verb(aggregate_verb, [name, "--scale", self.scale.name, "--results", str(self.results),
                              "--runs", *map(str, tags), *data])

    def ablate(self, tags: Sequence[RunTag]) -> None:
        """The ablate job of each run (its DVS ablation on its test set), then the ablation job's
        tables over them (workflow/rules/ablation.smk)."""
        common = ["--scale", self.scale.name, "--results", str(self.results)]
        for tag in tags:
            verb(ablate_verb, ["run", *common, "--run", str(tag), "--data", str(self.data(tag.set)), "--quiet"])
        verb(ablate_verb, ["table", *common, "--runs", *map(str, tags)])

    def run_scale(self, tags: Sequence[RunTag], aggregates: Iterable[str] = AGGREGATES) -> Path:
        """Every job for ``tags``, then ``aggregates`` over them (claims where the runs have a claim,
        as the scale's target asks); returns the results folder."""
        for set_name in sorted({t.set for t in tags}):
            self.write_data(set_name)
        for tag in tags:
            self.train(tag)
            self.evaluate(tag)
            self.commit(tag)
        for name in aggregates:
            if name != "claims" or has_claims(tags):
                self.aggregate(name, tags)
        return self.results

"""The outputs that read a scale's finished runs: Table 1, Figures 3 and 4, the gaps and the claims.

Each function reads the published evaluations and logs of ``tags`` under a scale's results folder
(``results/<scale>/eval/<tag>_<table>``, ``results/<scale>/logs/<tag>.csv``) and writes its files
there; the same runs give the same bytes on every machine.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import pandas as pd

from rgbdvs.constants import ARMS, CLASSMEAN_ARM, PAPER_MODELS, WNET_ARMS
from rgbdvs.fileio import write_text
from rgbdvs.runs import RunTag, collect_test_results, group_logs

# Figure 4 of the paper: a night sample of test set B and a cloudy-day sample of test set A.
FIGURE4_SAMPLES = (("B", {"time_of_day": "night"}, "test B, night"),
                   ("A", {"weather": "cloudy", "time_of_day": ("morning", "noon")}, "test A, cloudy day"))
FIGURE3_MODELS = ("A0", "A1")
# (A, B, does the paper claim A beats B): A1 − A0 is the paper's claim; A1 − W-Net "comparable";
# the class-mean A1 arm − A1 has no claim (does a class-mean Dice segment the small classes?); the
# class-mean arms A1 − A0 carry the paper's claim to a loss that learns the thin classes.
GAP_PAIRS = (("A1", "A0", True), *(("A1", wnet, False) for wnet in WNET_ARMS), (CLASSMEAN_ARM, "A1", False),
             (CLASSMEAN_ARM, "A0-classmean", True))
# the claims' bootstrap: 2000 replicates, bootstrap seed 0
CLAIMS_BOOT, CLAIMS_SEED = 2000, 0
AGGREGATES = ("table1", "figure3", "figure4", "gaps", "claims")


def rows_of(table: pd.DataFrame, tags: Sequence[RunTag]) -> pd.DataFrame:
    """The rows of a ``stats.load_per_sample`` table that belong to ``tags`` (not files of other runs)."""
    wanted = {(t.set, t.model, t.seed) for t in tags}
    return table[[key in wanted for key in zip(table["set"].astype(str), table["model"], table["run_seed"])]]


def one_machine_fps(results: Path, tags: Sequence[RunTag]) -> pd.DataFrame | None:
    """The scale's committed one-machine FPS measurement (benchmarks/benchmark_committed_fps.py) of
    ``tags``; None where the scale has none."""
    from rgbdvs.analysis.tables import one_machine_fps as read

    fps = read(Path(results))
    if fps is None:
        return None
    wanted = {(t.dataset, t.model, t.seed) for t in tags}
    return fps[[key in wanted for key in zip(fps["dataset"], fps["model"], fps["seed"])]]


def table1(results: Path, tags: Sequence[RunTag]) -> None:
    """``test_results.csv`` (every run's test metrics) and Table 1 (``table1.csv``, ``table1.md``)."""
    from rgbdvs.analysis.tables import FPS_ONE_MACHINE, write_table1

    results = Path(results)
    frame = collect_test_results(results / "eval", list(tags))
    write_text(results / "test_results.csv", frame.to_csv(index=False))
    fps = one_machine_fps(results, tags)
    source = None if fps is None or fps.empty else (
        f"every run timed in one process on {fps['fps_device'].iloc[0]} ({FPS_ONE_MACHINE})")
    write_table1(frame, results, fps=fps, fps_source=source)


def figure3_runs(tags: Sequence[RunTag]) -> list[RunTag]:
    return [t for t in tags if t.model in FIGURE3_MODELS]


def figure3(results: Path, tags: Sequence[RunTag]) -> None:
    """The training curves of the A0 and A1 runs (``figure3.png``)."""
    from rgbdvs.analysis.figures import figure3 as draw, save_png

    results = Path(results)
    logs = {tag: results / "logs" / f"{tag}.csv" for tag in figure3_runs(tags)}
    save_png(draw(group_logs(logs)), results / "figure3.png")


def figure4_picks(sets: Sequence[str]) -> list[tuple]:
    return [(s, c, t) for s, c, t in FIGURE4_SAMPLES if s in sets]


def figure4_runs(tags: Sequence[RunTag]) -> dict[str, RunTag]:
    """The first seed of each (set, paper model): the runs Figure 4 shows."""
    first: dict[str, RunTag] = {}
    for tag in tags:
        if tag.model in PAPER_MODELS:
            first.setdefault(f"{tag.set}/{tag.model}", tag)
    return first


def figure4(results: Path, tags: Sequence[RunTag], *, dataset: Callable[[str], Any],
            checkpoint: Callable[[RunTag], Mapping[str, Any]], device: str = "cpu") -> None:
    """The paper's Figure 4: the picked test samples predicted by each model trained on their set
    (``figure4.png``, ``figure4_samples.json``). ``dataset(set)``: the set's test split;
    ``checkpoint(tag)``: a run's best checkpoint."""
    from rgbdvs.analysis.figures import figure4 as draw, pick_sample, save_png
    from rgbdvs.checkpoint import model_from_checkpoint

    results = Path(results)
    picks, first = figure4_picks(sorted({t.set for t in tags})), figure4_runs(tags)
    models_of = [m for m in ARMS if any(t.model == m for t in tags)]
    samples, chosen = [], {}
    for set_name, conditions, title in picks:
        test = dataset(set_name)
        i = pick_sample(test, describe=title, **conditions)
        samples.append((title, test[i]))
        chosen[title] = {"set": set_name, "index": i, "meta": test[i].get("meta")}
    # Each sample is predicted by the models trained on its own set, as in the paper.
    models = {m: [model_from_checkpoint(checkpoint(first[f"{s}/{m}"]), device=device) for s, _, _ in picks]
              for m in models_of if all(f"{s}/{m}" in first for s, _, _ in picks)}
    save_png(draw(models, samples, device=device), results / "figure4.png")
    write_text(results / "figure4_samples.json", json.dumps(chosen, indent=1, default=str))


def gaps(results: Path, tags: Sequence[RunTag]) -> None:
    """Paired gaps with hierarchical-bootstrap CIs and seed-level tests, Holm-adjusted within each
    family of subset rows and with no verdict (``stats.exploratory_gaps``), and their figure."""
    from rgbdvs.analysis.figures import save_png
    from rgbdvs.analysis.gap_figure import gap_figure
    from rgbdvs.analysis.stats import exploratory_gaps, load_per_sample, write_csv

    results = Path(results)
    table = rows_of(load_per_sample(results / "eval"), tags)
    frame = exploratory_gaps(table, [(a, b) for a, b, _ in GAP_PAIRS], claims_a_better=[c for _, _, c in GAP_PAIRS])
    write_csv(frame, results / "gaps.csv")
    save_png(gap_figure(frame), results / "gaps.png")


def has_claims(tags: Sequence[RunTag]) -> bool:
    from rgbdvs.analysis.claims import has_comparative_claims

    return has_comparative_claims({t.model for t in tags})


def claims(results: Path, tags: Sequence[RunTag], stops: Mapping[RunTag, tuple[int, int | None]]) -> None:
    """Every claim of the paper with its verdict (``rgbdvs.analysis.claims``) on exactly ``tags``
    (``claims.csv``, ``claims.md``); ``stops``: each run's early-stop patience and epoch cap."""
    from rgbdvs.analysis.claims import claims_markdown, claims_table
    from rgbdvs.analysis.stats import load_per_sample, write_csv

    results = Path(results)
    table = rows_of(load_per_sample(results / "eval"), tags)
    logs = {tag: pd.read_csv(results / "logs" / f"{tag}.csv") for tag in tags}
    fps = one_machine_fps(results, tags)
    frame = claims_table(table, fps=pd.read_csv(results / "test_results.csv") if fps is None or fps.empty else fps,
                         logs=logs, stops=dict(stops), n_boot=CLAIMS_BOOT, seed=CLAIMS_SEED)
    write_csv(frame, results / "claims.csv")
    write_text(results / "claims.md", claims_markdown(frame))

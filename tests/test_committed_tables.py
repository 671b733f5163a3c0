"""Each committed table of a scale reads exactly the runs its scale plans.

The workflow remakes an aggregate whose committed covered-runs list (results/<scale>/covered_runs/)
differs from the runs it reads now; here, independently of it, the seeds a table holds, per set and
model, are checked against ``rgbdvs.scales`` and against that list.
The one-machine FPS table is the exception by design: a run timed on another machine is left out
of it, and Table 1 records it in that row's ``fps_elsewhere``.
"""

from pathlib import Path

import pandas as pd
import pytest

from rgbdvs.scales import SCALES

RESULTS = Path(__file__).resolve().parents[1] / "results"


def _tables():
    """(scale, table, its (set, model, seed) columns) of each committed table that names its runs."""
    found = []
    for scale in sorted(SCALES):
        folder = RESULTS / scale
        if not folder.is_dir():
            continue
        for path in sorted(folder.rglob("*.csv")):
            if "runs" in path.relative_to(folder).parts:
                continue
            columns = pd.read_csv(path, nrows=0).columns
            if {"set", "model", "run_seed"} <= set(columns):
                found.append((scale, path, ("set", "model", "run_seed")))
            elif {"dataset", "model", "seed"} <= set(columns):
                found.append((scale, path, ("dataset", "model", "seed")))
    return found


TABLES = _tables()


def test_the_converged_scale_has_tables_that_name_their_runs():
    names = {p.relative_to(RESULTS).as_posix() for s, p, _ in TABLES if s == "converged"}
    assert {"converged/test_results.csv", "converged/ablation.csv",
            "converged/sweep/A_classmean_dvs_ablation.csv"} <= names


@pytest.mark.parametrize("scale, path, columns", TABLES, ids=[p.relative_to(RESULTS).as_posix() for _, p, _ in TABLES])
def test_a_committed_table_holds_each_seed_its_scale_plans(scale, path, columns):
    set_column, model_column, seed_column = columns
    table = pd.read_csv(path, usecols=list(columns))
    for (set_value, model), rows in table.groupby([set_column, model_column]):
        set_name = str(set_value).removeprefix("test_")
        held = sorted(int(s) for s in rows[seed_column].unique())
        planned = sorted(SCALES[scale].seeds_of(set_name, model))
        if path.name == "fps_one_machine.csv":
            assert set(held) <= set(planned), f"{path.relative_to(RESULTS)}: {model} on {set_name} holds unplanned seeds"
            row = pd.read_csv(path.parent / "table1.csv").set_index(["dataset", "model"]).loc[(set_value, model)]
            assert row["fps_runs"] == len(held)
            if held != planned:
                assert pd.notna(row["fps_elsewhere"]), (
                    f"{path.relative_to(RESULTS)} leaves out {model} on {set_name} and Table 1 does not record it")
            continue
        assert held == planned, (f"{path.relative_to(RESULTS)}: set {set_name}, {model} holds seeds {held}, "
                                 f"the scale plans {planned}")


# covered-runs list -> the committed table that names the runs it was made from
LISTED = {"table1": "test_results.csv", "ablation": "ablation.csv",
          "sweep_class_ablation_A": "sweep/A_classmean_dvs_ablation.csv",
          "sweep_class_ablation_B": "sweep/B_classmean_dvs_ablation.csv"}


def _held_runs(path: Path, columns: tuple[str, str, str]) -> set[str]:
    table = pd.read_csv(path, usecols=list(columns)).drop_duplicates()
    return {f"{str(s).removeprefix('test_')}_{m}_seed{int(seed)}" for s, m, seed in table.itertuples(index=False)}


LISTS = [(scale, name, table) for scale in sorted({s for s, _, _ in TABLES})
         for name, table in LISTED.items() if (RESULTS / scale / table).is_file()]


@pytest.mark.parametrize("scale, name, table", LISTS, ids=[f"{s}/{n}" for s, n, _ in LISTS])
def test_a_covered_runs_list_names_the_runs_its_table_holds(scale, name, table):
    listed = RESULTS / scale / "covered_runs" / f"{name}.txt"
    assert listed.is_file(), f"{table} of {scale} has no covered-runs list {listed.relative_to(RESULTS)}"
    columns = next(c for s, p, c in TABLES if s == scale and p == RESULTS / scale / table)
    runs = listed.read_text().split()
    assert len(runs) == len(set(runs))
    assert set(runs) == _held_runs(RESULTS / scale / table, columns)


def test_every_covered_runs_list_names_planned_runs_only():
    lists = sorted(RESULTS.glob("*/covered_runs/*.txt"))
    assert {p.parent.parent.name for p in lists} >= {"medium", "converged"}
    for path in lists:
        planned = {str(t) for t in SCALES[path.parent.parent.name].planned_runs()}
        assert set(path.read_text().split()) <= planned, path.relative_to(RESULTS)

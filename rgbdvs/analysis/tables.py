"""Table 1, regenerated in the paper's layout with the paper's values beside ours.

Input: one row per (dataset, model, seed) with the test means ``tm``, ``mae``, ``iou``, their
per-sample variances ``tm_var``, ``mae_var``, ``iou_var`` and ``fps`` (see ``evaluate``).
With several seeds a cell is the mean across seeds of each seed's test mean, with the
standard deviation across seeds beside it; "±" is the mean per-sample variance, as the
paper's "±" is the variance over per-sample results.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import pandas as pd

from rgbdvs.constants import ARMS
from rgbdvs.fileio import write_text
from rgbdvs.splits import SETS, dataset_label

# Our metric name → the paper's column name in paper_table1.csv.
COLUMNS = {"tm": "tm", "mae": "depth_mae", "iou": "seg_iou"}
IDENTITY_TOLERANCE = 1e-9
# where a table's FPS come from when neither one measurement nor a list of machines says it
OUR_FPS = "Our FPS is measured on the machine that tested each run (fps_device in table1.csv)"


def paper_table1() -> pd.DataFrame:
    """The paper's Table 1 (``rgbdvs/resources/paper_table1.csv``); "±" columns kept as text."""
    with resources.files("rgbdvs").joinpath("resources/paper_table1.csv").open() as f:
        return pd.read_csv(f, dtype={"tm_pm": str, "depth_mae_pm": str, "seg_iou_pm": str})


def check_identity(table: pd.DataFrame, *, tolerance: float = IDENTITY_TOLERANCE) -> None:
    """TM = MAE + 1 − IoU in every row. TM is linear in per-sample values, so it holds exactly
    for means over samples and over seeds; raise if it does not."""
    gap = (table["tm"] - (table["depth_mae"] + 1 - table["seg_iou"])).abs()
    if (gap > tolerance).any():
        bad = table.loc[gap > tolerance, ["dataset", "model", "tm", "depth_mae", "seg_iou"]]
        raise AssertionError(f"TM ≠ MAE + 1 − IoU in rows:\n{bad}")


def most_timing_machine(runs: pd.Series) -> str:
    """Of ``runs`` (machine → runs it timed), the machine that timed the most (ties: the later name)."""
    return max(runs.index, key=lambda d: (int(runs[d]), d))


def _fps_cell(group: pd.DataFrame, reference: str | None) -> dict:
    """A row's FPS: the mean over its runs timed on ``reference`` (the table's machine), or, if
    none was, on the machine that timed most of them. FPS from different machines do not compare,
    so runs timed elsewhere stay out of the cell and are named in ``fps_elsewhere``."""
    if reference is None:  # results without fps_device: no machine recorded
        return {"fps": float(group["fps"].mean())}
    devices = group["fps_device"].astype(str)
    device = reference if (devices == reference).any() else most_timing_machine(devices.value_counts())
    cell = {"fps": float(group.loc[devices == device, "fps"].mean()), "fps_device": device,
            "fps_runs": int((devices == device).sum()), "fps_elsewhere": None}
    others = group[devices != device].groupby(devices[devices != device], sort=True)["fps"]
    if len(others):
        cell["fps_elsewhere"] = "; ".join(f"{len(fps)} run{'s' * (len(fps) > 1)} at {fps.mean():.1f} FPS on {d}"
                                          for d, fps in others)
    return cell


FPS_ONE_MACHINE = "fps_one_machine.csv"  # benchmarks/benchmark_committed_fps.py's table, under results/<scale>/


def one_machine_fps(directory: str | Path) -> pd.DataFrame | None:
    """The scale's one-machine FPS measurement (every committed run timed in one process on one
    machine), or None where the scale has none; raises if it lacks a column the claims read."""
    path = Path(directory) / FPS_ONE_MACHINE
    if not path.is_file():
        return None
    frame = pd.read_csv(path)
    missing = {"dataset", "model", "seed", "fps", "fps_device"} - set(frame)
    if missing:
        raise ValueError(f"{path}: lacks column(s) {sorted(missing)}; has {list(frame.columns)}")
    return frame


def with_fps(results: pd.DataFrame, fps: pd.DataFrame | None) -> pd.DataFrame:
    """``results`` (one row per run) with each run's ``fps`` and ``fps_device`` taken from ``fps``
    (one row per run: dataset, model, seed, fps, fps_device; e.g. ``one_machine_fps``)
    where it has the run; runs it lacks keep their own evaluation's, and Table 1 names their machine."""
    if fps is None:
        return results
    keys = ["dataset", "model", "seed"]
    timed = fps.set_index(keys)[["fps", "fps_device"]]
    out = results.copy()
    index = pd.MultiIndex.from_frame(out[keys])
    found = index.isin(timed.index)
    out.loc[found, "fps"] = timed.loc[index[found], "fps"].to_numpy()
    if "fps_device" not in out:
        out["fps_device"] = None
    out.loc[found, "fps_device"] = timed.loc[index[found], "fps_device"].to_numpy()
    return out


def table1(results: pd.DataFrame) -> pd.DataFrame:
    """Aggregate per-seed results into Table 1 rows (paper order), our values and the paper's."""
    missing = {"dataset", "model", "seed", *COLUMNS, *(f"{m}_var" for m in COLUMNS), "fps"} - set(results)
    if missing:
        raise ValueError(f"table1: results lack columns {sorted(missing)}")
    reference = most_timing_machine(results["fps_device"].astype(str).value_counts()) if "fps_device" in results else None
    rows = []
    for (dataset, model), group in results.groupby(["dataset", "model"], sort=False):
        row = {"dataset": dataset, "model": model, "n_seeds": int(group["seed"].nunique())}
        for ours, theirs in COLUMNS.items():
            row[theirs] = float(group[ours].mean())
            row[f"{theirs}_seed_std"] = float(group[ours].std(ddof=1)) if len(group) > 1 else float("nan")
            row[f"{theirs}_var"] = float(group[f"{ours}_var"].mean())
        row.update(_fps_cell(group, reference))
        rows.append(row)
    table = pd.DataFrame(rows)
    order = {(dataset_label(s), m): i for i, (s, m) in enumerate((s, m) for s in SETS for m in ARMS)}
    table = table.iloc[sorted(range(len(table)), key=lambda i: order.get((table.dataset[i], table.model[i]), len(order)))]
    paper = paper_table1().rename(columns=lambda c: c if c in ("dataset", "model") else f"paper_{c}")
    table = table.merge(paper, on=["dataset", "model"], how="left").reset_index(drop=True)
    check_identity(table)
    return table


def _pm(var: float) -> str:
    return "<0.001" if var < 0.0005 else f"{var:.3f}"


def _cell(row: pd.Series, col: str) -> str:
    text = f"{row[col]:.3f} ± {_pm(row[f'{col}_var'])}"
    if row["n_seeds"] > 1:
        text += f" (sd {row[f'{col}_seed_std']:.3f})"
    return text


def _paper_cell(row: pd.Series, col: str) -> str:
    if pd.isna(row.get(f"paper_{col}")):
        return "–"
    return f"{row[f'paper_{col}']:.3f} ± {row[f'paper_{col}_pm']}"


def to_markdown(table: pd.DataFrame, *, title: str = "Table 1: model performance on the test sets",
                fps_source: str | None = None) -> str:
    """The paper's layout: Dataset, Model, TM, MAE, IoU (each "mean ± variance"), FPS; ours and paper's.
    ``fps_source`` says where our FPS come from when every cell was timed in one measurement."""
    header = ["Dataset", "Model", "TM (ours)", "TM (paper)", "Depth MAE (ours)", "Depth MAE (paper)",
              "Segm. IoU (ours)", "Segm. IoU (paper)", "FPS (ours)", "FPS (paper)"]
    lines = [f"**{title}**", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    previous = None
    for _, row in table.iterrows():
        name = row["dataset"].replace("test_", "Test ")
        cells = [name if name != previous else "", row["model"]]
        previous = name
        for col in COLUMNS.values():
            cells += [_cell(row, col), _paper_cell(row, col)]
        paper_fps = row.get("paper_fps")
        cells += [f"{row['fps']:.0f}" if row["fps"] >= 10 else f"{row['fps']:.2g}",
                  "–" if pd.isna(paper_fps) else f"{paper_fps:.0f}"]
        lines.append("| " + " | ".join(cells) + " |")
    seeds = sorted(set(table["n_seeds"]))
    lines += ["", "± is the variance over per-sample test results (mean over seeds); "
              f"sd is the standard deviation of the test mean across seeds (seeds per row: {', '.join(map(str, seeds))}). "
              f"{OUR_FPS}, the paper's on an RTX 3090."]
    if fps_source is not None and "fps_runs" in table and table["fps_device"].nunique() == 1 \
            and table["fps_elsewhere"].isna().all():
        lines[-1] = lines[-1].replace(OUR_FPS, f"Our FPS: {fps_source}")
    elif "fps_runs" in table and (table["fps_device"].nunique() > 1 or table["fps_elsewhere"].notna().any()):
        lines[-1] = lines[-1].replace(f"{OUR_FPS}, the paper's", _fps_note(table) + "; the paper's are")
    return "\n".join(lines) + "\n"


def _fps_note(table: pd.DataFrame) -> str:
    """Which machine timed each FPS cell, and which runs were left out of it (timed elsewhere)."""
    name = {i: f"{r.model} ({r.dataset.replace('test_', 'test ')})" for i, r in table.iterrows()}
    # the machine table1 chose: the one with the most runs in cells (every run it timed is in one)
    reference = most_timing_machine(table.groupby("fps_device")["fps_runs"].sum())
    note = f"Our FPS compare only within one machine: a cell is the mean over the row's runs timed on {reference}"
    if (elsewhere := table["fps_device"] != reference).any():
        note += ", except " + "; ".join(f"{name[i]} on {table.at[i, 'fps_device']}" for i in table.index[elsewhere])
    if (left_out := table["fps_elsewhere"].notna()).any():
        note += ("; runs timed on other machines are left out of their cell: "
                 + "; ".join(f"{name[i]}: {table.at[i, 'fps_elsewhere']}" for i in table.index[left_out]))
    return note


def write_table1(results: pd.DataFrame, directory: str | Path, *, fps: pd.DataFrame | None = None,
                 fps_source: str | None = None) -> dict[str, Path]:
    """Write ``table1.csv`` and ``table1.md`` into ``directory``; return their paths. With ``fps``
    (one measurement of the runs, ``with_fps``) its FPS replace each run's own, and ``fps_source``
    names it in the note."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    table = table1(with_fps(results, fps))
    paths = {"csv": directory / "table1.csv", "md": directory / "table1.md"}
    write_text(paths["csv"], table.to_csv(index=False))
    write_text(paths["md"], to_markdown(table, fps_source=fps_source))
    return paths

"""Unfinished training runs handed from one machine to the next through git.

A converged run can outlast its machine (a preemptible cloud machine, a job's time limit), and a
fresh machine starts with an empty ``runs/``. ``save`` copies each unfinished run's resume state
(its ``last.pt``: weights, optimizer, schedule, log, RNG state and best weights so far) to
``results/<scale>/partial/<tag>/`` beside a copy of its log and ``partial.json`` (the run's key, the
file's sha256, and which machine trained which epochs). ``python -m rgbdvs save-partial``
(``rgbdvs.cli.save_partial``) runs ``save``; ``python -m rgbdvs train --partial DIR`` (the
workflow's train rule passes it) ``adopt``s a matching state where its ``--out`` has no ``last.pt``,
so ``rgbdvs.train`` resumes it: the run finishes as an uninterrupted one would on the same machine.
The commit moves the epoch segments into the finished run's manifest and deletes the partial folder.

The key is the committed run's (``committed.run_key``: its training settings without the device,
and the data's configuration): a state saved under other settings is not adopted (the run trains
from scratch, and says why).
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import time
from pathlib import Path
from typing import Any, Callable, Mapping

import pandas as pd

from rgbdvs import committed
from rgbdvs.fileio import atomic_write, write_text
from rgbdvs.runs import RunTag
from rgbdvs.scales import Scale

FORMAT = "rgbdvs-partial-run-2"
STATE, LOG, RECORD = "last.pt", "log.csv", "partial.json"


def saved_dir(out: Path, tag: RunTag) -> Path:
    """Where ``tag``'s saved state lives under a scale's results folder ``out`` (results/<scale>)."""
    return Path(out) / "partial" / str(tag)


def read_record(folder: Path) -> dict[str, Any] | None:
    """``folder``'s partial.json, None where it has none; one that cannot be read raises, naming it."""
    path = Path(folder) / RECORD
    if not path.exists():
        return None
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path} is unreadable ({exc})") from exc
    if not isinstance(record, dict):
        raise ValueError(f"{path} is not a partial-run record (a JSON {type(record).__name__})")
    return record


def run_segments(run_dir: Path, epochs: int, machine: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Which machine trained which epochs of the run in ``run_dir``: the segments of the partial
    state it was adopted from (if any), then ``machine``'s (``committed.committed_on``), up to ``epochs``."""
    earlier = (read_record(Path(run_dir)) or {}).get("segments", [])
    first = earlier[-1]["epochs"][1] + 1 if earlier else 1
    mine = {"epochs": [first, epochs], **machine, "saved": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    return [*earlier, mine] if epochs >= first else list(earlier)


def save_run(run_dir: Path, folder: Path, tag: RunTag, key: Mapping[str, Any],
             machine: Mapping[str, Any]) -> dict[str, Any]:
    """Copy the ``last.pt`` of ``run_dir`` to ``folder``; return the record written beside it.
    Safe beside the training process: ``last.pt`` is replaced atomically, and the bytes read once
    are the ones hashed, parsed and written."""
    from rgbdvs.checkpoint import safe_torch_load

    source = Path(run_dir) / STATE
    data = source.read_bytes()
    try:
        state = safe_torch_load(data, source, "resume state")
        log = state["log"]
    except Exception as exc:  # noqa: BLE001 - any unreadable state is named, not saved
        raise ValueError(f"partial.save: {source} is unreadable ({exc}); not saved") from exc
    folder = Path(folder)
    atomic_write(folder / STATE, lambda tmp: tmp.write_bytes(data))
    atomic_write(folder / LOG, lambda tmp: pd.DataFrame(log).to_csv(tmp, index=False))
    best = state.get("best") or {}
    record = {"format": FORMAT, "tag": str(tag), "epochs": len(log), "best_epoch": best.get("epoch"),
              "best_val_tm": best.get("val_tm"), "key_hash": committed.key_hash(key), "key": dict(key),
              "sha256": hashlib.sha256(data).hexdigest(), "size": len(data),
              "segments": run_segments(run_dir, len(log), machine)}
    write_text(folder / RECORD, json.dumps(record, indent=1, default=str))
    return record


def adopt(folder: Path, run_dir: Path, key: Mapping[str, Any], *, say: Callable[[str], Any] = print) -> bool:
    """Before training into ``run_dir``: where it has no ``last.pt`` and ``folder`` holds a saved
    state of ``key``, copy it (and its record) there. True when adopted; otherwise says why not."""
    from rgbdvs.checkpoint import safe_torch_load, sha256_of

    folder, run_dir = Path(folder), Path(run_dir)
    if (run_dir / STATE).exists():
        return False
    try:
        record = read_record(folder)
    except ValueError as exc:
        say(f"partial run {folder}: {exc}; training from scratch")
        return False
    if record is None:
        return False
    here = committed.key_hash(key)
    if record.get("key_hash") != here:
        fields = committed.key_differences(record.get("key"), json.loads(json.dumps(dict(key), default=str)))
        say(f"partial run {folder} was saved under another configuration ("
            + ("; ".join(fields[:4]) or f"key {record.get('key_hash')}, here {here}") + "); training from scratch")
        return False
    if not (folder / STATE).is_file() or sha256_of(folder / STATE) != record.get("sha256"):
        say(f"partial run {folder}: {folder / STATE} is missing or does not match {folder / RECORD}; "
            f"training from scratch")
        return False
    try:  # a sha256 guards against damage, not against a crafted file: read it as train() will
        safe_torch_load(folder / STATE, folder / STATE, "partial state")
    except ValueError as exc:
        say(f"partial run {folder}: {exc}; training from scratch")
        return False
    run_dir.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(folder / RECORD, run_dir / RECORD)
    atomic_write(run_dir / STATE, lambda tmp: shutil.copyfile(folder / STATE, tmp))  # last: train() resumes from it
    say(f"resuming from the partial run in {folder} (epoch {record['epochs']}, best {record.get('best_epoch')})")
    return True


def discard(folder: Path) -> None:
    """The run landed (or is retrained from scratch): its saved state is stale."""
    shutil.rmtree(folder, ignore_errors=True)


_RUN_FOLDER = re.compile(r"seed(\d+)-([0-9a-f]{8})")


def run_folder(runs: Path, scale: Scale, tag: RunTag, precision: str, *, fingerprint: str | None = None) -> Path:
    """Where the workflow trains ``tag`` (``runs/<scale>/train/<set>/<model>/seed<N>-<key8>``), named
    by its run key (``fingerprint``: of a given set's content): a run of other settings trains in
    another folder, and this one resumes there."""
    key8 = committed.key_hash(committed.run_key(scale, tag, precision, fingerprint=fingerprint))[:8]
    return Path(runs) / scale.name / "train" / tag.set / tag.model / f"seed{tag.seed}-{key8}"


def unfinished_runs(scale: Scale, precision: str, runs: Path) -> list[tuple[RunTag, Path]]:
    """The runs of ``scale`` that ``runs`` (the workflow's scratch folder) holds unfinished under
    the key they have now: a ``last.pt`` and no ``finished.json`` in
    ``runs/<scale>/train/<set>/<model>/seed<N>-<key8>``, ``key8`` their run key's."""
    from rgbdvs.cli.train import FINISHED
    from rgbdvs.constants import ARMS

    found = []
    for state in sorted(Path(runs, scale.name, "train").glob(f"*/*/seed*-*/{STATE}")):
        folder = state.parent
        match, set_name, model = _RUN_FOLDER.fullmatch(folder.name), folder.parent.parent.name, folder.parent.name
        if match is None or model not in ARMS or set_name not in ("A", "B") or (folder / FINISHED).exists():
            continue
        tag = RunTag(set_name, model, int(match.group(1)))
        if run_folder(runs, scale, tag, precision) == folder:
            found.append((tag, folder))
    return found


def save(scale: Scale, *, precision: str, device: str = "cpu", runs: str | Path = "runs",
         out: str | Path = "results", say: Callable[[str], Any] = print) -> list[Path]:
    """Save every unfinished run of ``scale`` that ``runs`` holds (``unfinished_runs``) and that is
    not committed, under ``out/<scale>/partial/<tag>/``. Reads no data."""
    saved = []
    for tag, run_dir in unfinished_runs(scale, precision, Path(runs)):
        results = Path(out) / scale.name
        key = committed.run_key(scale, tag, precision)
        if committed.check(results / "runs" / str(tag), key)[0] is not None:
            continue  # finished and committed: nothing to hand on
        machine = committed.committed_on(device, scale.precision_of(tag.model, precision))
        folder = saved_dir(results, tag)
        record = save_run(run_dir, folder, tag, key, machine)
        say(f"[partial] {tag}: epoch {record['epochs']} (best {record['best_epoch']}, "
            f"val TM {record['best_val_tm']}) saved to {folder} ({record['size'] / 2**20:.1f} MiB)")
        saved.append(folder)
    return saved

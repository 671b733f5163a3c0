"""Unfinished training runs handed from one machine to the next through git.

A converged run can outlast a working session, and a fresh machine starts with an empty
``runs/``. ``save`` copies each unfinished run's resume state (its ``last.pt``: weights, optimizer,
schedule, log, RNG state and best weights so far) to ``results/<scale>/partial/<tag>/`` beside a
copy of its log and ``partial.json`` (the key it was trained under, the file's sha256, and which
machine trained which epochs). When ``reproduce`` trains a run that has no ``last.pt`` under
``runs/``, ``adopt`` copies a matching partial state there first, so ``rgbdvs.train`` resumes
it: the run finishes as an uninterrupted one would on the same machine. ``commit_run`` moves the
epoch segments into the finished run's manifest and deletes the partial folder.

The key is the run's training settings (the device aside, as for committed runs) and the
content hash of its data set: a state saved against data that this machine generates
differently is not adopted (the run trains from scratch, and says why).
"""

from __future__ import annotations

import hashlib
import json
import shutil
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import pandas as pd

from rgbdvs.fileio import atomic_write, write_text
from rgbdvs.runs import ROOT, RunTag
from rgbdvs.scales import Scale

if TYPE_CHECKING:
    from rgbdvs.reproduce import Context

FORMAT = "rgbdvs-partial-run-1"
STATE, LOG, RECORD = "last.pt", "log.csv", "partial.json"


def saved_dir(out: Path, tag: RunTag) -> Path:
    """Where ``tag``'s saved state lives under a scale's results folder ``out`` (results/<scale>)."""
    return out / "partial" / str(tag)


def partial_dir(ctx: Context, tag: RunTag) -> Path:
    return saved_dir(ctx.plan.out, tag)


def partial_key(ctx: Context, tag: RunTag) -> dict[str, Any]:
    """What a saved state must have been trained with: the settings of a committed run's key
    (not the device) and the data's content, which its weights and RNG state continue from."""
    from rgbdvs.reproduce import portable_settings

    return {"train": portable_settings(ctx, tag), "data": ctx.hashes[f"data/{tag.set}"]}


def read_record(folder: Path) -> dict[str, Any] | None:
    """``folder``'s partial.json, None where it has none; one that cannot be read raises, naming it."""
    path = folder / RECORD
    if not path.exists():
        return None
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path} is unreadable ({exc})") from exc
    if not isinstance(record, dict):
        raise ValueError(f"{path} is not a partial-run record (a JSON {type(record).__name__})")
    return record


def run_segments(run_dir: Path, epochs: int, machine: dict[str, Any]) -> list[dict[str, Any]]:
    """Which machine trained which epochs of the run in ``run_dir``: the segments of the partial
    state it was adopted from (if any), then ``machine``'s (``committed.committed_on``), up to ``epochs``."""
    earlier = (read_record(Path(run_dir)) or {}).get("segments", [])
    first = earlier[-1]["epochs"][1] + 1 if earlier else 1
    mine = {"epochs": [first, epochs], **machine, "saved": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    return [*earlier, mine] if epochs >= first else list(earlier)


def segments(ctx: Context, tag: RunTag, epochs: int) -> list[dict[str, Any]]:
    """``run_segments`` of ``tag``'s folder under runs/, this machine's segment last."""
    from rgbdvs.reproduce import committed_on, train_dir

    return run_segments(train_dir(ctx, tag), epochs, committed_on(ctx, tag))


def save_run(ctx: Context, tag: RunTag) -> dict[str, Any]:
    """Copy ``tag``'s ``last.pt`` from runs/ to its partial folder; return the record written beside it.
    Safe beside the training process: ``last.pt`` is replaced atomically, and the bytes read once
    are the ones hashed, parsed and written."""
    from rgbdvs.checkpoint import safe_torch_load
    from rgbdvs.reproduce import train_dir

    source = train_dir(ctx, tag) / STATE
    data = source.read_bytes()
    try:
        state = safe_torch_load(data, source, "resume state")
        log = state["log"]
    except Exception as exc:  # noqa: BLE001 - any unreadable state is named, not saved
        raise ValueError(f"partial.save: {source} is unreadable ({exc}); not saved") from exc
    folder = partial_dir(ctx, tag)
    atomic_write(folder / STATE, lambda tmp: tmp.write_bytes(data))
    atomic_write(folder / LOG, lambda tmp: pd.DataFrame(log).to_csv(tmp, index=False))
    best = state.get("best") or {}
    key = partial_key(ctx, tag)
    record = {"format": FORMAT, "tag": str(tag), "epochs": len(log), "best_epoch": best.get("epoch"),
              "best_val_tm": best.get("val_tm"), "key_hash": _key_hash(key), "key": key,
              "sha256": hashlib.sha256(data).hexdigest(), "size": len(data), "segments": segments(ctx, tag, len(log))}
    write_text(folder / RECORD, json.dumps(record, indent=1, default=str))
    return record


def _key_hash(key: dict[str, Any]) -> str:
    from rgbdvs.reproduce import _hash  # as the committed runs' key_hash

    return _hash(key)


def adopt(ctx: Context, tag: RunTag) -> bool:
    """Before training ``tag``: where runs/ has no ``last.pt`` of it and a partial state of the
    same key is committed, copy it (and its record) into the run's folder. True when adopted."""
    from rgbdvs.checkpoint import safe_torch_load, sha256_of
    from rgbdvs.reproduce import _label, train_dir

    folder, run = partial_dir(ctx, tag), train_dir(ctx, tag)
    if (run / STATE).exists():
        return False
    try:
        record = read_record(folder)
    except ValueError as exc:
        ctx.say(f"partial run {folder}: {exc}; training {tag} from scratch")
        return False
    if record is None:
        return False
    here = _key_hash(partial_key(ctx, tag))
    if record.get("key_hash") != here:
        ctx.say(f"partial run {folder} was saved under another configuration or data "
                f"(key {record.get('key_hash')}, here {here}); training {tag} from scratch")
        return False
    if not (folder / STATE).is_file() or sha256_of(folder / STATE) != record.get("sha256"):
        ctx.say(f"partial run {folder}: {folder / STATE} is missing or does not match {folder / RECORD}; "
                f"training {tag} from scratch")
        return False
    try:  # a sha256 guards against damage, not against a crafted file: read it as train() will
        safe_torch_load(folder / STATE, folder / STATE, "partial state")
    except ValueError as exc:
        ctx.say(f"partial run {folder}: {exc}; training {tag} from scratch")
        return False
    run.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(folder / RECORD, run / RECORD)
    atomic_write(run / STATE, lambda tmp: shutil.copyfile(folder / STATE, tmp))  # last: train() resumes from it
    ctx.say(f"{_label('train', tag)}: resuming from the partial run in {folder} "
            f"(epoch {record['epochs']}, best {record.get('best_epoch')})")
    return True


def discard(ctx: Context, tag: RunTag) -> None:
    """The run landed (or is retrained from scratch): its partial state is stale."""
    shutil.rmtree(partial_dir(ctx, tag), ignore_errors=True)


def save(scale: str | Scale, tags: Sequence[RunTag] | None = None, *, precision: str = "fp32",
         device: str | None = None, runs: str | Path = ROOT / "runs", out: str | Path = ROOT / "results",
         say=print) -> list[Path]:
    """Save every unfinished run of ``scale`` (or of ``tags``) that runs/ holds: those with a
    ``last.pt`` and no committed finished form. Reads no data (the set's stamp gives its hash)."""
    from rgbdvs.reproduce import make_plan, read_committed, resume_context, train_dir
    from rgbdvs.splits import SETS

    plan = make_plan(scale, seeds=None, models=None, sets=SETS, device=device, out=out, runs=runs,
                     data_root=None, progress=False, precision=precision)
    saved = []
    for tag in tags if tags is not None else plan.run_list():
        ctx = resume_context(scale, tag, precision=precision, device=device, runs=runs, out=out)
        if ctx is None or not (train_dir(ctx, tag) / STATE).is_file():
            continue
        ctx.say = say
        if read_committed(ctx, tag) is not None:
            continue  # finished and committed: nothing to hand on
        record, folder = save_run(ctx, tag), partial_dir(ctx, tag)
        say(f"[partial] {tag}: epoch {record['epochs']} (best {record['best_epoch']}, "
            f"val TM {record['best_val_tm']}) saved to {folder} ({record['size'] / 2**20:.1f} MiB)")
        saved.append(folder)
    return saved


def add_parser(sub):
    from rgbdvs.scales import SCALES

    p = sub.add_parser("save-partial", help="save the unfinished runs of runs/ under results/<scale>/partial/ "
                                            "(commit them: a fresh clone resumes them)")
    p.add_argument("--scale", required=True, choices=list(SCALES))
    p.add_argument("--precision", choices=["fp32", "bf16"], default="fp32", help="the plan's, as given to reproduce")
    p.add_argument("--runs", default=str(ROOT / "runs"), help="checkpoints and data folder (default: runs/)")
    p.add_argument("--out", default=str(ROOT / "results"), help="results folder (default: results/)")
    p.add_argument("--device", default=None)
    return p


def run(args) -> int:
    saved = save(args.scale, precision=args.precision, device=args.device, runs=args.runs, out=args.out)
    if not saved:
        print(f"[partial] no unfinished run of scale {args.scale} ({args.precision}) under {args.runs}")
    return 0

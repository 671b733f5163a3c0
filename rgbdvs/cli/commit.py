"""``python -m rgbdvs commit``: store a trained and tested run small under results/<scale>/runs/<tag>/
(``rgbdvs.committed``) and publish its log and evaluation where the aggregates read them."""

from __future__ import annotations

import argparse
from pathlib import Path


def commit_run(scale, tag, *, run_dir: Path, eval_dir: Path, results: Path, precision: str, device: str,
               fingerprint: str | None = None) -> Path:
    """``committed.write`` of the run, then ``committed.publish``; returns the manifest's path.
    A run resumed from a state another machine saved (``partial.json`` in ``run_dir``) keeps which
    machine trained which epochs, and its saved state under ``results/partial/`` is deleted."""
    import pandas as pd

    from rgbdvs import committed
    from rgbdvs.partial import discard, read_record, run_segments, saved_dir

    run_dir, results = Path(run_dir), Path(results)
    precision = scale.precision_of(tag.model, precision)
    machine = committed.committed_on(device, precision)
    segments = (run_segments(run_dir, len(pd.read_csv(run_dir / "log.csv")), machine)
                if read_record(run_dir) is not None else None)
    folder = results / "runs" / str(tag)
    committed.write(folder, tag, run_dir=run_dir, eval_dir=Path(eval_dir),
                    key=committed.run_key(scale, tag, precision, fingerprint=fingerprint), committed_on=machine,
                    segments=segments)
    committed.publish(folder, tag, results)
    discard(saved_dir(results, tag))  # landed: a state saved on the way is stale
    return folder / committed.MANIFEST


def add_parser(sub) -> argparse.ArgumentParser:
    from rgbdvs.cli import add_run_arguments

    p = sub.add_parser("commit", help="store a finished run small under results/<scale>/runs/<tag>/")
    add_run_arguments(p, device_help="where it trained (recorded, in no key)")
    p.add_argument("--train-dir", required=True, help="its training folder (best.pt, log.csv)")
    p.add_argument("--eval-dir", required=True, help="its evaluation folder (python -m rgbdvs evaluate --out)")
    p.add_argument("--results", required=True, help="the scale's results folder, e.g. results/<scale>")
    p.add_argument("--data-key", metavar="FILE", default=None,
                   help="a given set's key (python -m rgbdvs data --given): the run's key is of its content")
    return p


def run(args: argparse.Namespace) -> int:
    import json

    from rgbdvs.runs import RunTag, stopping_note
    from rgbdvs.scales import get_scale

    tag = RunTag.parse(args.run)
    fingerprint = None
    if args.data_key is not None:
        key = json.loads(Path(args.data_key).read_text())
        if key.get("set") != tag.set or "fingerprint" not in key:
            raise ValueError(f"--data-key {args.data_key} is not a given set {tag.set}'s key (set {key.get('set')!r}, "
                             f"fingerprint {key.get('fingerprint')!r})")
        fingerprint = key["fingerprint"]
    path = commit_run(get_scale(args.scale), tag, run_dir=Path(args.train_dir), eval_dir=Path(args.eval_dir),
                      results=Path(args.results), precision=args.precision, device=args.device,
                      fingerprint=fingerprint)
    print(f"committed {args.run}: {path} ({stopping_note(json.loads(path.read_text()))})")
    return 0

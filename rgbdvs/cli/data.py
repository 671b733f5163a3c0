"""``python -m rgbdvs data``: one synthetic set of a scale, in the authors' layout."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def key_path(root: str | Path) -> Path:
    """``<root>.data_key.json``, written when the set is complete: beside the set, not in it, so that
    the set's files (and every hash of them) are those of the engine's (as ``data.journal_path``)."""
    root = Path(root)
    return root.parent / f"{root.name}.data_key.json"


def write_set(scale, set_name: str, root: Path, *, progress: bool = False) -> None:
    """``Scale.write_set``, then its key beside the set."""
    from rgbdvs.fileio import write_text

    key = scale.write_set(set_name, root, progress=progress)
    write_text(key_path(root), json.dumps(key, sort_keys=True, indent=1))


def add_parser(sub) -> argparse.ArgumentParser:
    from rgbdvs.scales import SCALES

    p = sub.add_parser("data", help="generate one synthetic set of a scale (resumable)")
    p.add_argument("--scale", required=True, choices=list(SCALES))
    p.add_argument("--set", required=True, choices=("A", "B"))
    p.add_argument("--out", required=True, help="the set's folder (e.g. runs/<scale>/data/<set>)")
    p.add_argument("--quiet", action="store_true")
    return p


def run(args: argparse.Namespace) -> int:
    from rgbdvs.scales import get_scale

    write_set(get_scale(args.scale), args.set, Path(args.out), progress=not args.quiet)
    return 0

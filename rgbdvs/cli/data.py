"""``python -m rgbdvs data``: one synthetic set of a scale, in the authors' layout; or, with
``--given ROOT``, one set of a dataset in that layout checked and keyed by its content."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def key_path(root: str | Path) -> Path:
    """``<root>.data_key.json``, written when the set is complete: beside the set, not in it, so that
    the set's files (and every hash of them) are those of the engine's (as ``data.journal_path``)."""
    root = Path(root)
    return root.parent / f"{root.name}.data_key.json"


def write_key(root: Path, key: dict) -> None:
    """The set's key, as the workflow's data rule leaves it (``key_path``)."""
    from rgbdvs.fileio import write_text

    write_text(key_path(root), json.dumps(key, sort_keys=True, indent=1))


def write_set(scale, set_name: str, root: Path, *, progress: bool = False) -> None:
    """``Scale.write_set``, then its key beside the set."""
    write_key(root, scale.write_set(set_name, root, progress=progress))


def check_given(scale, set_name: str, root: Path, out: Path, *, cache_dir: Path | None = None) -> dict:
    """Every file of set ``set_name`` of the dataset at ``root`` checked (all problems at once, each
    naming its file), then its key (``committed.data_key`` of its content fingerprint; file digests
    cached in ``cache_dir``) written beside ``out``, as a generated set's is; returns the key."""
    from rgbdvs.committed import data_key
    from rgbdvs.validate import fingerprint_dataset, raise_if_problems, validate_dataset

    raise_if_problems(validate_dataset(root, sets=(set_name,)), root=root)
    key = data_key(scale, set_name, fingerprint_dataset(root, sets=(set_name,), cache_dir=cache_dir))
    write_key(out, key)
    return key


def add_parser(sub) -> argparse.ArgumentParser:
    from rgbdvs.scales import SCALES

    p = sub.add_parser("data", help="generate one synthetic set of a scale (resumable)")
    p.add_argument("--scale", required=True, choices=list(SCALES))
    p.add_argument("--set", required=True, choices=("A", "B"))
    p.add_argument("--out", required=True, help="the set's folder (e.g. runs/<scale>/data/<set>); its key beside it")
    p.add_argument("--given", metavar="ROOT", default=None,
                   help="a dataset in the authors' layout: check its set and write its key (nothing generated)")
    p.add_argument("--fingerprints", metavar="DIR", default=None, help="--given: where its file digests are cached")
    p.add_argument("--quiet", action="store_true")
    return p


def run(args: argparse.Namespace) -> int:
    from rgbdvs.scales import get_scale

    if args.given is not None:
        check_given(get_scale(args.scale), args.set, Path(args.given), Path(args.out),
                    cache_dir=Path(args.fingerprints) if args.fingerprints else None)
        return 0
    write_set(get_scale(args.scale), args.set, Path(args.out), progress=not args.quiet)
    return 0

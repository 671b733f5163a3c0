"""``python -m rgbdvs data``: one synthetic set of a scale, in the authors' layout."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from rgbdvs.fileio import write_text

KEY_FILE = "data_key.json"


def write_scale_set(scale, set_name: str, root: Path, *, progress: bool = False) -> dict:
    """Generate set ``set_name`` of ``scale`` under ``root`` (resumable: verified samples are kept, a
    set of another configuration is replaced) and write ``root/data_key.json`` last."""
    from rgbdvs.committed import data_key
    from rgbdvs.data import journal_path, write_dataset
    import shutil

    root, key = Path(root), data_key(scale, set_name)
    marker = root / "reproduce_key.json"  # the key the set's samples were generated under
    if root.exists() and (not marker.is_file() or json.loads(marker.read_text()) != key):
        shutil.rmtree(root, ignore_errors=True)
        journal_path(root).unlink(missing_ok=True)
    root.mkdir(parents=True, exist_ok=True)
    write_text(marker, json.dumps(key, sort_keys=True))
    changed = key.get("degradation")
    write_dataset(root, set_name, sizes=dict(scale.sizes), seed=scale.data_seed, image_size=scale.image_size,
                  workers=scale.data_workers, progress=progress,
                  **({"dvs_source": scale.dvs_source} if scale.dvs_source != "linear" else {}),
                  **({"degradation": scale.generator_settings()} if changed else {}))
    write_text(root / KEY_FILE, json.dumps(key, sort_keys=True, indent=1))
    return key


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

    write_scale_set(get_scale(args.scale), args.set, Path(args.out), progress=not args.quiet)
    return 0

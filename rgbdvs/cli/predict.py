"""``python -m rgbdvs predict``: a checkpoint's depth and segmentation PNGs for a split of a dataset
in the authors' layout, or for a folder of unlabelled frames (``rgbdvs.predict``)."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("predict", help="depth and segmentation PNGs (and metrics) for a split of a dataset")
    p.add_argument("--checkpoint", required=True, help="rgbdvs best.pt/last.pt or the authors' model_weights.pth")
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--data", metavar="ROOT", help="dataset root in the authors' layout (split YAMLs, labels)")
    source.add_argument("--images", metavar="DIR", help="unlabelled frames: DIR/rgb_<s>/ and DIR/dvs_<s>/ PNGs, no YAML")
    p.add_argument("--split", default="test", choices=("train", "val", "test"))
    p.add_argument("--set", default="A", choices=("A", "B"))
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--device", default="cpu")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def _dataset(args: argparse.Namespace):
    from rgbdvs.constants import VIEW_SUFFIX, VIEWS
    from rgbdvs.data import AuthorsLayoutDataset, MissingDataFile
    from rgbdvs.predict import FrameFolder

    if args.images:
        return FrameFolder(args.images)
    try:
        return AuthorsLayoutDataset(args.data, (args.set, args.split))
    except MissingDataFile as exc:
        frames = Path(args.data) / f"rgb_{VIEW_SUFFIX[VIEWS[0]]}"
        if frames.is_dir():  # a folder of frames, not a dataset root
            raise MissingDataFile(exc.path, f"{exc.problem}; {args.data} holds frame folders (rgb_<s>/, dvs_<s>/): "
                                            f"predict them with --images {args.data}") from None
        raise


def run(args: argparse.Namespace) -> int:
    import sys

    from rgbdvs.device import check_device
    from rgbdvs.predict import load_any_checkpoint, predict, warn_if_not_committed_bytes

    check_device(args.device)  # "no CUDA device", not a checkpoint error
    model = load_any_checkpoint(args.checkpoint, device=args.device)
    if (warning := warn_if_not_committed_bytes(args.checkpoint)) is not None:
        print(warning, file=sys.stderr)
    dataset = _dataset(args)
    table = predict(model, dataset, args.out, device=args.device, progress=not args.quiet)
    if "tm" in table:
        print(f"{len(table)} samples: TM {table['tm'].mean():.4f}, MAE {table['mae'].mean():.4f}, "
              f"IoU {table['iou'].mean():.4f} -> {Path(args.out) / dataset.folder}")
    else:
        print(f"{len(table)} samples (no labels) -> {Path(args.out) / dataset.folder}")
    return 0

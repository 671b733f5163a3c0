"""``python -m rgbdvs evaluate``: a finished run's test metrics at batch size 1, and its FPS."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from rgbdvs.fileio import write_text


def evaluate_run(scale, tag, *, checkpoint: Path, data: Path, out: Path, precision: str, device: str,
                 progress: bool = False) -> None:
    """Test ``checkpoint`` (a full ``best.pt``) on the test split of ``data`` as the scale asks
    (``Scale.eval_samples``, FPS warm-up and repeats) and write the tables and ``fps.json`` to ``out``."""
    from rgbdvs.checkpoint import load_checkpoint, model_from_checkpoint
    from rgbdvs.data import AuthorsLayoutDataset
    from rgbdvs.evaluate import evaluate, measure_fps

    test_set = AuthorsLayoutDataset(Path(data), (tag.set, "test"))
    best = load_checkpoint(Path(checkpoint), map_location=device)
    model = model_from_checkpoint(best, device=device)
    precision = scale.precision_of(tag.model, precision)
    evaluation = evaluate(model, test_set, device=device, limit=scale.eval_samples, progress=progress,
                          precision=precision)
    fps = measure_fps(model, test_set[0], device=device, warmup=scale.fps_warmup, repeats=scale.fps_repeats,
                      precision=precision)
    out = Path(out)
    evaluation.save(out)
    write_text(out / "fps.json", json.dumps({**fps.to_dict(), "best_epoch": best["epoch"],
                                             "best_val_tm": best["val_tm"]}, indent=1))


def add_parser(sub) -> argparse.ArgumentParser:
    from rgbdvs.cli import add_run_arguments

    p = sub.add_parser("evaluate", help="test one finished run (metrics at batch size 1, FPS)")
    add_run_arguments(p)
    p.add_argument("--checkpoint", required=True, help="its best.pt")
    p.add_argument("--data", required=True, help="the set's folder in the authors' layout")
    p.add_argument("--out", required=True, help="folder for per_sample.csv, …, fps.json")
    p.add_argument("--quiet", action="store_true")
    return p


def run(args: argparse.Namespace) -> int:
    from rgbdvs.runs import RunTag
    from rgbdvs.scales import get_scale

    evaluate_run(get_scale(args.scale), RunTag.parse(args.run), checkpoint=Path(args.checkpoint),
                 data=Path(args.data), out=Path(args.out), precision=args.precision, device=args.device,
                 progress=not args.quiet)
    return 0

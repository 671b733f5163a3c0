"""``python -m rgbdvs ablate run|table``: one run's DVS ablation on its test set, stored per run
(``rgbdvs.analysis.ablation_outputs``), and the tables over every run, as the workflow runs them."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(sub) -> argparse.ArgumentParser:
    from rgbdvs.scales import SCALES

    p = sub.add_parser("ablate", help="one run's DVS ablation on its test set, or the tables over the runs")
    p.add_argument("action", choices=("run", "table"))
    p.add_argument("--scale", required=True, choices=list(SCALES))
    p.add_argument("--results", required=True, help="the scale's results folder (results/<scale>)")
    p.add_argument("--run", help="run: the run's tag")
    p.add_argument("--data", help="run: the set's folder in the authors' layout")
    p.add_argument("--runs", nargs="+", default=[], metavar="TAG", help="table: the runs it reads, in order")
    p.add_argument("--device", default="cpu")
    p.add_argument("--quiet", action="store_true")
    return p


def run(args: argparse.Namespace) -> int:
    from rgbdvs.analysis import ablation_outputs
    from rgbdvs.analysis.aggregate import CLAIMS_BOOT, CLAIMS_SEED
    from rgbdvs.runs import RunTag
    from rgbdvs.scales import get_scale

    scale, results = get_scale(args.scale), Path(args.results)
    if args.action == "run":
        if not args.run or not args.data:
            raise ValueError("ablate run: give --run and --data")
        from rgbdvs.analysis.ablation import ablate_dvs
        from rgbdvs.checkpoint import load_compact, model_from_checkpoint
        from rgbdvs.committed import COMPACT_NAME
        from rgbdvs.data import AuthorsLayoutDataset

        tag = RunTag.parse(args.run)
        model = model_from_checkpoint(load_compact(results / "runs" / str(tag) / COMPACT_NAME, map_location=args.device),
                                      device=args.device)
        test = AuthorsLayoutDataset(Path(args.data), (tag.set, "test"))
        result = ablate_dvs(model, test, seed=tag.seed, device=args.device, progress=not args.quiet,
                            limit=scale.eval_samples)
        ablation_outputs.save(result, results / "ablation" / str(tag))
        return 0
    tags = [RunTag.parse(t) for t in args.runs]
    by_tag = {tag: ablation_outputs.load(results / "ablation" / str(tag)) for tag in tags}
    ablation_outputs.write_tables(by_tag, results / "ablation.csv", results / "ablation_ci.csv",
                                  n_boot=CLAIMS_BOOT, seed=CLAIMS_SEED)
    return 0

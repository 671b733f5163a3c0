"""``python -m rgbdvs sweep set|score|pair|dark-pair|ablate|ablation``: the degradation sweep
beyond the paper (``rgbdvs.analysis.sweep_outputs``), one step per call, as the workflow's rules
run it."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

KEY_FILE = "sweep_key.json"


def add_parser(sub) -> argparse.ArgumentParser:
    from rgbdvs.analysis.sweep_outputs import SWEEP_PAIRS
    from rgbdvs.scales import SCALES

    p = sub.add_parser("sweep", help="the sweep: its test set, one run's scores, a pair's gaps, a dark pair")
    p.add_argument("action", choices=("set", "score", "pair", "dark-pair", "ablate", "ablation"))
    p.add_argument("--scale", required=True, choices=list(SCALES))
    p.add_argument("--set", required=True, choices=("A", "B"))
    p.add_argument("--sweep", help="set, score, ablate: the set's sweep test set folder (e.g. runs/<scale>/sweep/<set>)")
    p.add_argument("--results", help="score, pair, dark-pair, ablate, ablation: the scale's results folder (results/<scale>)")
    p.add_argument("--run", help="score, ablate: the run's tag")
    p.add_argument("--runs", nargs="+", default=[], metavar="TAG", help="pair, dark-pair, ablation: the runs it reads")
    p.add_argument("--ablations", help="ablate, ablation: the folder of the runs' sweep ablations "
                                       "(e.g. runs/<scale>/sweep/ablation; <tag>/ each)")
    p.add_argument("--model", choices=("A1", "A1-classmean"), help="ablation: the model ablated")
    p.add_argument("--pair", default="", choices=list(SWEEP_PAIRS), help="pair: '' (A1 − A0) or arms_ (the class-mean arms)")
    p.add_argument("--baseline-results", help="dark-pair: the baseline scale's results folder")
    p.add_argument("--precision", choices=["fp32", "bf16"], default="fp32")
    p.add_argument("--device", default="cpu")
    p.add_argument("--quiet", action="store_true")
    return p


def run(args: argparse.Namespace) -> int:
    from rgbdvs.analysis import sweep_outputs as sweep
    from rgbdvs.fileio import write_text
    from rgbdvs.runs import RunTag
    from rgbdvs.scales import get_scale

    scale = get_scale(args.scale)
    needs = {"set": ("sweep",), "score": ("sweep", "results", "run"), "pair": ("results",),
             "dark-pair": ("results", "baseline_results"), "ablate": ("sweep", "results", "run", "ablations"),
             "ablation": ("results", "ablations", "model")}[args.action]
    missing = [f"--{n.replace('_', '-')}" for n in needs if getattr(args, n) in (None, "")]
    if missing:
        raise ValueError(f"sweep {args.action}: give {', '.join(missing)}")
    if args.action == "set":
        sweep.write_sweep_set_of(scale, args.set, Path(args.sweep), progress=not args.quiet)
        write_text(Path(args.sweep) / KEY_FILE, json.dumps({"set": args.set, "n": scale.sweep_samples,
                                                            "seed": scale.data_seed, "image_size": scale.image_size}))
        return 0
    results = Path(args.results)
    if args.action in ("score", "ablate"):
        from rgbdvs.checkpoint import load_compact
        from rgbdvs.committed import COMPACT_NAME

        tag = RunTag.parse(args.run)
        if not (Path(args.sweep) / KEY_FILE).is_file():  # a forced rerun on a machine without the set
            sweep.write_sweep_set_of(scale, args.set, Path(args.sweep), progress=not args.quiet)
        checkpoint = load_compact(results / "runs" / str(tag) / COMPACT_NAME, map_location=args.device)
        if args.action == "ablate":
            sweep.ablate_run(checkpoint, Path(args.sweep), args.set, tag, Path(args.ablations) / str(tag),
                             device=args.device, progress=not args.quiet)
            return 0
        sweep.score_run(checkpoint, Path(args.sweep), args.set, results / "sweep" / "eval" / f"{tag}_per_sample.csv",
                        precision=scale.precision_of(tag.model, args.precision), device=args.device,
                        progress=not args.quiet)
        return 0
    tags = [RunTag.parse(t) for t in args.runs]
    if args.action == "ablation":
        sweep.write_ablation(Path(args.ablations), tags, args.set, args.model,
                             outputs=sweep.ablation_outputs(results / "sweep", args.set, args.model))
        return 0
    if args.action == "pair":
        model_a, model_b = sweep.SWEEP_PAIRS[args.pair]
        sweep.write_pair(results / "sweep" / "eval", tags, args.set, model_a=model_a, model_b=model_b,
                         outputs=sweep.pair_outputs(results / "sweep", args.set, args.pair))
    else:
        sweep.write_dark_pair(results / "sweep" / "eval", Path(args.baseline_results) / "sweep" / "eval", tags,
                              args.set, night_light=scale.generator_settings().night_light,
                              outputs=sweep.dark_pair_outputs(results / "sweep", args.set))
    return 0

"""``python -m rgbdvs save-partial``: the unfinished runs of a scratch folder saved under
results/<scale>/partial/ (``rgbdvs.partial.save``), for a fresh clone's train jobs to resume."""

from __future__ import annotations


def add_parser(sub):
    from rgbdvs.precision import PRECISIONS
    from rgbdvs.scales import SCALES

    p = sub.add_parser("save-partial", help="save the unfinished runs of runs/ under results/<scale>/partial/ "
                                            "(commit them: a fresh clone's workflow resumes them)")
    p.add_argument("--scale", required=True, choices=list(SCALES))
    p.add_argument("--precision", choices=list(PRECISIONS), default="fp32",
                   help="the workflow's for the scale (config/config.yaml: bf16 for converged)")
    p.add_argument("--runs", default="runs", help="the workflow's scratch folder (default: runs/)")
    p.add_argument("--out", default="results", help="results folder (default: results/)")
    p.add_argument("--device", default="cpu", help="where the runs trained (recorded, in no key)")
    return p


def run(args) -> int:
    from rgbdvs.partial import save
    from rgbdvs.scales import get_scale

    saved = save(get_scale(args.scale), precision=args.precision, device=args.device, runs=args.runs, out=args.out)
    if not saved:
        print(f"[partial] no unfinished run of scale {args.scale} ({args.precision}) under {args.runs}")
    return 0

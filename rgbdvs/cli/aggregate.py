"""``python -m rgbdvs aggregate NAME``: Table 1, Figure 3, Figure 4, the gaps or the claims of the
given runs of a scale (``rgbdvs.analysis.aggregate``), from its results folder."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(sub) -> argparse.ArgumentParser:
    from rgbdvs.analysis.aggregate import AGGREGATES
    from rgbdvs.scales import SCALES

    p = sub.add_parser("aggregate", help="one output over a scale's finished runs (table1, figure3, figure4, gaps, claims)")
    p.add_argument("name", choices=AGGREGATES)
    p.add_argument("--scale", required=True, choices=list(SCALES))
    p.add_argument("--results", required=True, help="the scale's results folder, e.g. results/<scale>")
    p.add_argument("--runs", required=True, nargs="+", metavar="TAG", help="the runs it covers, e.g. A_A0_seed0")
    p.add_argument("--data", nargs="*", default=[], metavar="SET=ROOT",
                   help="figure4: each set's folder in the authors' layout, e.g. A=runs/ci/data/A")
    p.add_argument("--device", default="cpu")
    return p


def run(args: argparse.Namespace) -> int:
    from rgbdvs.analysis import aggregate
    from rgbdvs.runs import RunTag
    from rgbdvs.scales import get_scale

    scale, results = get_scale(args.scale), Path(args.results)
    tags = [RunTag.parse(t) for t in args.runs]
    if args.name == "figure4":
        from rgbdvs.checkpoint import load_compact
        from rgbdvs.committed import COMPACT_NAME
        from rgbdvs.data import AuthorsLayoutDataset

        from rgbdvs.cli.data import key_path, write_set

        roots = dict(item.split("=", 1) for item in args.data)
        missing = sorted({t.set for t in tags} - set(roots))
        if missing:
            raise ValueError(f"aggregate figure4: no --data SET=ROOT for set(s) {', '.join(missing)}")
        for set_name in sorted({t.set for t in tags}):
            if not key_path(roots[set_name]).is_file():  # a forced redraw on a machine without the set
                write_set(scale, set_name, Path(roots[set_name]))
        aggregate.figure4(results, tags, dataset=lambda s: AuthorsLayoutDataset(Path(roots[s]), (s, "test")),
                          checkpoint=lambda tag: load_compact(results / "runs" / str(tag) / COMPACT_NAME,
                                                              map_location=args.device),
                          device=args.device)
    elif args.name == "claims":
        stops = {t: (c.early_stop_patience, c.max_epochs)
                 for t, c in ((t, scale.train_config(t.model, t.seed)) for t in tags)}
        aggregate.claims(results, tags, stops)
    else:
        getattr(aggregate, args.name)(results, tags)
    return 0

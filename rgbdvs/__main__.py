"""Command line: ``python -m rgbdvs <verb>``, the steps the workflow (workflow/Snakefile) runs
and ``predict``; ``snakemake --cores 2 ci`` runs a whole scale."""

from __future__ import annotations

import argparse
import sys

from rgbdvs.cli import ablate, aggregate, commit, data, evaluate, predict, save_partial, sweep, train

# verb → the module that builds its sub-parser (add_parser) and runs it (run)
VERBS = {"data": data, "train": train, "evaluate": evaluate, "commit": commit, "aggregate": aggregate,
         "sweep": sweep, "ablate": ablate, "predict": predict, "save-partial": save_partial}


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m rgbdvs", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    for module in VERBS.values():  # each module builds its sub-parser and runs it
        module.add_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    """Run one verb; the expected failures end as one message and an exit code, not a traceback:
    2 bad input (a file, a value, a device), 1 a write that failed."""
    args = parser().parse_args(sys.argv[1:] if argv is None else argv)
    try:
        return VERBS[args.command].run(args)
    except (ValueError, OSError) as exc:
        print(f"python -m rgbdvs {args.command}: {exc}", file=sys.stderr)
        return 2 if isinstance(exc, ValueError) else 1


if __name__ == "__main__":
    sys.exit(main())

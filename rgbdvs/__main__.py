"""Command line: ``python -m rgbdvs reproduce --scale ci``."""

from __future__ import annotations

import argparse
import sys

from rgbdvs import partial, predict
from rgbdvs.cli import ablate, aggregate, commit, data, evaluate, sweep, train
from rgbdvs.scales import ENV_VAR, SCALES

# verb → the module that builds its sub-parser (add_parser) and runs it (run)
VERBS = {"data": data, "train": train, "evaluate": evaluate, "commit": commit, "aggregate": aggregate,
         "sweep": sweep, "ablate": ablate, "predict": predict, "save-partial": partial}


def _names(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def parser() -> argparse.ArgumentParser:
    from rgbdvs.constants import ARMS, CLASSMEAN_ARMS, PAPER_MODELS
    from rgbdvs.reproduce import STAGES
    from rgbdvs.splits import SETS

    p = argparse.ArgumentParser(prog="python -m rgbdvs", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("reproduce", help="data, training, evaluation, Table 1, Figures 3 and 4")
    r.add_argument("--scale", choices=list(SCALES), default=None,
                   help=f"experiment scale (default: ${ENV_VAR}, else ci)")
    r.add_argument("--seeds", type=int, nargs="+", default=None, help="A0/A1 seeds (default: the scale's)")
    r.add_argument("--device", default=None, help="cpu or cuda (default: cuda when available)")
    r.add_argument("--out", default=None, help="results folder (default: results/)")
    r.add_argument("--runs", default=None, help="checkpoints and data folder (default: runs/)")
    r.add_argument("--data", default=None, metavar="ROOT",
                   help="train and test on an existing set in the authors' layout (e.g. their CARLA release) "
                        "instead of generating synthetic data")
    r.add_argument("--only", type=_names, default=None,
                   help=f"models, comma-separated, of {','.join(ARMS)} (default: {','.join(PAPER_MODELS)}, "
                        f"and {','.join(CLASSMEAN_ARMS)} where the scale trains those arms)")
    r.add_argument("--sets", type=_names, default=list(SETS), help="sets, comma-separated (default: A,B)")
    r.add_argument("--stages", type=_names, default=None,
                   help=f"stages, comma-separated, with what they need (default: all of {','.join(STAGES)})")
    r.add_argument("--force", nargs="?", const="all", default=None, metavar="STAGES",
                   help="ignore the stage cache: all stages, or the comma-separated ones (e.g. figure3,figure4) "
                        "after changing their code")
    r.add_argument("--precision", choices=["fp32", "bf16"], default="fp32",
                   help="fp32, or bf16 autocast (fast on CPUs with AMX/AVX512-BF16 and recent GPUs)")
    r.add_argument("--quiet", action="store_true", help="no progress bars or per-epoch lines (stage lines stay)")
    r.add_argument("--committed-only", action="store_true",
                   help="only the runs committed under results/<scale>/runs/ (of the given models, sets and "
                        "seeds): Table 1, figures, gaps and sweep of a scale in progress, training nothing")
    r.add_argument("--wait", action="store_true",
                   help="when another run holds the runs folder, wait for it instead of stopping")
    r.set_defaults(usage_error=r.error)  # argparse's exit with this subcommand's usage line

    for module in VERBS.values():  # each module builds its sub-parser and runs it
        module.add_parser(sub)
    return p


def _reproduce_arguments(args: argparse.Namespace) -> dict:
    """``reproduce.run``'s keyword arguments; a bad argument exits as a usage error saying what is allowed."""
    from rgbdvs import reproduce

    force = True if args.force == "all" else _names(args.force) if args.force is not None else False
    try:
        reproduce.check_arguments(seeds=args.seeds, models=args.only, sets=args.sets, stages=args.stages,
                                  force=force, device=args.device)
    except ValueError as exc:
        args.usage_error(str(exc))
    paths = {k: v for k, v in (("out", args.out), ("runs", args.runs), ("data_root", args.data)) if v is not None}
    return dict(seeds=args.seeds, models=args.only, sets=args.sets, stages=args.stages, device=args.device,
                precision=args.precision,
                force=force, progress=not args.quiet, wait=args.wait, committed_only=args.committed_only, **paths)


def _reported(command: str, run, args: argparse.Namespace) -> int:
    """``run(args)``, with the expected failures as one message and an exit code, not a traceback:
    3 another run holds the folder, 2 bad input (a file, a value, a device), 1 a write that failed."""
    from rgbdvs.locking import RunsLocked

    try:
        return run(args)
    except (RunsLocked, ValueError, OSError) as exc:
        print(f"python -m rgbdvs {command}: {exc}", file=sys.stderr)
        return 3 if isinstance(exc, RunsLocked) else 2 if isinstance(exc, ValueError) else 1


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = parser().parse_args(argv)
    if args.command in VERBS:
        return _reported(args.command, VERBS[args.command].run, args)
    if args.command == "reproduce":
        from rgbdvs import reproduce
        from rgbdvs.locking import RunsLocked
        from rgbdvs.validate import DatasetProblems

        kwargs = _reproduce_arguments(args)
        try:
            reproduce.run(args.scale, command=["python", "-m", "rgbdvs", *argv], **kwargs)
        except reproduce.PlanError as exc:
            args.usage_error(str(exc))
        except (RunsLocked, DatasetProblems, reproduce.CommittedRunError) as exc:  # expected: the message, no traceback
            print(f"python -m rgbdvs reproduce: {exc}", file=sys.stderr)
            return 3 if isinstance(exc, RunsLocked) else 2
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Short trainings of W-Net under a few recipes on one set, to pick one by validation TM.

The W-Net paper's recipe (Adam at a constant 1e-4, batch 2, from scratch here) leaves the
converged scale's W-Net far from fitting its training set (training TM at its best epoch
0.36-0.39 against A1's 0.095-0.099). Each candidate below trains W-Net at the scale's width for at
most ``--epochs`` epochs on the set's training split and is scored on its validation split; the
one with the lowest best validation TM is the recipe to train to the paper's stopping rule.

    python scripts/wnet_recipe_search.py --data runs/converged/data/A --set A --out runs/wnet_recipes
    python scripts/wnet_recipe_search.py ... --plan    # the candidates and the time estimate only
    python scripts/wnet_recipe_search.py ... --only sgd0.1-plateau-b16 \
        --reference wnet-paper results/converged/runs/A_W-Net_seed0/log.csv   # a recipe already trained
    python scripts/wnet_recipe_search.py ... --only --reference NAME LOG ...   # summarise logs only

Each candidate's folder is an ordinary run folder (``log.csv``, ``last.pt``), so an interrupted
search resumes where it stopped; ``summary.csv`` in ``--out`` lists every candidate's best epoch,
its validation TM and its training TM at that epoch.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

from rgbdvs.data import AuthorsLayoutDataset
from rgbdvs.scales import get_scale
from rgbdvs.train import WNET_RECIPES, TrainConfig, train

# name → overrides of TrainConfig.for_wnet; "plateau" halves the lr after 5 epochs without a
# better validation TM, as the A0/A1 recipe does. The one chosen is the package's "sgd" recipe.
# "model_options" add to the scale's width: the "floor" candidates keep the scaled decoder's last
# steps at least that wide (MultiViewWNet's min_channels; at width 0.125 they are 4 and 2 channels).
CANDIDATES: dict[str, dict] = {
    "wnet-paper": WNET_RECIPES["paper"],
    "sgd0.1-plateau-b16": WNET_RECIPES["sgd"],
    "adam1e-3-plateau-b8": dict(lr=1e-3, plateau=True, batch_size=8),
    "adam1e-3-plateau-b16": dict(lr=1e-3, plateau=True, batch_size=16),
    "sgd0.1-plateau-b16-floor8": dict(WNET_RECIPES["sgd"], model_options={"min_channels": 8}),
    "sgd0.1-plateau-b16-floor16": dict(WNET_RECIPES["sgd"], model_options={"min_channels": 16}),
    "sgd0.1-plateau-b16-paperloss": dict(WNET_RECIPES["sgd"], loss="paper"),
    "sgd0.1-plateau-b16-zeroinit": dict(WNET_RECIPES["sgd"], model_options={"zero_init_residual": True}),
    "sgd0.01-plateau-b16": dict(WNET_RECIPES["sgd"], lr=0.01),
    "sgd0.1-plateau-b16-zerohead": WNET_RECIPES["sgd-zerohead"],
}


def candidate_config(name: str, *, width: float, seed: int, epochs: int, precision: str) -> TrainConfig:
    if name not in CANDIDATES:
        raise KeyError(f"wnet_recipe_search: no candidate {name!r}; have {sorted(CANDIDATES)}")
    overrides = dict(CANDIDATES[name])
    model_options = {"width": width, **overrides.pop("model_options", {})}
    return TrainConfig.for_wnet(model_options=model_options, seed=seed, max_epochs=epochs,
                                precision=precision, **overrides)


def summarise(log: pd.DataFrame) -> dict:
    """The best epoch by validation TM, that TM and the training TM of the same epoch."""
    best = log.loc[log["val_tm"].idxmin()]
    return {"epochs": int(log["epoch"].max()), "best_epoch": int(best["epoch"]),
            "best_val_tm": float(best["val_tm"]), "train_tm_at_best": float(best["train_tm"]),
            "seconds_per_epoch": float(log["seconds"].median())}


def read_log(path: Path, epochs: int) -> pd.DataFrame:
    """The first ``epochs`` rows of a run's ``log.csv``; a missing file or too few epochs is an error naming it."""
    if not path.is_file():
        raise FileNotFoundError(f"wnet_recipe_search: no log {path}")
    log = pd.read_csv(path)
    if len(log) < epochs:
        raise ValueError(f"wnet_recipe_search: {path} has {len(log)} epochs, fewer than --epochs {epochs}")
    return log.head(epochs)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", required=True, type=Path, help="a set in the authors' layout")
    p.add_argument("--set", default="A", choices=("A", "B"))
    p.add_argument("--scale", default="converged", help="its W-Net width")
    p.add_argument("--epochs", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--precision", default="fp32", choices=("fp32", "bf16"))
    p.add_argument("--only", nargs="*", default=list(CANDIDATES),
                   help="candidate names (none: summarise the --reference logs only)")
    p.add_argument("--seconds-per-epoch", type=float, default=100.0,
                   help="for the plan: a W-Net epoch's time here (the committed batch-2 run: ~100 s)")
    p.add_argument("--reference", nargs=2, action="append", default=[], metavar=("NAME", "LOG"),
                   help="a candidate already trained (e.g. the committed W-Net run's log.csv): summarised from "
                        "its first --epochs epochs instead of trained again")
    p.add_argument("--plan", action="store_true", help="print the candidates and the time estimate, train nothing")
    p.add_argument("--out", required=True, type=Path)
    args = p.parse_args(argv)
    if args.epochs < 1:
        p.error(f"--epochs must be ≥ 1, got {args.epochs}")
    width = get_scale(args.scale).wnet_width
    configs = {name: candidate_config(name, width=width, seed=args.seed, epochs=args.epochs,
                                      precision=args.precision) for name in args.only}
    hours = len(configs) * args.epochs * args.seconds_per_epoch / 3600
    print(f"[wnet-recipes] {len(configs)} candidates × {args.epochs} epochs at ~{args.seconds_per_epoch:g} s: "
          f"about {hours:.1f} h", flush=True)
    for name, config in configs.items():
        print(f"  {name}: {config.optimizer} lr {config.lr:g}, batch {config.batch_size}, "
              f"plateau {config.plateau}, model {config.model_options}", flush=True)
    if args.plan:
        return 0
    rows = [{"candidate": name, **summarise(read_log(Path(log), args.epochs))} for name, log in args.reference]
    args.out.mkdir(parents=True, exist_ok=True)
    pd.DataFrame(rows).to_csv(args.out / "summary.csv", index=False)  # then after each candidate: resumable
    if configs:
        train_set = AuthorsLayoutDataset(args.data, (args.set, "train"))
        val_set = AuthorsLayoutDataset(args.data, (args.set, "val"))
    for name, config in configs.items():
        result = train(config, train_set, val_set, args.out / name)
        rows.append({"candidate": name, **summarise(result.log)})
        pd.DataFrame(rows).to_csv(args.out / "summary.csv", index=False)
    summary = pd.DataFrame(rows).sort_values("best_val_tm")
    print(summary.to_string(index=False))
    print(f"[wnet-recipes] chosen: {summary.iloc[0]['candidate']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

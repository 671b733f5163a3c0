"""How many output channels of each W-Net U-Net's last decoder step are alive on a set's samples.

The last decoder step runs at full resolution and its ReLU maps are all the 3×3 head sees. A channel
that is zero on (nearly) every pixel of every sample is dead: it passes no gradient, so it stays dead,
and the head has one map fewer to draw depth or segmentation from. A W-Net U-Net with all of them dead
predicts one value per pixel position whatever the image.

    python scripts/wnet_dead_units.py results/converged/runs/A_W-Net-sgd_seed0/best.compact.pt \
        --data runs/converged/data/A --set A --split train

prints one row per view and U-Net: channels, alive channels, and each channel's share of positive
activations (a channel is alive when that share is at least ``--alive``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd
import torch
from torch import nn

from rgbdvs.data import AuthorsLayoutDataset
from rgbdvs.models.wnet import MultiViewWNet
from rgbdvs.predict import load_any_checkpoint

PARTS = ("seg_net", "depth_net")


def active_shares(model: MultiViewWNet, rgb: torch.Tensor) -> dict[tuple[str, str], torch.Tensor]:
    """Each (view, U-Net)'s share of positive activations per channel of its last decoder step, over
    the batch ``rgb`` (B, V, 3, H, W) and every pixel."""
    if not isinstance(model, MultiViewWNet):
        raise TypeError(f"wnet_dead_units: a W-Net checkpoint is needed, got {type(model).__name__}")
    outputs: dict[tuple[str, str], torch.Tensor] = {}
    hooks = []
    for view, net in model.nets.items():
        for part in PARTS:
            def keep(_module: nn.Module, _inputs, output: torch.Tensor, key=(view, part)) -> None:
                outputs[key] = output
            hooks.append(getattr(net, part).decoder[-1].register_forward_hook(keep))
    try:
        model.eval()
        with torch.no_grad():
            model({"rgb": rgb})
    finally:
        for hook in hooks:
            hook.remove()
    return {key: (out > 0).float().mean(dim=(0, 2, 3)) for key, out in outputs.items()}  # (C,) each


def table(shares: dict[tuple[str, str], torch.Tensor], *, alive: float) -> pd.DataFrame:
    rows = [{"view": view, "unet": part.removesuffix("_net"), "channels": len(share),
             "alive": int((share >= alive).sum()), "active_share": " ".join(f"{v:.2f}" for v in share.tolist())}
            for (view, part), share in shares.items()]
    return pd.DataFrame(rows)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoint", type=Path, help="a W-Net checkpoint (best.pt, last.pt or best.compact.pt)")
    p.add_argument("--data", required=True, type=Path, help="a set in the authors' layout")
    p.add_argument("--set", default="A", choices=("A", "B"))
    p.add_argument("--split", default="train", choices=("train", "val", "test"))
    p.add_argument("--samples", type=int, default=16, help="the first N samples of the split")
    p.add_argument("--alive", type=float, default=0.01, help="least share of positive activations of a live channel")
    args = p.parse_args(argv)
    if args.samples < 1:
        p.error(f"--samples must be ≥ 1, got {args.samples}")
    model = load_any_checkpoint(args.checkpoint)
    dataset = AuthorsLayoutDataset(args.data, (args.set, args.split))
    rgb = torch.stack([dataset[i]["rgb"] for i in range(min(args.samples, len(dataset)))])
    frame = table(active_shares(model, rgb), alive=args.alive)
    print(frame.to_string(index=False))
    print(f"[dead-units] {args.checkpoint}: {int(frame['alive'].sum())} of {int(frame['channels'].sum())} "
          f"last-step channels alive on {len(rgb)} {args.split} samples")
    return 0


if __name__ == "__main__":
    sys.exit(main())

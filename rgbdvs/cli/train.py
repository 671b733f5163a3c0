"""``python -m rgbdvs train``: one training run from the command line, with ``rgbdvs.train.train``
and the scale's configuration of the run (``Scale.train_config``, as the workflow trains it); under ``torchrun --nproc_per_node N`` the same run on N processes
(``rgbdvs.distributed``; ``--batch-size`` stays the global batch).

Data: ``--data ROOT`` (authors' layout, set A or B) or synthetic samples sized by ``--scale``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from rgbdvs.fileio import write_text

__all__ = ["add_parser", "run", "CastDataset", "FINISHED"]
FINISHED = "finished.json"  # what a finished run's folder holds besides best.pt, log.csv and last.pt

DTYPES = {"float32": torch.float32, "float64": torch.float64}


class CastDataset(torch.utils.data.Dataset):
    """Float tensors of a dataset's samples in another dtype (``--dtype float64``, the authors')."""

    def __init__(self, dataset, dtype: torch.dtype) -> None:
        self.dataset, self.dtype = dataset, dtype

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, i: int):
        return {k: v.to(self.dtype) if torch.is_tensor(v) and v.is_floating_point() else v
                for k, v in self.dataset[i].items()}


def add_parser(sub) -> argparse.ArgumentParser:
    from rgbdvs.scales import SCALES

    p = sub.add_parser("train", help="one training run (torchrun-aware)")
    from rgbdvs.constants import ARMS

    p.add_argument("--model", default="A1", choices=ARMS)
    p.add_argument("--set", default="A", choices=("A", "B"))
    p.add_argument("--scale", default="ci", choices=list(SCALES), help="sizes, epochs and batch of a named scale")
    p.add_argument("--data", default=None, metavar="ROOT", help="dataset in the authors' layout (else synthetic)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--epochs", type=int, default=None, help="epoch cap (default: the scale's; 0 = early stopping only)")
    p.add_argument("--batch-size", type=int, default=None, help="global batch (default: the scale's)")
    p.add_argument("--lr", type=float, default=None)
    p.add_argument("--loss", default=None, choices=("paper", "paper_classmean", "code"),
                   help="default: the model's (paper; paper_classmean for the class-mean arms)")
    p.add_argument("--dtype", default="float32", choices=list(DTYPES),
                   help="parameter dtype (float64 as the authors' code)")
    p.add_argument("--precision", default="fp32", choices=("fp32", "bf16"),
                   help="bf16: autocast (AMX on CPU, tensor cores on CUDA) with float32 weights and losses")
    p.add_argument("--device", default=None, help="cpu or cuda (default: cuda when available)")
    p.add_argument("--workers", type=int, default=None, help="DataLoader workers (default: the scale's)")
    p.add_argument("--sync-bn", action="store_true", help="multi-process: BatchNorm over the global batch")
    p.add_argument("--out", required=True, help="run folder (log.csv, last.pt, best.pt); an existing run resumes")
    p.add_argument("--partial", default=None, metavar="DIR",
                   help="a saved unfinished state of this run (results/<scale>/partial/<tag>: rgbdvs.partial), "
                        "resumed where --out holds no last.pt and its key is this run's")
    p.add_argument("--quiet", action="store_true")
    return p


def _data_root(args, scale, *, is_main: bool) -> Path:
    """``--data ROOT``, else the scale's synthetic set under runs/<scale>/data/<set> (generated
    once, resumable; rank 0 generates, the others wait)."""
    if args.data is not None:
        return Path(args.data)
    root = Path("runs") / scale.name / "data" / args.set
    if is_main:
        scale.write_set(args.set, root, progress=not args.quiet)
    if torch.distributed.is_initialized():
        torch.distributed.barrier()
    return root


def _checked_data(args, root: Path) -> dict[str, str]:
    """Every train and val file of ``--set`` checked up front (all problems at once, before any
    epoch), and what the run's config records of the data: the set and its content fingerprint."""
    from rgbdvs.validate import fingerprint_dataset, raise_if_problems, validate_dataset

    splits = ("train", "val")
    if args.data is not None:  # a set this verb generates is checked as data.write_dataset writes it
        raise_if_problems(validate_dataset(root, sets=(args.set,), splits=splits), root=root)
    return {"set": args.set, "fingerprint": fingerprint_dataset(root, sets=(args.set,), splits=splits,
                                                                cache_dir=Path(args.out))}


def _config(args, scale, device: str):
    """The run's TrainConfig: the scale's (``Scale.train_config``) with the options given; a bad
    number (batch 0, a NaN learning rate) is refused here, before any data."""
    import dataclasses

    config = scale.train_config(args.model, args.seed, precision=args.precision, device=device)
    changes = {"progress": not args.quiet}
    if args.epochs is not None:
        changes["max_epochs"] = None if args.epochs == 0 else args.epochs
    if args.batch_size is not None:
        changes["batch_size"] = args.batch_size
    if args.lr is not None:
        changes["lr"] = args.lr
    if args.loss is not None:
        changes["loss"] = args.loss
    if args.workers is not None:
        changes["num_workers"] = args.workers
    if DTYPES[args.dtype] is not torch.float32:
        changes["model_options"] = {**config.model_options, "dtype": DTYPES[args.dtype]}
    return dataclasses.replace(config, **changes)


def _adopt(args, scale, config, root: Path) -> None:
    """``--partial DIR``: resume from the saved state there (``partial.adopt``) where it is of this
    run's key (``committed.run_key``: the settings as given; the data: ``root`` holds the set the
    scale generates)."""
    from rgbdvs import committed, partial
    from rgbdvs.scales import written_key

    if written_key(root) != committed.data_key(scale, args.set):
        print(f"--partial {args.partial}: {root} is not set {args.set} as scale {scale.name} generates it "
              f"(saved states are of generated sets); not resumed from")
        return
    partial.adopt(Path(args.partial), Path(args.out), committed.key_of(committed.portable(config), scale, args.set))


def run(args: argparse.Namespace) -> int:
    from rgbdvs.data import AuthorsLayoutDataset
    from rgbdvs.distributed import init_from_env, train_distributed
    from rgbdvs.device import check_device
    from rgbdvs.scales import get_scale
    from rgbdvs.train import train

    check_device(args.device)  # "no CUDA device", before any work
    if args.epochs is not None and args.epochs < 0:
        raise ValueError(f"--epochs must be ≥ 0 (0: early stopping only), got {args.epochs}")
    scale = get_scale(args.scale)
    joined, device = init_from_env(args.device)
    is_main = not joined or torch.distributed.get_rank() == 0
    config = _config(args, scale, device)
    root = _data_root(args, scale, is_main=is_main)
    if args.partial is not None and is_main:
        _adopt(args, scale, config, root)
    if joined:
        torch.distributed.barrier()  # every rank reads the last.pt adopted or not
    config.data = _checked_data(args, root)
    dtype = DTYPES[args.dtype]
    train_set, val_set = (CastDataset(d, dtype) if dtype is not torch.float32 else d
                          for d in (AuthorsLayoutDataset(root, (args.set, split)) for split in ("train", "val")))
    if joined:
        result = train_distributed(config, train_set, val_set, Path(args.out), sync_batchnorm=args.sync_bn)
    else:
        result = train(config, train_set, val_set, Path(args.out))
    if is_main:
        print(f"{result.epochs} epochs ({result.stop_reason}); best epoch {result.best_epoch}, "
              f"val TM {result.best_val_tm:.4f} -> {result.best_checkpoint}")
        # written last: a folder with best.pt but no finished.json holds a run still to resume
        write_text(Path(args.out) / FINISHED, json.dumps({"epochs": result.epochs, "stop_reason": result.stop_reason,
                                                          "best_epoch": result.best_epoch,
                                                          "best_val_tm": result.best_val_tm}, indent=1))
    if joined:
        torch.distributed.destroy_process_group()
    return 0

"""Training loop of paper Sec. 3.3, resumable and deterministic.

The paper's schedule: SGD (lr 0.1, momentum 0.9, weight decay 1e-4), batch 16,
ReduceLROnPlateau on the validation total metric (TM; factor 0.5, patience 5, min lr 1e-5),
early stopping after 35 epochs without a better validation TM; the checkpoint with the best
validation TM is the one tested.

W-Net (``TrainConfig.for_wnet``), "the W-Net paper's configuration": Adam lr 1e-4 with a
constant learning rate, batch 2, MSE depth loss. Our choices, since the W-Net paper trained its
segmentation U-Net separately (and froze it): U-Net 1 is trained here jointly with BCE + Dice,
the loss our models use, and the run stops early on validation TM like ours. The 4 per-view
W-Nets are independent parameters in one module (``MultiViewWNet``); the optimised loss is the
*sum* of the 4 views' losses, so each network gets exactly the gradient of its own loss, and
Adam's per-parameter update makes each train exactly as if alone — except that the 4 share one
batch order, one dropout RNG stream and one stopping epoch (chosen by their mean validation TM).
``for_wnet("sgd")`` trains the same W-Net by the paper's SGD schedule at batch 16 instead, and
``for_wnet("sgd-zerohead")`` so with its depth heads starting at zero (``WNET_RECIPES``).

Every run writes into ``run_dir``: ``log.csv`` (one row per epoch), ``last.pt`` (everything
needed to resume, written atomically after each epoch) and ``best.pt`` (the best weights by
validation TM). ``train`` continues from ``last.pt`` when it exists; an interrupted run
finishes with the same weights and log (except ``seconds``) as an uninterrupted one.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import pandas as pd
import torch
from torch.utils.data import DataLoader, Dataset
from tqdm.auto import tqdm

from rgbdvs.batching import collate, model_inputs, to_device
from rgbdvs.checkpoint import build_checkpoint, load_checkpoint, model_from_config, save_checkpoint
from rgbdvs.constants import METRICS
from rgbdvs.fileio import atomic_write
from rgbdvs.losses import LOSSES, get_loss
from rgbdvs.rng import epoch_generator, rng_state, seed_everything, set_rng_state
from rgbdvs.precision import PRECISIONS, autocast, full_precision

LOSS_TASKS = ("seg", "depth", "total")
# Settings that may differ between an interrupted run and its continuation.
RESUMABLE_CHANGES = ("max_epochs", "device", "num_workers", "progress")


# W-Net's recipes, as changes to the W-Net paper's: "sgd" is A0/A1's optimiser and schedule at
# their batch, which fitted best in the recipe search (scripts/wnet_recipe_search.py); "sgd-zerohead"
# also starts each depth head at zero, without which the depth U-Nets' last maps die early on.
# A recipe's "model_options" add to the caller's.
_SGD = dict(optimizer="sgd", lr=0.1, momentum=0.9, weight_decay=1e-4, plateau=True, batch_size=16)
WNET_RECIPES: dict[str, dict[str, Any]] = {
    "paper": {},
    "sgd": _SGD,
    "sgd-zerohead": dict(_SGD, model_options={"zero_init_depth_head": True}),
}


@dataclass
class TrainConfig:
    model: str = "A1"  # "A0", "A1" or "W-Net" (rgbdvs.models.build_model)
    model_options: dict[str, Any] = field(default_factory=dict)  # e.g. {"width": 0.25} for W-Net
    seed: int = 0
    batch_size: int = 16
    val_batch_size: int | None = None  # None = batch_size
    optimizer: str = "sgd"  # "sgd" (paper) or "adam" (W-Net paper)
    lr: float = 0.1
    momentum: float = 0.9  # SGD only
    weight_decay: float = 1e-4  # Eq. 7, through the optimizer
    plateau: bool = True  # ReduceLROnPlateau on validation TM
    plateau_factor: float = 0.5
    plateau_patience: int = 5
    plateau_threshold: float = 1e-4  # torch's default relative threshold for "better"
    min_lr: float = 1e-5
    early_stop_patience: int = 35
    max_epochs: int | None = None  # None = until early stopping; a cap for reduced scales
    loss: str = "paper"  # "paper" | "code" (rgbdvs.losses conventions) | "wnet" (BCE+Dice, MSE)
    metric_reduction: str = "batch_mean"  # "batch_mean" (paper/authors) or "exact"
    device: str = "cpu"
    num_workers: int = 0
    deterministic: bool = True
    progress: bool = True  # tqdm bars and one line per epoch
    precision: str = "fp32"  # "fp32" | "bf16" (autocast; float32 weights, losses, metrics: rgbdvs.precision)
    # The data trained on, {"set": ..., "fingerprint": ...} (``train --data``/``--set``): a resumption on
    # other data is refused. None: not recorded (the workflow names each run folder by its key).
    data: dict[str, str] | None = None

    def __post_init__(self) -> None:
        self._check_numbers()
        if self.optimizer not in ("sgd", "adam"):
            raise ValueError(f"TrainConfig.optimizer must be 'sgd' or 'adam', got {self.optimizer!r}")
        if self.loss not in LOSSES:
            raise ValueError(f"TrainConfig.loss must be one of {tuple(LOSSES)}, got {self.loss!r}")
        if self.metric_reduction not in ("batch_mean", "exact"):
            raise ValueError(f"TrainConfig.metric_reduction must be 'batch_mean' or 'exact', got {self.metric_reduction!r}")
        if self.precision not in PRECISIONS:
            raise ValueError(f"TrainConfig.precision must be one of {PRECISIONS}, got {self.precision!r}")
        if self.max_epochs is not None and self.max_epochs < 1:
            raise ValueError(f"TrainConfig.max_epochs must be ≥ 1 or None, got {self.max_epochs}")

    def _check_numbers(self) -> None:
        """Refuse what would train nonsense (batch 0, a NaN learning rate) before any epoch runs."""
        for name in ("batch_size", "plateau_patience", "early_stop_patience"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"TrainConfig.{name} must be an integer ≥ 1, got {value!r}")
        if self.val_batch_size is not None and (not isinstance(self.val_batch_size, int) or self.val_batch_size < 1):
            raise ValueError(f"TrainConfig.val_batch_size must be an integer ≥ 1 or None, got {self.val_batch_size!r}")
        if isinstance(self.num_workers, bool) or not isinstance(self.num_workers, int) or self.num_workers < 0:
            raise ValueError(f"TrainConfig.num_workers must be an integer ≥ 0, got {self.num_workers!r}")
        positive = ("plateau_factor",)  # lr 0 is allowed: a run's initial weights (tests use it)
        for name in ("lr", "min_lr", *positive, "momentum", "weight_decay", "plateau_threshold"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"TrainConfig.{name} must be a finite number, got {value!r}")
            if value < 0 or (name in positive and value == 0):
                raise ValueError(f"TrainConfig.{name} must be {'> 0' if name in positive else '≥ 0'}, got {value!r}")
        if not self.momentum < 1 or not self.plateau_factor < 1:
            raise ValueError(f"TrainConfig.momentum and plateau_factor must be < 1, got {self.momentum!r}, "
                             f"{self.plateau_factor!r}")

    @classmethod
    def for_wnet(cls, recipe: str = "paper", **overrides: Any) -> "TrainConfig":
        """W-Net's configuration: the W-Net paper's (see the module docstring), or another of
        ``WNET_RECIPES`` over it; ``overrides`` last."""
        if recipe not in WNET_RECIPES:
            raise KeyError(f"TrainConfig.for_wnet: no recipe {recipe!r}; have {sorted(WNET_RECIPES)}")
        settings = dict(model="W-Net", optimizer="adam", lr=1e-4, weight_decay=0.0, batch_size=2,
                        plateau=False, loss="wnet")
        recipe_settings = dict(WNET_RECIPES[recipe])
        model_options = {**recipe_settings.pop("model_options", {}), **overrides.pop("model_options", {})}
        settings.update(recipe_settings, **overrides)
        return cls(**settings, model_options=model_options)

    def to_dict(self) -> dict[str, Any]:
        config = asdict(self)
        if config["data"] is None:  # absent, so that the keys of runs that record none stay as they were
            del config["data"]
        return config


@dataclass
class TrainResult:
    run_dir: Path
    best_checkpoint: Path
    last_checkpoint: Path
    log: pd.DataFrame
    best_epoch: int
    best_val_tm: float
    epochs: int  # epochs trained in all, across resumptions
    stop_reason: str  # "early_stop" or "max_epochs"


# --- schedule -------------------------------------------------------------------------------


class EarlyStopping:
    """Best-so-far tracking on a metric where lower is better; stop after ``patience`` epochs
    in a row without a strictly lower value."""

    def __init__(self, patience: int) -> None:
        self.patience = patience
        self.best = math.inf
        self.best_epoch = 0
        self.epochs_since_best = 0

    def step(self, value: float, epoch: int) -> bool:
        """Record one epoch's value; return whether it is a new best."""
        if value < self.best:
            self.best, self.best_epoch, self.epochs_since_best = value, epoch, 0
            return True
        self.epochs_since_best += 1
        return False

    def state_dict(self) -> dict[str, Any]:
        return dict(vars(self))

    def load_state_dict(self, state: dict[str, Any]) -> None:
        vars(self).update(state)


# how tables and ledgers name each ``stop_reason``
STOP_LABELS = {"early_stop": "early stop", "max_epochs": "epoch cap", "": "unfinished"}


def stop_reason(epochs_done: int, epochs_since_best: int, *, patience: int, max_epochs: int | None) -> str:
    """"early_stop" (``patience`` epochs in a row without a new best), else "max_epochs" (the cap
    reached), else "" to train another epoch. ``Schedule`` stops by it; ``runs.stopping_note`` reads
    a committed run's ending back with it."""
    if epochs_since_best >= patience:
        return "early_stop"
    if max_epochs is not None and epochs_done >= max_epochs:
        return "max_epochs"
    return ""


def make_optimizer(params, config: TrainConfig) -> torch.optim.Optimizer:
    if config.optimizer == "sgd":
        return torch.optim.SGD(params, lr=config.lr, momentum=config.momentum, weight_decay=config.weight_decay)
    return torch.optim.Adam(params, lr=config.lr, weight_decay=config.weight_decay)


def make_scheduler(optimizer: torch.optim.Optimizer, config: TrainConfig):
    """ReduceLROnPlateau as in the paper, or None when ``config.plateau`` is off."""
    if not config.plateau:
        return None
    return torch.optim.lr_scheduler.ReduceLROnPlateau(
        optimizer, mode="min", factor=config.plateau_factor, patience=config.plateau_patience,
        threshold=config.plateau_threshold, min_lr=config.min_lr,
    )


class Schedule:
    """What happens between epochs: the plateau learning-rate schedule and early stopping, both
    on validation TM, and the epoch cap. ``train`` uses exactly this object, so a scripted TM
    sequence tests the schedule without training (any optimizer will do)."""

    def __init__(self, optimizer: torch.optim.Optimizer, config: TrainConfig) -> None:
        self.optimizer = optimizer
        self.max_epochs = config.max_epochs
        self.scheduler = make_scheduler(optimizer, config)
        self.early = EarlyStopping(config.early_stop_patience)

    @property
    def lr(self) -> float:
        return self.optimizer.param_groups[0]["lr"]

    def step(self, val_tm: float, epoch: int) -> bool:
        """End of ``epoch``: update the lr and the early-stop state; return whether it is a new best."""
        if self.scheduler is not None:
            self.scheduler.step(val_tm)
        return self.early.step(val_tm, epoch)

    def stop_reason(self, epochs_done: int) -> str:
        """"early_stop", "max_epochs", or "" to train another epoch (``stop_reason``)."""
        return stop_reason(epochs_done, self.early.epochs_since_best, patience=self.early.patience,
                           max_epochs=self.max_epochs)

    def state_dict(self) -> dict[str, Any]:
        return {"scheduler": self.scheduler.state_dict() if self.scheduler is not None else None,
                "early_stopping": self.early.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if self.scheduler is not None:
            self.scheduler.load_state_dict(state["scheduler"])
        self.early.load_state_dict(state["early_stopping"])


# --- checks and checkpoints -----------------------------------------------------------------


def _check_finite_outputs(outputs: dict[str, torch.Tensor], *, epoch: int, batch_index: int, phase: str,
                          lr: float) -> None:
    """Before the losses: torch's BCE would otherwise stop a NaN with a range error that names none of these."""
    for name, value in outputs.items():
        finite = torch.isfinite(value.detach())
        if not bool(finite.all()):
            bad = int((~finite).sum())
            raise RuntimeError(
                f"non-finite model output {name!r} ({bad} of {value.numel()} values NaN or inf) in {phase} at "
                f"epoch {epoch}, batch {batch_index}, lr={lr:g}; stopping (the learning rate may be too high). "
                f"The last good state is in last.pt of the previous epoch.")


def _check_finite_losses(losses: dict[str, torch.Tensor], *, epoch: int, batch_index: int, phase: str,
                         lr: float) -> None:
    for name in LOSS_TASKS:
        value = float(losses[name].detach())
        if not math.isfinite(value):
            raise RuntimeError(
                f"non-finite {name} loss ({value}) in {phase} at epoch {epoch}, batch {batch_index}, "
                f"lr={lr:g}; stopping. The last good state is in last.pt of the previous epoch."
            )


def _config_mismatch(saved: dict[str, Any], config: TrainConfig) -> list[str]:
    now, defaults = config.to_dict(), {**TrainConfig().to_dict(), "data": None}
    # a field added after the checkpoint was written (e.g. precision) counts as its default
    return [f"{k}: saved {saved.get(k, defaults[k])!r}, now {now.get(k, defaults[k])!r}" for k in defaults
            if k not in RESUMABLE_CHANGES and saved.get(k, defaults[k]) != now.get(k, defaults[k])]


# --- the loop -------------------------------------------------------------------------------


def _run_epoch(model, loader, config: TrainConfig, *, epoch: int, lr: float, optimizer=None,
               device, parallel=None) -> dict[str, float]:
    """One pass over ``loader``; trains when an optimizer is given. Returns loss and metric means.
    ``lr``: the epoch's learning rate, for the messages of the non-finite checks."""
    from rgbdvs.metrics import MetricAccumulator

    training = optimizer is not None
    phase = "train" if training else "val"
    model.train(training)
    acc = MetricAccumulator(reduction=config.metric_reduction)
    loss_fn = get_loss(config.loss)
    bar = tqdm(loader, desc=f"epoch {epoch} {phase}", leave=False, disable=not config.progress)
    with torch.set_grad_enabled(training):
        for i, batch in enumerate(bar):
            batch = to_device(batch, device)
            with autocast(device, config.precision):
                if parallel is None:
                    outputs = model(model_inputs(batch))
                else:  # multi-process (rgbdvs.distributed): DDP forward, then the whole global batch
                    outputs, batch = parallel.gather(parallel.forward(model_inputs(batch)), batch)
            outputs = full_precision(outputs)  # losses and metrics never in bf16
            _check_finite_outputs(outputs, epoch=epoch, batch_index=i, phase=phase, lr=lr)
            losses = loss_fn(outputs, batch)
            _check_finite_losses(losses, epoch=epoch, batch_index=i, phase=phase, lr=lr)
            if training:
                optimizer.zero_grad(set_to_none=True)
                losses["total"].backward()
                optimizer.step()
            with torch.no_grad():
                acc.update({k: v.detach() for k, v in outputs.items()}, batch,
                           losses={k: losses[k].detach() for k in LOSS_TASKS})
    result = acc.compute()
    return {k: float(result[k]) for k in (*LOSS_TASKS, *METRICS)}


class _Run:
    """The state one training run carries from epoch to epoch, and what it writes after each."""

    def __init__(self, config: TrainConfig, run_dir: Path, device: torch.device, parallel: Any = None) -> None:
        self.config, self.run_dir, self.parallel = config, run_dir, parallel
        self.is_main = parallel is None or parallel.is_main  # only rank 0 writes
        self.last_path, self.best_path, self.log_path = run_dir / "last.pt", run_dir / "best.pt", run_dir / "log.csv"
        seed_everything(config.seed)
        self.model = model_from_config(config.to_dict(), device=device)
        self.optimizer = make_optimizer(self.model.parameters(), config)
        self.schedule = Schedule(self.optimizer, config)
        self.rows: list[dict[str, Any]] = []
        self.best: dict[str, Any] | None = None  # the best epoch's weights, also stored in last.pt

    def resume(self, device: torch.device) -> None:
        """Continue from ``last.pt`` when there is one (its config must match)."""
        if not self.last_path.exists():
            return
        ckpt = load_checkpoint(self.last_path, map_location=device)
        mismatch = _config_mismatch(ckpt["config"], self.config)
        if mismatch:
            raise ValueError(f"{self.last_path} was written by a different configuration; "
                             f"remove {self.run_dir} or use another run_dir. Differences: {'; '.join(mismatch)}")
        self.model.load_state_dict(ckpt["model"])
        self.optimizer.load_state_dict(ckpt["optimizer"])
        self.schedule.load_state_dict(ckpt["schedule"])
        self.rows = ckpt["log"]
        self.best = ckpt.get("best")  # None in a last.pt written before best weights were kept there
        set_rng_state(ckpt["rng"])
        self._restore_best()
        tqdm.write(f"resuming {self.run_dir} after epoch {len(self.rows)}")  # quiet too: a log says it resumed

    def _restore_best(self) -> None:
        """Rebuild a deleted (or unreadable) best.pt from the best weights kept in last.pt."""
        if self.best_path.is_file():
            try:
                load_checkpoint(self.best_path)
                return
            except ValueError:
                pass  # damaged: rebuilt below
        if self.best is None:
            raise FileNotFoundError(
                f"{self.best_path} is missing or unreadable and {self.last_path} does not keep the best weights "
                f"(an older run); retrain from scratch (remove {self.run_dir})")
        save_checkpoint({**self.best, "config": self.config.to_dict()}, self.best_path)
        if self.config.progress:
            tqdm.write(f"rebuilt {self.best_path} (epoch {self.best['epoch']}) from {self.last_path}")

    def end_epoch(self, row: dict[str, Any], *, improved: bool) -> None:
        """Record an epoch: best.pt when it improved, then last.pt and the log, each atomically."""
        self.rows.append(row)
        if not self.is_main:
            return
        config, epoch, val_tm = self.config.to_dict(), row["epoch"], row["val_tm"]
        if improved:
            # A copy: state_dict() holds the live tensors, which the next epoch changes.
            weights = {k: v.detach().clone() for k, v in self.model.state_dict().items()}
            self.best = {"model": weights, "epoch": int(epoch), "val_tm": float(val_tm)}
            save_checkpoint({**self.best, "config": config}, self.best_path)
        save_checkpoint(build_checkpoint(self.model, config, epoch=epoch, val_tm=val_tm,
                                         optimizer=self.optimizer.state_dict(), schedule=self.schedule.state_dict(),
                                         log=self.rows, rng=rng_state(), best=self.best), self.last_path)
        _write_log(self.rows, self.log_path)


def _deterministic(config: TrainConfig, device: torch.device) -> None:
    if config.deterministic:
        if device.type == "cuda":  # cuBLAS is deterministic only with a fixed workspace
            os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
        torch.use_deterministic_algorithms(True, warn_only=True)
        torch.backends.cudnn.benchmark = False


def _train_epoch(run: _Run, train_set: Dataset, val_loader: DataLoader, epoch: int, device: torch.device,
                 loader_kwargs: dict[str, Any]) -> tuple[dict[str, Any], bool]:
    """Train one epoch, validate, step the schedule; return the log row and whether it improved."""
    config, start, lr = run.config, time.perf_counter(), run.schedule.lr
    parallel = run.parallel
    if parallel is None:
        loader = DataLoader(train_set, batch_size=config.batch_size, shuffle=True,
                            generator=epoch_generator(config.seed, epoch), **loader_kwargs)
    else:  # the same global batches, sharded; per-rank RNG streams reseeded from (seed, epoch, rank)
        loader = parallel.loader(train_set, batch_size=config.batch_size, shuffle=True, epoch=epoch,
                                 seed=config.seed, **loader_kwargs)
        parallel.start_epoch(config.seed, epoch)
    train_stats = _run_epoch(run.model, loader, config, epoch=epoch, lr=lr, optimizer=run.optimizer,
                             device=device, parallel=parallel)
    with torch.no_grad():
        val_stats = _run_epoch(run.model, val_loader, config, epoch=epoch, lr=lr, device=device,
                             parallel=parallel)
    improved = run.schedule.step(val_stats["tm"], epoch)
    row = {"epoch": epoch, "lr": lr,
           **{f"train_{k}": v for k, v in train_stats.items()},
           **{f"val_{k}": v for k, v in val_stats.items()},
           "seconds": time.perf_counter() - start,
           "best": improved, "epochs_since_best": run.schedule.early.epochs_since_best}
    if config.progress:
        tqdm.write(f"epoch {epoch:3d}  lr {lr:.2e}  train TM {train_stats['tm']:.4f}  "
                   f"val TM {val_stats['tm']:.4f} (MAE {val_stats['mae']:.4f}, IoU {val_stats['iou']:.4f})"
                   f"{'  *best*' if improved else ''}")
    return row, improved


def train(
    config: TrainConfig,
    train_set: Dataset,
    val_set: Dataset,
    run_dir: str | Path,
    *,
    on_epoch_end: Callable[[dict[str, Any]], None] | None = None,
    parallel: Any = None,
) -> TrainResult:
    """Train ``config.model`` on ``train_set``, select by validation TM on ``val_set``.

    Continues from ``run_dir/last.pt`` if present (its config must match, except
    max_epochs/device/num_workers/progress). ``on_epoch_end(row)`` is called after each epoch's
    checkpoint is written (tests raise from it to simulate an interruption). ``parallel``: a
    ``rgbdvs.distributed.DistributedTraining`` (DDP model, sharded loaders, rank-0 writing).
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    device = torch.device(config.device)
    previous_determinism = torch.are_deterministic_algorithms_enabled()
    _deterministic(config, device)
    try:
        run = _Run(config, run_dir, device, parallel)
        run.resume(device)
        if parallel is not None:
            parallel.wrap(run.model)
        loader_kwargs = dict(collate_fn=collate, num_workers=config.num_workers, pin_memory=device.type == "cuda")
        val_batch = config.batch_size if config.val_batch_size is None else config.val_batch_size
        val_loader = (DataLoader(val_set, batch_size=val_batch, shuffle=False, **loader_kwargs) if parallel is None
                      else parallel.loader(val_set, batch_size=val_batch, shuffle=False, **loader_kwargs))
        epoch = len(run.rows)
        while not (stop_reason := run.schedule.stop_reason(epoch)):
            epoch += 1
            row, improved = _train_epoch(run, train_set, val_loader, epoch, device, loader_kwargs)
            run.end_epoch(row, improved=improved)
            if on_epoch_end is not None:
                on_epoch_end(row)
    finally:
        torch.use_deterministic_algorithms(previous_determinism)

    if not run.rows:
        raise RuntimeError(f"train: no epoch was run in {run_dir} (max_epochs={config.max_epochs})")
    if run.is_main:
        _write_log(run.rows, run.log_path)
    early = run.schedule.early
    return TrainResult(run_dir=run_dir, best_checkpoint=run.best_path, last_checkpoint=run.last_path,
                       log=pd.DataFrame(run.rows), best_epoch=early.best_epoch, best_val_tm=early.best,
                       epochs=len(run.rows), stop_reason=stop_reason)


def _write_log(rows: list[dict[str, Any]], path: Path) -> None:
    atomic_write(path, lambda tmp: pd.DataFrame(rows).to_csv(tmp, index=False))


def read_log(path: str | Path) -> pd.DataFrame:
    """A run's per-epoch log (``log.csv``) as a DataFrame."""
    return pd.read_csv(path)

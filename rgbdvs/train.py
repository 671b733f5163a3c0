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

Every run writes into ``run_dir``: ``log.csv`` (one row per epoch), ``last.pt`` (everything
needed to resume, written atomically after each epoch) and ``best.pt`` (the best weights by
validation TM). ``train`` continues from ``last.pt`` when it exists; an interrupted run
finishes with the same weights and log (except ``seconds``) as an uninterrupted one.
"""

from __future__ import annotations

import math
import os
import random
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pandas as pd
import torch
import torch.nn.functional as F
from torch.utils.data import DataLoader, Dataset
from tqdm.auto import tqdm

from rgbdvs.constants import MODALITY_CHANNELS
from rgbdvs.losses import bce_dice_loss, multitask_loss
from rgbdvs.precision import PRECISIONS, autocast

LOSS_TASKS = ("seg", "depth", "total")
METRICS = ("mae", "iou", "tm")
LOSSES = ("paper", "code", "wnet")
# Settings that may differ between an interrupted run and its continuation.
RESUMABLE_CHANGES = ("max_epochs", "device", "num_workers", "progress")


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

    def __post_init__(self) -> None:
        if self.optimizer not in ("sgd", "adam"):
            raise ValueError(f"TrainConfig.optimizer must be 'sgd' or 'adam', got {self.optimizer!r}")
        if self.loss not in LOSSES:
            raise ValueError(f"TrainConfig.loss must be one of {LOSSES}, got {self.loss!r}")
        if self.metric_reduction not in ("batch_mean", "exact"):
            raise ValueError(f"TrainConfig.metric_reduction must be 'batch_mean' or 'exact', got {self.metric_reduction!r}")
        if self.precision not in PRECISIONS:
            raise ValueError(f"TrainConfig.precision must be one of {PRECISIONS}, got {self.precision!r}")
        if self.max_epochs is not None and self.max_epochs < 1:
            raise ValueError(f"TrainConfig.max_epochs must be ≥ 1 or None, got {self.max_epochs}")

    @classmethod
    def for_wnet(cls, **overrides: Any) -> "TrainConfig":
        """The W-Net paper's configuration (see the module docstring)."""
        settings = dict(model="W-Net", optimizer="adam", lr=1e-4, weight_decay=0.0, batch_size=2,
                        plateau=False, loss="wnet")
        settings.update(overrides)
        return cls(**settings)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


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

    @property
    def should_stop(self) -> bool:
        return self.epochs_since_best >= self.patience

    def state_dict(self) -> dict[str, Any]:
        return dict(vars(self))

    def load_state_dict(self, state: dict[str, Any]) -> None:
        vars(self).update(state)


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
        """"early_stop", "max_epochs", or "" to train another epoch."""
        if self.early.should_stop:
            return "early_stop"
        if self.max_epochs is not None and epochs_done >= self.max_epochs:
            return "max_epochs"
        return ""

    def state_dict(self) -> dict[str, Any]:
        return {"scheduler": self.scheduler.state_dict() if self.scheduler is not None else None,
                "early_stopping": self.early.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if self.scheduler is not None:
            self.scheduler.load_state_dict(state["scheduler"])
        self.early.load_state_dict(state["early_stopping"])


# --- data -----------------------------------------------------------------------------------


def collate(samples: list[dict[str, Any]]) -> dict[str, Any]:
    """Stack the tensors of samples into a batch; ``meta`` becomes a dict of lists (None where a
    sample lacks a key: meta keys vary, e.g. only foggy samples have a visibility)."""
    batch: dict[str, Any] = {k: torch.stack([torch.as_tensor(s[k]) for s in samples]) for k in samples[0] if k != "meta"}
    keys = dict.fromkeys(k for s in samples for k in s.get("meta", {}))
    batch["meta"] = {k: [s.get("meta", {}).get(k) for s in samples] for k in keys}
    return batch


def to_device(batch: dict[str, Any], device: torch.device | str) -> dict[str, Any]:
    return {k: v.to(device, non_blocking=True) if torch.is_tensor(v) else v for k, v in batch.items()}


def model_inputs(batch: dict[str, Any]) -> dict[str, torch.Tensor]:
    """The modality entries of a batch: what every model takes."""
    return {k: batch[k] for k in MODALITY_CHANNELS if k in batch}


def epoch_generator(seed: int, epoch: int) -> torch.Generator:
    """The shuffling RNG of one epoch, a function of (seed, epoch) only: resuming needs no loader state."""
    g = torch.Generator()
    g.manual_seed(int(np.random.SeedSequence([seed, epoch]).generate_state(1, dtype=np.uint64)[0] >> 1))
    return g


# --- losses ---------------------------------------------------------------------------------


def wnet_loss(outputs: dict[str, torch.Tensor], batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """W-Net: BCE + Dice on U-Net 1, MSE on U-Net 2, per view. "seg" and "depth" are view
    means like our models'; "total" is the *sum* over views of each view's seg + depth loss,
    so that each of the 4 independent networks gets exactly the gradient of its own loss."""
    views = outputs["seg"].shape[1]
    seg = bce_dice_loss(outputs["seg"], batch["seg"])
    depth = F.mse_loss(outputs["depth"], batch["depth"], reduction="none").mean(dim=(0, 2, 3, 4)).mean()
    return {"seg": seg, "depth": depth, "total": views * (seg + depth)}


def compute_losses(outputs, batch, config: TrainConfig) -> dict[str, torch.Tensor]:
    if config.loss == "wnet":
        return wnet_loss(outputs, batch)
    return multitask_loss(outputs, batch, convention=config.loss)


def _check_finite(losses: dict[str, torch.Tensor], *, epoch: int, batch_index: int, phase: str, lr: float) -> None:
    for name in LOSS_TASKS:
        value = float(losses[name].detach())
        if not math.isfinite(value):
            raise RuntimeError(
                f"non-finite {name} loss ({value}) in {phase} at epoch {epoch}, batch {batch_index} "
                f"(lr {lr:g}); stopping. The last good state is in last.pt of the previous epoch."
            )


# --- checkpoints ----------------------------------------------------------------------------


def _atomic_save(obj: Any, path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)  # a crash mid-write never leaves a truncated checkpoint


def _rng_state() -> dict[str, Any]:
    state = {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _set_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


# Extra model names (e.g. tests' tiny stand-ins): name -> factory(**model_options) -> nn.Module.
CUSTOM_MODELS: dict[str, Callable[..., torch.nn.Module]] = {}


def build_from_config(config: TrainConfig, device: torch.device | str | None = None) -> torch.nn.Module:
    """The model a config names, from ``CUSTOM_MODELS`` or else ``rgbdvs.models.build_model``."""
    if config.model in CUSTOM_MODELS:
        return CUSTOM_MODELS[config.model](**config.model_options).to(device or "cpu")
    from rgbdvs.models import build_model  # imported late: the schedule needs no model code

    return build_model(config.model, device=device, **config.model_options)


def load_checkpoint_model(path: str | Path, *, device: str | torch.device = "cpu") -> torch.nn.Module:
    """The model saved in ``best.pt``/``last.pt``, in eval mode on ``device``."""
    ckpt = torch.load(path, map_location=device, weights_only=False)
    config = TrainConfig(**ckpt["config"])
    model = build_from_config(config, device=device)
    model.load_state_dict(ckpt["model"])
    return model.eval()


def _config_mismatch(saved: dict[str, Any], config: TrainConfig) -> list[str]:
    now = config.to_dict()
    return [f"{k}: saved {saved.get(k)!r}, now {now[k]!r}" for k in now
            if k not in RESUMABLE_CHANGES and saved.get(k) != now[k]]


# --- the loop -------------------------------------------------------------------------------


def _run_epoch(model, loader, config: TrainConfig, *, epoch: int, optimizer=None, device) -> dict[str, float]:
    """One pass over ``loader``; trains when an optimizer is given. Returns loss and metric means."""
    from rgbdvs.metrics import MetricAccumulator

    training = optimizer is not None
    phase = "train" if training else "val"
    model.train(training)
    acc = MetricAccumulator(reduction=config.metric_reduction)
    lr = optimizer.param_groups[0]["lr"] if training else float("nan")
    bar = tqdm(loader, desc=f"epoch {epoch} {phase}", leave=False, disable=not config.progress)
    with torch.set_grad_enabled(training):
        for i, batch in enumerate(bar):
            batch = to_device(batch, device)
            with autocast(device, config.precision):
                outputs = model(model_inputs(batch))
            outputs = {k: v.float() for k, v in outputs.items()}  # losses and metrics in float32
            losses = compute_losses(outputs, batch, config)
            _check_finite(losses, epoch=epoch, batch_index=i, phase=phase, lr=lr)
            if training:
                optimizer.zero_grad(set_to_none=True)
                losses["total"].backward()
                optimizer.step()
            with torch.no_grad():
                acc.update({k: v.detach() for k, v in outputs.items()}, batch,
                           losses={k: losses[k].detach() for k in LOSS_TASKS})
    result = acc.compute()
    return {k: float(result[k]) for k in (*LOSS_TASKS, *METRICS)}


def train(
    config: TrainConfig,
    train_set: Dataset,
    val_set: Dataset,
    run_dir: str | Path,
    *,
    on_epoch_end: Callable[[dict[str, Any]], None] | None = None,
) -> TrainResult:
    """Train ``config.model`` on ``train_set``, select by validation TM on ``val_set``.

    Continues from ``run_dir/last.pt`` if present (its config must match, except
    max_epochs/device/num_workers/progress). ``on_epoch_end(row)`` is called after each epoch's
    checkpoint is written (tests raise from it to simulate an interruption).
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    last_path, best_path, log_path = run_dir / "last.pt", run_dir / "best.pt", run_dir / "log.csv"
    device = torch.device(config.device)
    previous_determinism = torch.are_deterministic_algorithms_enabled()
    if config.deterministic:
        if device.type == "cuda":  # cuBLAS is deterministic only with a fixed workspace
            os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
        torch.use_deterministic_algorithms(True, warn_only=True)
        torch.backends.cudnn.benchmark = False

    try:
        seed_everything(config.seed)
        model = build_from_config(config, device=device)
        optimizer = make_optimizer(model.parameters(), config)
        schedule = Schedule(optimizer, config)
        rows: list[dict[str, Any]] = []
        if last_path.exists():
            ckpt = torch.load(last_path, map_location=device, weights_only=False)
            mismatch = _config_mismatch(ckpt["config"], config)
            if mismatch:
                raise ValueError(f"{last_path} was written by a different configuration; "
                                 f"remove {run_dir} or use another run_dir. Differences: {'; '.join(mismatch)}")
            model.load_state_dict(ckpt["model"])
            optimizer.load_state_dict(ckpt["optimizer"])
            schedule.load_state_dict(ckpt["schedule"])
            rows = ckpt["log"]
            _set_rng_state(ckpt["rng"])
            if config.progress:
                tqdm.write(f"resuming {run_dir} after epoch {len(rows)}")

        loader_kwargs = dict(collate_fn=collate, num_workers=config.num_workers, pin_memory=device.type == "cuda")
        val_loader = DataLoader(val_set, batch_size=config.val_batch_size or config.batch_size, shuffle=False,
                                **loader_kwargs)
        epoch = len(rows)
        while not (stop_reason := schedule.stop_reason(epoch)):
            epoch += 1
            start = time.perf_counter()
            lr = schedule.lr
            loader = DataLoader(train_set, batch_size=config.batch_size, shuffle=True,
                                generator=epoch_generator(config.seed, epoch), **loader_kwargs)
            train_stats = _run_epoch(model, loader, config, epoch=epoch, optimizer=optimizer, device=device)
            with torch.no_grad():
                val_stats = _run_epoch(model, val_loader, config, epoch=epoch, device=device)
            improved = schedule.step(val_stats["tm"], epoch)
            row = {"epoch": epoch, "lr": lr,
                   **{f"train_{k}": v for k, v in train_stats.items()},
                   **{f"val_{k}": v for k, v in val_stats.items()},
                   "seconds": time.perf_counter() - start,
                   "best": improved, "epochs_since_best": schedule.early.epochs_since_best}
            rows.append(row)
            if improved:
                _atomic_save({"model": model.state_dict(), "epoch": epoch, "val_tm": val_stats["tm"],
                              "config": config.to_dict()}, best_path)
            _atomic_save({
                "model": model.state_dict(), "optimizer": optimizer.state_dict(),
                "schedule": schedule.state_dict(), "log": rows, "rng": _rng_state(),
                "config": config.to_dict(), "epoch": epoch,
            }, last_path)
            _write_log(rows, log_path)
            if config.progress:
                tqdm.write(f"epoch {epoch:3d}  lr {lr:.2e}  train TM {train_stats['tm']:.4f}  "
                           f"val TM {val_stats['tm']:.4f} (MAE {val_stats['mae']:.4f}, IoU {val_stats['iou']:.4f})"
                           f"{'  *best*' if improved else ''}")
            if on_epoch_end is not None:
                on_epoch_end(row)
    finally:
        torch.use_deterministic_algorithms(previous_determinism)

    if not rows:
        raise RuntimeError(f"train: no epoch was run in {run_dir} (max_epochs={config.max_epochs})")
    _write_log(rows, log_path)
    return TrainResult(run_dir=run_dir, best_checkpoint=best_path, last_checkpoint=last_path,
                       log=pd.DataFrame(rows), best_epoch=schedule.early.best_epoch, best_val_tm=schedule.early.best,
                       epochs=len(rows), stop_reason=stop_reason)


def _write_log(rows: list[dict[str, Any]], path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    pd.DataFrame(rows).to_csv(tmp, index=False)
    os.replace(tmp, path)


def read_log(path: str | Path) -> pd.DataFrame:
    """A run's per-epoch log (``log.csv``) as a DataFrame."""
    return pd.read_csv(path)

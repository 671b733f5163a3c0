"""Multi-process training with PyTorch's DistributedDataParallel (``torchrun … -m rgbdvs train``).

What one run on N processes computes is, to float rounding, what one process computes with
the same ``batch_size`` (the *global* batch; each rank takes ``batch_size / N``):

- the train loader's sampler is a ``DistributedSampler`` whose permutation is the single-process
  one (``train.epoch_generator(seed, epoch)``) dealt round-robin, so the ranks' local batches
  together form exactly the single-process global batch;
- after the DDP forward, outputs are all-gathered with autograd and targets plainly, so losses
  and metrics are those of the whole global batch on every rank. The Dice loss and the batch IoU
  are ratios over the batch, so averaging per-rank losses would *not* be the same; with the
  gathered loss, each rank's gradient is N × its replica's share, and DDP's averaging gives the
  single-process gradient;
- ``sync_batchnorm``: BatchNorm statistics over the global batch (``torch.nn.SyncBatchNorm`` on
  CUDA; on CPU, where torch's refuses to run, ``GlobalBatchNorm2d`` below, used by the tests).
  Without it every rank normalises with its own local batch, and the checkpoint holds rank 0's
  running statistics;
- dropout cannot match one process (each rank draws its own masks): every rank's RNG is reseeded
  at each epoch from (seed, epoch, rank), which also makes a resumed run identical to an
  uninterrupted one without saving each rank's RNG state;
- only rank 0 writes ``last.pt``, ``best.pt``, ``log.csv`` and progress output; every rank resumes
  from the same ``last.pt``.

Padding: when a split's size is not a multiple of N, ``DistributedSampler`` repeats a few samples
so that every rank gets as many; those epochs then differ slightly from one process.
"""

from __future__ import annotations

import os
from dataclasses import replace
from typing import Any, Iterator

import numpy as np
import torch
import torch.distributed as dist
from torch import nn
from torch.utils.data import DataLoader, Dataset, DistributedSampler
from tqdm.auto import tqdm

from rgbdvs.constants import MODALITY_CHANNELS
from rgbdvs.train import TrainConfig, TrainResult, epoch_generator, train

__all__ = ["DistributedTraining", "GlobalBatchNorm2d", "ShardedPermutationSampler", "convert_batchnorm",
           "init_from_env", "rank_seed", "single_process_order", "train_distributed"]


def rank_seed(seed: int, epoch: int, rank: int) -> int:
    """The RNG seed of one rank in one epoch: a function of (seed, epoch, rank) only."""
    return int(np.random.SeedSequence([seed, epoch, rank]).generate_state(1, dtype=np.uint64)[0] >> 1)


def single_process_order(n: int, *, seed: int, epoch: int) -> list[int]:
    """The sample order of ``train``'s single-process epoch, made the way ``train`` makes it.

    Not simply ``randperm(n, epoch_generator(seed, epoch))``: each DataLoader iterator first draws
    a base seed from the generator, and ``tqdm.auto`` creates (and drops) one iterator of its own,
    so the permutation is the generator's third draw. Iterating the same construction over
    ``range(n)`` keeps the two in step whatever torch's or tqdm's internals do.
    """
    loader = DataLoader(range(n), batch_size=max(n, 1), shuffle=True, generator=epoch_generator(seed, epoch))
    return [int(i) for batch in tqdm(loader, disable=True) for i in batch]


class ShardedPermutationSampler(DistributedSampler):
    """``DistributedSampler`` dealing the single-process order (that of ``train``'s shuffled
    DataLoader, or 0..n−1 without shuffling) round-robin: rank r gets positions r, r + N, …"""

    def __init__(self, dataset: Dataset, *, num_replicas: int, rank: int, shuffle: bool, seed: int = 0) -> None:
        super().__init__(dataset, num_replicas=num_replicas, rank=rank, shuffle=shuffle, seed=seed, drop_last=False)

    def __iter__(self) -> Iterator[int]:
        n = len(self.dataset)
        order = single_process_order(n, seed=self.seed, epoch=self.epoch) if self.shuffle else list(range(n))
        order += order[: self.total_size - n]  # pad as DistributedSampler does
        return iter(order[self.rank: self.total_size: self.num_replicas])


class _AllReduceSum(torch.autograd.Function):
    """Sum over ranks; every rank uses the result, so the gradient is the sum of the ranks' gradients."""

    @staticmethod
    def forward(ctx, x: torch.Tensor) -> torch.Tensor:
        y = x.clone()
        dist.all_reduce(y)
        return y

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        grad = grad.contiguous().clone()
        dist.all_reduce(grad)
        return grad


class _AllGather(torch.autograd.Function):
    """Concatenate the ranks' tensors on dim 0 (equal shapes); backward: summed gradient of this
    rank's slice (all_reduce works on every backend, unlike reduce_scatter on gloo)."""

    @staticmethod
    def forward(ctx, x: torch.Tensor) -> torch.Tensor:
        x = x.contiguous()
        parts = [torch.empty_like(x) for _ in range(dist.get_world_size())]
        dist.all_gather(parts, x)
        ctx.rank, ctx.size = dist.get_rank(), x.shape[0]
        return torch.cat(parts, dim=0)

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        grad = grad.contiguous().clone()
        dist.all_reduce(grad)
        return grad[ctx.rank * ctx.size: (ctx.rank + 1) * ctx.size]


class GlobalBatchNorm2d(nn.BatchNorm2d):
    """BatchNorm2d whose training statistics are over all ranks' batches (two-pass mean and
    variance, autograd through the all-reduces); plain BatchNorm2d outside a process group."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not (self.training and dist.is_initialized() and dist.get_world_size() > 1):
            return super().forward(x)
        dims = (0, 2, 3)
        count = _AllReduceSum.apply(x.new_tensor([x.numel() / x.shape[1]]))  # (1,) samples·pixels
        mean = _AllReduceSum.apply(x.sum(dims)) / count  # (C,)
        centred = x - mean[None, :, None, None]
        var = _AllReduceSum.apply((centred * centred).sum(dims)) / count  # (C,), biased
        if self.track_running_stats:
            with torch.no_grad():
                self.num_batches_tracked += 1
                m = self.momentum if self.momentum is not None else 1.0 / float(self.num_batches_tracked)
                n = count.item()
                self.running_mean.mul_(1 - m).add_(m * mean.detach())
                self.running_var.mul_(1 - m).add_(m * var.detach() * n / max(n - 1, 1))
        y = centred * torch.rsqrt(var + self.eps)[None, :, None, None]
        if self.affine:
            y = y * self.weight[None, :, None, None] + self.bias[None, :, None, None]
        return y


def convert_batchnorm(module: nn.Module) -> nn.Module:
    """Replace every ``BatchNorm2d`` in ``module`` by a ``GlobalBatchNorm2d`` sharing its parameters
    and buffers (in place for children; returns the converted module)."""
    if type(module) is nn.BatchNorm2d:
        new = GlobalBatchNorm2d(module.num_features, module.eps, module.momentum, module.affine,
                                module.track_running_stats)
        if module.affine:
            new.weight, new.bias = module.weight, module.bias
        new.running_mean, new.running_var = module.running_mean, module.running_var
        new.num_batches_tracked = module.num_batches_tracked
        new.train(module.training)
        return new
    for name, child in module.named_children():
        module.add_module(name, convert_batchnorm(child))
    return module


class DistributedTraining:
    """The hooks ``rgbdvs.train.train(parallel=…)`` calls; needs an initialised process group."""

    def __init__(self, *, device: torch.device | str, sync_batchnorm: bool = False) -> None:
        if not dist.is_initialized():
            raise RuntimeError("DistributedTraining needs torch.distributed.init_process_group first "
                               "(torchrun sets RANK/WORLD_SIZE; see rgbdvs.distributed.init_from_env)")
        self.rank, self.world_size = dist.get_rank(), dist.get_world_size()
        self.device = torch.device(device)
        self.sync_batchnorm = sync_batchnorm
        self.ddp: nn.Module | None = None

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    def wrap(self, model: nn.Module) -> nn.Module:
        """Convert BatchNorm (if asked) in place and wrap ``model`` in DDP; returns the DDP module."""
        if self.sync_batchnorm:
            if self.device.type == "cuda":
                model = nn.SyncBatchNorm.convert_sync_batchnorm(model)
            else:
                model = convert_batchnorm(model)
        ids = [self.device.index] if self.device.type == "cuda" else None
        # Buffers are not broadcast: with sync_batchnorm they agree anyway; without, each rank
        # keeps its own running statistics (rank 0's are saved).
        self.ddp = nn.parallel.DistributedDataParallel(model, device_ids=ids, broadcast_buffers=False)
        return self.ddp

    def forward(self, inputs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        self.ddp.train(self.ddp.module.training)  # train() calls reach the plain module
        return self.ddp(inputs)

    def gather(self, outputs: dict[str, torch.Tensor], batch: dict[str, Any]) -> tuple[dict, dict]:
        """Outputs (with autograd) and target tensors of the whole global batch, rank-major."""
        gathered = {k: _AllGather.apply(v) for k, v in outputs.items()}
        targets = {k: _AllGather.apply(v) for k, v in batch.items()
                   if torch.is_tensor(v) and k not in MODALITY_CHANNELS}
        return gathered, targets

    def local_batch(self, batch_size: int) -> int:
        if batch_size % self.world_size:
            raise ValueError(f"batch size {batch_size} is the global batch and must be a multiple of the "
                             f"{self.world_size} processes (each takes batch_size / processes)")
        return batch_size // self.world_size

    def loader(self, dataset: Dataset, *, batch_size: int, shuffle: bool, epoch: int = 0, seed: int = 0,
               **kwargs: Any) -> DataLoader:
        sampler = ShardedPermutationSampler(dataset, num_replicas=self.world_size, rank=self.rank,
                                            shuffle=shuffle, seed=seed)
        sampler.set_epoch(epoch)
        return DataLoader(dataset, batch_size=self.local_batch(batch_size), sampler=sampler, **kwargs)

    def start_epoch(self, seed: int, epoch: int) -> None:
        """Reseed this rank's RNGs (dropout masks) from (seed, epoch, rank)."""
        s = rank_seed(seed, epoch, self.rank)
        torch.manual_seed(s)
        np.random.seed(s % 2**32)

    def barrier(self) -> None:
        dist.barrier()


def init_from_env(device: str | None = None) -> tuple[bool, str]:
    """Join torchrun's process group when ``WORLD_SIZE`` > 1; returns (joined, this rank's device).

    Backend: NCCL for CUDA, gloo for CPU. Rank r uses ``cuda:<LOCAL_RANK>``.
    """
    world = int(os.environ.get("WORLD_SIZE", "1"))
    device = device or ("cuda" if torch.cuda.is_available() else "cpu")
    if world <= 1:
        return False, device
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    if torch.device(device).type == "cuda":
        torch.cuda.set_device(local_rank)
        device = f"cuda:{local_rank}"
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device.startswith("cuda") else "gloo")
    return True, device


def train_distributed(config: TrainConfig, train_set: Dataset, val_set: Dataset, run_dir, *,
                      sync_batchnorm: bool = False, **kwargs: Any) -> TrainResult:
    """``rgbdvs.train.train`` on every rank of the current process group (see the module docstring).

    ``config.batch_size`` is the global batch. Progress output only on rank 0.
    """
    parallel = DistributedTraining(device=config.device, sync_batchnorm=sync_batchnorm)
    if not parallel.is_main:
        config = replace(config, progress=False)
    result = train(config, train_set, val_set, run_dir, parallel=parallel, **kwargs)
    parallel.barrier()  # best.pt and log.csv are written before any rank goes on
    return result

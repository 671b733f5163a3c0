"""Multi-process training on CPU (gloo, 2 processes spawned here) against one process.

The model is a small A1 with dropout 0 (per-rank dropout masks cannot equal one process's),
so with global BatchNorm statistics and the same global batch the two runs compute the same
thing and differ only by float rounding (summation order of the gathered batch).
"""

from __future__ import annotations

import os
import socket

import pandas as pd
import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp
from standins import RandomSamples

from rgbdvs.distributed import ShardedPermutationSampler, train_distributed
from rgbdvs.train import TrainConfig, epoch_generator, train

LOG_COLUMNS = ["train_total", "train_seg", "train_depth", "train_tm", "val_total", "val_tm", "val_iou", "val_mae"]


OPTIONS = {"widths": (4, 4, 4, 6, 6), "dropout": 0.0, "dtype": torch.float64}


def config(**overrides) -> TrainConfig:
    settings = dict(model="A1", model_options=OPTIONS, batch_size=4,
                    max_epochs=2, lr=0.05, progress=False, seed=3)
    settings.update(overrides)
    return TrainConfig(**settings)


class Float64(torch.utils.data.Dataset):
    """float64 samples: in float32 the rounding of the two runs' different summation orders is
    amplified by a few SGD steps (measured: gradients equal to 1e-15 in float64 after one step,
    to 3e-4 relative in float32)."""

    def __init__(self, data) -> None:
        self.data = data

    def __len__(self) -> int:
        return len(self.data)

    def __getitem__(self, i):
        return {k: v.double() if torch.is_tensor(v) else v for k, v in self.data[i].items()}


def datasets():
    return Float64(RandomSamples(12, size=16, seed=1)), Float64(RandomSamples(4, size=16, seed=2))


class Interrupt(Exception):
    pass


def _stop_after_first_epoch(row):
    if row["epoch"] == 1:
        raise Interrupt


def _worker(rank: int, world: int, port: int, run_dir: str, settings: dict, sync: bool, interrupt: bool) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    torch.set_num_threads(1)
    dist.init_process_group("gloo", rank=rank, world_size=world)
    try:
        train_set, val_set = datasets()
        try:
            train_distributed(config(**settings), train_set, val_set, run_dir, sync_batchnorm=sync,
                              on_epoch_end=_stop_after_first_epoch if interrupt else None)
        except Interrupt:
            pass
    finally:
        dist.destroy_process_group()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def spawn(run_dir, *, settings=None, sync=True, interrupt=False, world=2) -> None:
    mp.spawn(_worker, args=(world, _free_port(), str(run_dir), settings or {}, sync, interrupt), nprocs=world)


def test_sharded_sampler_deals_the_single_process_order():
    data = list(range(10))
    from tqdm.auto import tqdm

    loader = torch.utils.data.DataLoader(data, batch_size=1, shuffle=True, generator=epoch_generator(5, 3))
    single = [int(b) for b in tqdm(loader, disable=True)]  # as train's single-process epoch iterates
    shards = []
    for rank in range(2):
        s = ShardedPermutationSampler(data, num_replicas=2, rank=rank, shuffle=True, seed=5)
        s.set_epoch(3)
        shards.append(list(s))
    # local batches of 2 on each rank: together, the single process's batches of 4
    for k in range(3):
        assert sorted(shards[0][2 * k: 2 * k + 2] + shards[1][2 * k: 2 * k + 2]) == sorted(single[4 * k: 4 * k + 4])


def test_two_processes_with_global_batchnorm_match_one_process(tmp_path):
    train_set, val_set = datasets()
    torch.set_num_threads(1)
    one = train(config(), train_set, val_set, tmp_path / "one")
    spawn(tmp_path / "two")
    log_two = pd.read_csv(tmp_path / "two" / "log.csv")
    pd.testing.assert_frame_equal(log_two[LOG_COLUMNS], one.log[LOG_COLUMNS], rtol=1e-9, atol=1e-12)
    w_one = torch.load(one.last_checkpoint, weights_only=True)["model"]
    w_two = torch.load(tmp_path / "two" / "last.pt", weights_only=True)["model"]
    assert w_one.keys() == w_two.keys()
    moved = 0.0
    init = train(config(max_epochs=1, lr=0.0), train_set, val_set, tmp_path / "init").last_checkpoint
    w_init = torch.load(init, weights_only=True)["model"]
    for k in w_one:
        torch.testing.assert_close(w_two[k], w_one[k], rtol=1e-9, atol=1e-12, msg=k)
        if w_one[k].is_floating_point():
            moved = max(moved, (w_one[k] - w_init[k]).abs().max().item())
    assert moved > 1e-3  # training moved the weights, so their equality is not trivial


def test_without_global_batchnorm_the_two_processes_differ(tmp_path):
    # The contrast that shows the equality above depends on the synchronised statistics.
    train_set, val_set = datasets()
    one = train(config(max_epochs=1), train_set, val_set, tmp_path / "one")
    spawn(tmp_path / "two", settings={"max_epochs": 1}, sync=False)
    two = pd.read_csv(tmp_path / "two" / "log.csv")
    assert abs(two["train_total"][0] - one.log["train_total"][0]) > 1e-5


def test_interrupted_two_process_run_resumes_to_the_same_weights(tmp_path):
    settings = {"model_options": dict(OPTIONS, dropout=0.5)}  # dropout on: RNG must resume
    spawn(tmp_path / "full", settings=settings)
    spawn(tmp_path / "cut", settings=settings, interrupt=True)
    assert len(pd.read_csv(tmp_path / "cut" / "log.csv")) == 1
    spawn(tmp_path / "cut", settings=settings)
    full, cut = pd.read_csv(tmp_path / "full" / "log.csv"), pd.read_csv(tmp_path / "cut" / "log.csv")
    pd.testing.assert_frame_equal(cut.drop(columns="seconds"), full.drop(columns="seconds"))
    w_full = torch.load(tmp_path / "full" / "last.pt", weights_only=True)["model"]
    w_cut = torch.load(tmp_path / "cut" / "last.pt", weights_only=True)["model"]
    for k in w_full:
        assert torch.equal(w_full[k], w_cut[k]), k

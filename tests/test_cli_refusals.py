"""``train`` and ``predict`` refuse bad input before any work, with one message and an exit code
(2 bad input, 1 a failed write), never a traceback: a resumption on other data, zero or
non-finite numbers, a missing CUDA device, a bad validation file, a frame folder given as a data
set; and ``predict`` leaves no partial output behind.
"""

from __future__ import annotations

import os
import resource
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import cv2
import pytest
import torch

from rgbdvs.__main__ import main

ROOT = Path(__file__).resolve().parents[1]
STUB = ROOT / "data_stub"


def _train(out: Path, *extra: str, data: Path = STUB) -> list[str]:
    return ["train", "--data", str(data), "--model", "A0", "--scale", "ci", "--workers", "0", "--out", str(out),
            "--quiet", *extra]


def test_train_refuses_to_resume_a_run_on_another_set(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(_train(out, "--set", "A", "--epochs", "1")) == 0
    last = (out / "last.pt").read_bytes()
    assert main(_train(out, "--set", "B", "--epochs", "2")) == 2
    err = capsys.readouterr().err
    assert f"{out / 'last.pt'} was written by a different configuration" in err
    assert "data: saved {'set': 'A', 'fingerprint': '" in err and "now {'set': 'B', 'fingerprint': '" in err
    assert (out / "last.pt").read_bytes() == last  # not one epoch on set B
    config = torch.load(out / "last.pt", weights_only=True)["config"]
    assert config["data"]["set"] == "A" and len(config["data"]["fingerprint"]) == 32
    assert main(_train(out, "--set", "A", "--epochs", "2")) == 0  # the same data resumes
    assert torch.load(out / "last.pt", weights_only=True)["epoch"] == 2


def test_train_refuses_a_resumption_on_changed_data(tmp_path, capsys):
    data, out = tmp_path / "stub", tmp_path / "run"
    shutil.copytree(STUB, data)
    assert main(_train(out, "--epochs", "1", data=data)) == 0
    depth = data / "TrSet" / "depth_f"
    shutil.copyfile(depth / "1000001.png", depth / "1000000.png")  # a valid file, other content
    assert main(_train(out, "--epochs", "2", data=data)) == 2
    assert "data: saved {'set': 'A'" in capsys.readouterr().err


@pytest.mark.parametrize("extra, message", [
    (("--batch-size", "0"), "TrainConfig.batch_size must be an integer ≥ 1, got 0"),
    (("--lr", "nan"), "TrainConfig.lr must be a finite number, got nan"),
    (("--lr", "inf"), "TrainConfig.lr must be a finite number, got inf"),
    (("--lr", "-0.1"), "TrainConfig.lr must be ≥ 0, got -0.1"),
    (("--workers", "-1"), "TrainConfig.num_workers must be an integer ≥ 0, got -1"),
    (("--epochs", "-1"), "--epochs must be ≥ 0"),
])
def test_train_refuses_bad_numbers_before_any_work(tmp_path, capsys, extra, message):
    out = tmp_path / "run"
    assert main(_train(out, *extra)) == 2
    err = capsys.readouterr().err
    assert err.startswith("python -m rgbdvs train: ") and message in err, err
    assert not (out / "log.csv").exists() and not (out / "last.pt").exists()


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
@pytest.mark.parametrize("command", ["train", "predict"])
def test_cuda_without_a_cuda_device_says_so(tmp_path, capsys, command):
    argv = (_train(tmp_path / "run", "--device", "cuda") if command == "train" else
            ["predict", "--checkpoint", str(tmp_path / "none.pt"), "--data", str(STUB), "--out", str(tmp_path),
             "--device", "cuda"])
    assert main(argv) == 2
    assert "device 'cuda': no CUDA device" in capsys.readouterr().err


def test_train_validates_the_data_before_the_first_epoch(tmp_path, capsys):
    data = tmp_path / "stub"
    shutil.copytree(STUB, data)
    bad = data / "VaSet" / "rgb_l" / "2000000.png"  # set A's validation split (Va2)
    bad.write_bytes(bad.read_bytes()[:100])
    assert main(_train(tmp_path / "run", data=data)) == 2
    err = capsys.readouterr().err
    assert "1 bad dataset file(s)" in err and f"{bad}: truncated PNG" in err
    assert not (tmp_path / "run" / "log.csv").exists()


def test_predict_on_a_frame_folder_given_as_data_points_to_images(tmp_path, capsys):
    from test_predict import rgbdvs_checkpoint

    rgbdvs_checkpoint(tmp_path / "best.pt")
    frames = tmp_path / "frames"
    for kind in ("rgb", "dvs"):
        for s in ("f", "l", "ri", "r"):
            shutil.copytree(STUB / "TeSet" / f"{kind}_{s}", frames / f"{kind}_{s}")
    assert main(["predict", "--checkpoint", str(tmp_path / "best.pt"), "--data", str(frames),
                 "--out", str(tmp_path / "pred")]) == 2
    err = capsys.readouterr().err
    assert "missing dataset YAML" in err and f"predict them with --images {frames}" in err


def _small_files() -> None:
    """In the child: every file it writes stops at 1500 bytes, as on a disk that fills up (EFBIG
    instead of ENOSPC; SIGXFSZ ignored so that the write fails rather than the process)."""
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (1500, 1500))


def test_predict_on_a_full_disk_leaves_no_partial_output(tmp_path):
    from test_predict import rgbdvs_checkpoint

    rgbdvs_checkpoint(tmp_path / "best.pt")
    out = tmp_path / "pred"
    proc = subprocess.run([sys.executable, "-m", "rgbdvs", "predict", "--checkpoint", str(tmp_path / "best.pt"),
                           "--data", str(STUB), "--out", str(out), "--quiet"], preexec_fn=_small_files,
                          capture_output=True, text=True, timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert proc.stderr.startswith("python -m rgbdvs predict: ") and str(out) in proc.stderr
    written = [p for p in out.rglob("*") if p.is_file()]
    assert written, "the limit should let the small PNGs through"
    assert all(p.stat().st_size > 0 and not p.name.endswith(".tmp") for p in written)
    assert all(cv2.imread(str(p), cv2.IMREAD_UNCHANGED) is not None for p in written if p.suffix == ".png")
    assert not any(p.name == "metrics.csv" for p in written)

"""scripts/run_queue.sh, the unattended queue of long runs, against a stand-in ``rgbdvs``.

The stand-in package (first on PYTHONPATH) records each ``reproduce`` call and writes the run's
manifest as a finished run would; its ``pace`` (minutes a run takes), ``bf16_is_slow`` and W-Net's
``precision_of`` answer what the test sets. The script itself, git and bash are the real ones.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

FAKE = {
    "__init__.py": "",
    "__main__.py": '''
import argparse, json, os, pathlib
p = argparse.ArgumentParser()
p.add_argument("command"); p.add_argument("--scale"); p.add_argument("--precision"); p.add_argument("--sets")
p.add_argument("--only"); p.add_argument("--seeds"); p.add_argument("--stages")
p.add_argument("--quiet", action="store_true"); p.add_argument("--wait", action="store_true")
a = p.parse_args()
with open("calls.txt", "a") as calls:
    calls.write(f"{a.sets} {a.only} {a.seeds} {a.precision}\\n")
run = pathlib.Path("results", a.scale, "runs", f"{a.sets}_{a.only}_seed{a.seeds}")
run.mkdir(parents=True, exist_ok=True)
(run / "manifest.json").write_text(json.dumps({"ended": "early stop at epoch 9"}))  # read by the stand-in stopping_note
import shutil
shutil.rmtree(pathlib.Path("results", a.scale, "partial", run.name), ignore_errors=True)  # as commit_run does
''',
    "runs.py": '''
def stopping_note(manifest):
    return manifest["ended"]
''',
    "pace.py": '''
import argparse, glob, json, os, sys
p = argparse.ArgumentParser()
p.add_argument("--scale"); p.add_argument("--model"); p.add_argument("--precision"); p.add_argument("--verbose", action="store_true")
p.add_argument("--set"); p.add_argument("--seed")
a = p.parse_args()
with open("pace_calls.txt", "a") as calls:
    calls.write(f"{a.scale} {a.model} {a.precision} {a.set} {a.seed}\\n")
# the real pace finds the folder reproduce resumes in (reproduce.resume_dir); here: any of the run
half_done = (glob.glob(f"runs/{a.scale}/train/{a.set}/{a.model}/seed{a.seed}-*/log.csv")
             or os.path.isfile(f"results/{a.scale}/partial/{a.set}_{a.model}_seed{a.seed}/log.csv"))
minutes = json.loads(os.environ.get("FAKE_MINUTES", "{}")).get(a.model, 60)
print(os.environ.get("FAKE_REST_MINUTES", minutes) if half_done else minutes)
''',
    "precision.py": '''
import os
if os.environ.get("FAKE_NO_TORCH"):
    raise ImportError("No module named 'torch'")
def bf16_is_slow(device="cpu"):
    return os.environ.get("FAKE_FAST_BF16") != "1"
''',
    "scales.py": '''
import os
class _Scale:
    def precision_of(self, model, precision):
        return os.environ.get("FAKE_WNET_PRECISION", precision) if model == "W-Net" else precision
def get_scale(name=None):
    return _Scale()
''',
}


@pytest.fixture
def repo(tmp_path: Path) -> Path:
    """A git repository holding the real script, a queue file and the stand-in package."""
    (tmp_path / "scripts").mkdir()
    shutil.copy(ROOT / "scripts" / "run_queue.sh", tmp_path / "scripts" / "run_queue.sh")
    fake = tmp_path / "fake" / "rgbdvs"
    fake.mkdir(parents=True)
    for name, text in FAKE.items():
        (fake / name).write_text(text)
    done = tmp_path / "results" / "converged" / "runs" / "A_A0_seed0"
    done.mkdir(parents=True)
    (done / "manifest.json").write_text("{}")
    (tmp_path / "scripts" / "queue.txt").write_text("# a comment\nA A0 0\nA A1 0\n\nB A0 1\n")
    git(tmp_path, "init", "-q")
    git(tmp_path, "add", "scripts", "results")
    git(tmp_path, "commit", "-q", "-m", "start")
    return tmp_path


GIT_IDENTITY = {"GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t", "GIT_COMMITTER_NAME": "t",
                "GIT_COMMITTER_EMAIL": "t@t"}


def git(repo: Path, *args: str) -> str:
    return subprocess.run(["git", *args], cwd=repo, env={**os.environ, **GIT_IDENTITY}, check=True,
                          capture_output=True, text=True).stdout


def python_first(repo: Path) -> str:
    """A PATH whose ``python3`` is the interpreter running the tests (the script calls ``python3``;
    the one first on PATH may lack torch, e.g. beside a venv that is not activated)."""
    bin_dir = repo.parent / f"{repo.name}-bin"  # outside the repository the script commits in
    bin_dir.mkdir(exist_ok=True)
    wrapper = bin_dir / "python3"  # a wrapper, not a link: a venv's python finds its venv by its own path
    wrapper.write_text(f'#!/bin/sh\nexec "{sys.executable}" "$@"\n')
    wrapper.chmod(0o755)
    return f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}"


def queue_env(repo: Path, **extra: str) -> dict[str, str]:
    """The stand-in first on the path, this interpreter as python3, fast bf16 unless told otherwise,
    and no STOP_AT unless given."""
    env = {**os.environ, **GIT_IDENTITY, "PYTHONPATH": str(repo / "fake"), "FAKE_FAST_BF16": "1",
           "PATH": python_first(repo)}
    env.pop("STOP_AT", None)
    return {**env, **extra}


def queue(repo: Path, *args: str, **extra: str) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", "scripts/run_queue.sh", "scripts/queue.txt", *args], cwd=repo,
                          env=queue_env(repo, **extra), capture_output=True, text=True, timeout=120)


def calls(repo: Path) -> list[str]:
    path = repo / "calls.txt"
    return path.read_text().splitlines() if path.is_file() else []


def test_trains_the_pending_runs_in_order_and_commits_each(repo: Path) -> None:
    result = queue(repo)
    assert result.returncode == 0, result.stderr
    assert calls(repo) == ["A A1 0 bf16", "B A0 1 bf16"]  # A_A0_seed0 is committed already
    subjects = git(repo, "log", "--format=%s").splitlines()
    assert subjects[:2] == [  # how each ended: rgbdvs.runs.stopping_note of its manifest
        "results/converged/runs/B_A0_seed1: A0 on set B, seed 1 (bf16, converged scale): early stop at epoch 9",
        "results/converged/runs/A_A1_seed0: A1 on set A, seed 0 (bf16, converged scale): early stop at epoch 9"]
    assert "nothing left" in result.stdout
    assert queue(repo).returncode == 0 and len(calls(repo)) == 2  # a second pass has nothing to do


def test_stop_at_skips_a_run_that_cannot_finish_and_starts_one_that_can(repo: Path) -> None:
    stop_at = f"@{int(time.time()) + 30 * 60}"  # 30 min from now
    result = queue(repo, STOP_AT=stop_at, FAKE_MINUTES=json.dumps({"A1": 600, "A0": 10}))
    assert result.returncode == 0, result.stderr
    assert calls(repo) == ["B A0 1 bf16"]
    assert "A_A1_seed0 may take 720 min" in result.stdout  # 600 min + 20 %
    assert "no pending run fits" in result.stdout


def test_stop_at_asks_rgbdvs_pace_once_per_model_with_the_scale_and_precision(repo: Path) -> None:
    result = queue(repo, "converged", "bf16", STOP_AT=f"@{int(time.time()) + 50 * 60}",
                   FAKE_MINUTES=json.dumps({"A0": 30, "A1": 45}))
    assert result.returncode == 0, result.stderr
    assert calls(repo) == ["B A0 1 bf16"]  # A0: 30 min + 20 % fits in 50
    assert "A_A1_seed0 may take 54 min" in result.stdout  # 45 min + 20 %
    asked = (repo / "pace_calls.txt").read_text().splitlines()
    assert asked[:2] == ["converged A1 bf16 A 0", "converged A0 bf16 B 1"]  # then again after the A0 run, for A1


def test_stop_at_times_a_half_done_run_on_its_own_and_resumes_it_when_the_rest_fits(repo: Path) -> None:
    (repo / "scripts" / "queue.txt").write_text("A A1 0\nA A1 1\nB A0 1\n")
    log = repo / "runs" / "converged" / "train" / "A" / "A1" / "seed1-f786d9e2" / "log.csv"
    log.parent.mkdir(parents=True)
    log.write_text("epoch,epochs_since_best\n1,0\n")
    result = queue(repo, STOP_AT=f"@{int(time.time()) + 30 * 60}",
                   FAKE_MINUTES=json.dumps({"A1": 600, "A0": 600}), FAKE_REST_MINUTES="20")
    assert result.returncode == 0, result.stderr
    # seed 1's 20 min left (24 with the margin) fit; a whole A1 (seed 0) or A0 run does not
    assert calls(repo) == ["A A1 1 bf16"]
    asked = (repo / "pace_calls.txt").read_text().splitlines()
    # seed 1 is not given seed 0's whole-run answer: a run with a folder is asked about on its own;
    # after it, the two left are asked again and neither fits
    assert asked == ["converged A1 bf16 A 0", "converged A1 bf16 A 1", "converged A1 bf16 A 0", "converged A0 bf16 B 1"]
    assert "A_A1_seed0 may take 720 min" in result.stdout and "B_A0_seed1 may take 720 min" in result.stdout


def test_a_manifest_whose_ending_cannot_be_read_is_still_committed(repo: Path) -> None:
    (repo / "fake" / "rgbdvs" / "runs.py").write_text("def stopping_note(manifest):\n    raise KeyError('key')\n")
    (repo / "scripts" / "queue.txt").write_text("A A1 2\n")
    result = queue(repo)
    assert result.returncode == 0, result.stderr
    assert git(repo, "log", "-1", "--format=%s").strip().endswith("(bf16, converged scale): ending not read")


def test_bf16_without_fast_hardware_is_refused_unless_allowed(repo: Path) -> None:
    refused = queue(repo, FAKE_FAST_BF16="0")
    assert refused.returncode == 3 and calls(repo) == []
    assert "bf16 has no fast hardware here" in refused.stderr and "ALLOW_SLOW_BF16=1" in refused.stderr
    assert "RGBDVS_BF16_KERNELS=native" in refused.stderr
    allowed = queue(repo, FAKE_FAST_BF16="0", ALLOW_SLOW_BF16="1")
    assert allowed.returncode == 0, allowed.stderr
    assert calls(repo) == ["A A1 0 bf16", "B A0 1 bf16"]


def test_without_fast_bf16_a_run_the_scale_trains_in_fp32_still_goes(repo: Path) -> None:
    (repo / "scripts" / "queue.txt").write_text("A A1 0\nA W-Net 0\nB A0 1\n")
    result = queue(repo, FAKE_FAST_BF16="0", FAKE_WNET_PRECISION="fp32")
    assert calls(repo) == ["A W-Net 0 bf16"]  # the plan's precision is passed; the scale gives W-Net fp32
    assert git(repo, "log", "-1", "--format=%s").strip() == ("results/converged/runs/A_W-Net_seed0: W-Net on set A, "
                                                    "seed 0 (fp32, converged scale): early stop at epoch 9")
    assert result.returncode == 3 and "bf16 has no fast hardware here" in result.stderr  # only bf16 runs left


def test_fp32_needs_no_fast_bf16(repo: Path) -> None:
    result = queue(repo, "converged", "fp32", FAKE_FAST_BF16="0")
    assert result.returncode == 0, result.stderr
    assert calls(repo) == ["A A1 0 fp32", "B A0 1 fp32"]


def test_a_pause_file_holds_the_queue_before_the_next_run(repo: Path) -> None:
    (repo / "scripts" / "PAUSE").write_text("")
    process = subprocess.Popen(["bash", "scripts/run_queue.sh", "scripts/queue.txt"], cwd=repo, env=queue_env(repo),
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(4)
        assert process.poll() is None and calls(repo) == []  # waiting, nothing started
    finally:
        process.kill()
        process.wait()


@pytest.mark.parametrize("queue, scale, sets", [("queue_converged.txt", "converged", ("A", "B")),
                                                ("queue_dark.txt", "converged_night10", ("A",))])  # set A only
def test_a_queue_lists_every_run_of_its_scale_once(queue, scale, sets):
    from rgbdvs.reproduce import make_plan

    lines = [line.split() for line in (ROOT / "scripts" / queue).read_text().splitlines()
             if line.strip() and not line.lstrip().startswith("#")]
    queued = [f"{set_name}_{model}_seed{seed}" for set_name, model, seed in lines]
    plan = make_plan(scale, seeds=None, models=None, sets=sets, device="cpu", out="o", runs="r",
                     data_root=None, progress=False)
    assert len(queued) == len(set(queued))
    planned = {str(tag) for tag in plan.run_list()}
    assert planned <= set(queued)
    # beyond the scale's runs, only the class-mean arms' seeds still to train (the scale lists those trained)
    assert all("classmean" in tag for tag in set(queued) - planned)


def _commit_partial(repo: Path, tag: str) -> Path:
    saved = repo / "results" / "converged" / "partial" / tag
    saved.mkdir(parents=True)
    (saved / "log.csv").write_text("epoch,epochs_since_best\n1,0\n")
    (saved / "partial.json").write_text("{}")
    git(repo, "add", "results")
    git(repo, "commit", "-q", "-m", f"partial {tag}")
    return saved


def test_a_run_resumed_from_a_committed_partial_state_lands_with_its_deletion(repo: Path) -> None:
    (repo / "scripts" / "queue.txt").write_text("A A1 0\nB A0 1\n")
    _commit_partial(repo, "A_A1_seed0")
    result = queue(repo)
    assert result.returncode == 0, result.stderr
    landed = git(repo, "log", "--format=%s", "--name-status", "-2").splitlines()
    assert "D\tresults/converged/partial/A_A1_seed0/partial.json" in landed
    assert "A\tresults/converged/runs/A_A1_seed0/manifest.json" in landed
    assert "partial" not in git(repo, "status", "--porcelain")
    assert "partial" not in git(repo, "ls-files", "results")  # B_A0_seed1 had none: a plain commit


def test_stop_at_times_a_run_with_a_committed_partial_state_on_its_own(repo: Path) -> None:
    (repo / "scripts" / "queue.txt").write_text("A A1 0\nA A1 1\n")
    _commit_partial(repo, "A_A1_seed1")
    result = queue(repo, STOP_AT=f"@{int(time.time()) + 30 * 60}",
                   FAKE_MINUTES=json.dumps({"A1": 600}), FAKE_REST_MINUTES="20")
    assert result.returncode == 0, result.stderr
    assert calls(repo) == ["A A1 1 bf16"]


def test_a_missing_torch_is_named_not_taken_for_slow_bf16(repo: Path) -> None:
    result = queue(repo, FAKE_NO_TORCH="1")
    assert result.returncode == 2 and calls(repo) == []
    assert "could not import torch and rgbdvs" in result.stderr and "bf16 has no fast hardware" not in result.stderr

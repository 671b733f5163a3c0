"""Where a result came from: the checkout, the environment, and the sources each stage read."""

from __future__ import annotations

import hashlib
import json
import os
import platform
import subprocess
import time
from importlib import metadata
from pathlib import Path
from typing import Any, Iterable

import torch

import rgbdvs
from rgbdvs.fileio import write_text

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = Path(__file__).resolve().parent
PACKAGES = ("torch", "numpy", "pandas", "matplotlib", "PyYAML", "tqdm", "opencv-python-headless")


def git_state() -> dict[str, Any]:
    """Commit and dirty flag of the checkout the package runs from (None outside git)."""
    def git(*args: str) -> str | None:
        try:
            return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=True,
                                  timeout=20).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return None

    commit = git("rev-parse", "HEAD")
    status = git("status", "--porcelain", "--untracked-files=no")
    return {"commit": commit, "dirty": bool(status) if status is not None else None}


def environment() -> dict[str, Any]:
    """Versions of Python and the pinned packages, the platform, CPU, threads and GPU."""
    from rgbdvs.evaluate import cpu_description

    versions = {"python": platform.python_version(), "rgbdvs": rgbdvs.__version__}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {
        "packages": versions, "platform": platform.platform(), "cpu": cpu_description(),
        "logical_cpus": os.cpu_count(), "torch_threads": torch.get_num_threads(),
        "gpu": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
    }


def code_fingerprint(entries: Iterable[str]) -> dict[str, str]:
    """sha256 (16 hex) of every package source file under ``entries`` (files or folders), keyed by path."""
    out = {}
    for entry in entries:
        path = PACKAGE / entry
        for f in sorted(path.rglob("*.py")) if path.is_dir() else [path]:
            if f.exists():
                out[str(f.relative_to(PACKAGE))] = hashlib.sha256(f.read_bytes()).hexdigest()[:16]
    return out


def write_provenance(path: Path, *, command: Iterable[str], stages: list[dict[str, Any]], total_seconds: float,
                     **settings: Any) -> Path:
    """``provenance.json``: the command, the run's settings, git and environment, every stage's record.

    Records of stages that an earlier invocation wrote into the same file and this one did not run
    (``reproduce --stages claims`` after a full run) are kept, each with the command that recorded
    it as ``recorded_by``, so the file describes every output in its folder, not only the last
    invocation's."""
    stages = [*stages, *_carried_stages(path, {s["name"] for s in stages})]
    provenance = {
        "command": list(command), **settings,
        "git": git_state(),
        "environment": environment(),
        "stages": stages,
        "total_seconds": total_seconds,  # this invocation's wall time
        "stage_seconds": sum(s["seconds"] for s in stages),  # every stage's own run, cached ones included
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    return write_text(path, json.dumps(provenance, indent=1, default=str))


def _carried_stages(path: Path, names: set[str]) -> list[dict[str, Any]]:
    """The stage records of the provenance already at ``path`` whose names are not in ``names``."""
    try:
        previous = json.loads(Path(path).read_text())
    except (OSError, ValueError):  # none yet, or unreadable: nothing to carry
        return []
    return [{**record, "recorded_by": record.get("recorded_by", previous.get("command"))}
            for record in previous.get("stages", []) if record.get("name") not in names]

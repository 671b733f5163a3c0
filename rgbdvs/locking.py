"""One run at a time per runs folder: an advisory `fcntl.flock` on a lock file inside it.

The kernel drops a flock when its holder exits, killed or not, so a lock is never stale. The
holder writes its pid, command line and start time into the lock file, so that a second run
can say who holds it. The file itself is never deleted: unlinking a flock'ed file lets a third
process lock a new file of the same name while the second still holds the old one.
(flock is per machine; runs folders on NFS are not protected across machines.)
"""

from __future__ import annotations

import fcntl
import json
import os
import sys
import time
from pathlib import Path
from typing import Callable

LOCK_NAME = ".rgbdvs.lock"


class RunsLocked(RuntimeError):
    """The runs folder is locked by another run (`holder`: what it wrote into the lock file)."""

    def __init__(self, path: Path, holder: dict):
        self.path, self.holder = path, holder
        super().__init__(f"{path} is held by another run: {describe_holder(holder)}; wait for it to "
                         f"finish, stop it, or use another runs folder")


def describe_holder(holder: dict) -> str:
    if not holder:
        return "holder unknown (it has not written its pid yet)"
    since = holder.get("started")
    when = f", since {time.strftime('%Y-%m-%d %H:%M:%S', time.localtime(since))}" if since else ""
    return f"pid {holder.get('pid')} ({holder.get('command', '?')}){when}"


def read_holder(path: str | Path) -> dict:
    """What the current (or last) holder wrote into the lock file; {} when unreadable."""
    try:
        data = json.loads(Path(path).read_text())
        return data if isinstance(data, dict) else {}
    except (OSError, ValueError):
        return {}


class RunsLock:
    """`with RunsLock(runs_dir):` — exclusive use of `runs_dir` by this process.

    `wait=False`: raise RunsLocked at once when another process holds it. `wait=True`: say so
    through `log` and poll until it is free (or raise RunsLocked after `timeout_s`).
    The lock file is `<runs_dir>/<name>` (created with the folder when missing).
    """

    def __init__(self, runs_dir: str | Path, *, wait: bool = False, timeout_s: float | None = None,
                 poll_s: float = 0.2, log: Callable[[str], None] | None = None, name: str = LOCK_NAME):
        if not name or "/" in name:
            raise ValueError(f"RunsLock: name must be a plain file name, got {name!r}")
        self.path = Path(runs_dir) / name
        if timeout_s is not None and timeout_s < 0:
            raise ValueError(f"RunsLock: timeout_s must be ≥ 0 or None, got {timeout_s!r}")
        if poll_s <= 0:
            raise ValueError(f"RunsLock: poll_s must be > 0, got {poll_s!r}")
        self.wait, self.timeout_s, self.poll_s = wait, timeout_s, poll_s
        self.log = log if log is not None else (lambda msg: print(msg, file=sys.stderr, flush=True))
        self._fd: int | None = None

    def _try_lock(self) -> bool:
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            return False

    def _refuse(self) -> None:
        self._close()
        raise RunsLocked(self.path, read_holder(self.path))

    def acquire(self) -> RunsLock:
        if self._fd is not None:
            raise RuntimeError(f"RunsLock: {self.path} is already held by this RunsLock")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        if not self._try_lock():
            holder = read_holder(self.path)
            if holder.get("pid") == os.getpid():  # flock is per open file: this would wait forever
                self._close()
                raise RuntimeError(f"RunsLock: {self.path} is already held by this process (pid {os.getpid()})")
            if not self.wait:
                self._refuse()
            self.log(f"waiting for {self.path}: held by {describe_holder(holder)}")
            deadline = None if self.timeout_s is None else time.monotonic() + self.timeout_s
            while not self._try_lock():
                if deadline is not None and time.monotonic() >= deadline:
                    self._refuse()
                time.sleep(self.poll_s)
        me = {"pid": os.getpid(), "command": " ".join([sys.executable, *sys.argv]), "started": time.time()}
        os.ftruncate(self._fd, 0)
        os.pwrite(self._fd, json.dumps(me).encode(), 0)
        return self

    def _close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the last descriptor releases the flock
            self._fd = None

    def release(self) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
        self._close()

    @property
    def held(self) -> bool:
        return self._fd is not None

    def __enter__(self) -> RunsLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()

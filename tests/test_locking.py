"""RunsLock: a second process refuses (naming the holder) or waits; a killed holder frees the lock."""

import json
import multiprocessing
import os
import signal
import time

import pytest

from rgbdvs.locking import LOCK_NAME, RunsLock, RunsLocked, read_holder

CTX = multiprocessing.get_context("fork")  # the child needs no imports; fork is Linux's default


def hold(runs_dir, held, release, seconds=30.0):
    """Child: take the lock, report it, keep it until told (or `seconds` pass)."""
    with RunsLock(runs_dir):
        held.set()
        release.wait(seconds)


def try_lock(runs_dir, queue, wait):
    """Child: try the lock; report ("got", t) or ("refused", message)."""
    messages = []
    try:
        with RunsLock(runs_dir, wait=wait, poll_s=0.05, log=messages.append):
            queue.put(("got", time.monotonic(), messages))
    except RunsLocked as exc:
        queue.put(("refused", str(exc), exc.holder))


@pytest.fixture
def holder(tmp_path):
    held, release = CTX.Event(), CTX.Event()
    proc = CTX.Process(target=hold, args=(tmp_path, held, release))
    proc.start()
    assert held.wait(20), "child never took the lock"
    yield proc, release
    release.set()
    proc.join(20)
    if proc.is_alive():
        proc.kill()


def test_second_process_is_refused_with_the_holders_pid(tmp_path, holder):
    proc, _ = holder
    queue = CTX.Queue()
    other = CTX.Process(target=try_lock, args=(tmp_path, queue, False))
    other.start()
    outcome, message, info = queue.get(timeout=20)
    other.join(20)
    assert outcome == "refused"
    assert f"pid {proc.pid}" in message and str(tmp_path / LOCK_NAME) in message
    assert info["pid"] == proc.pid and "python" in info["command"]
    # And in this process too: the same refusal, the lock file left for the holder.
    with pytest.raises(RunsLocked, match=f"pid {proc.pid}"):
        RunsLock(tmp_path).acquire()
    assert read_holder(tmp_path / LOCK_NAME)["pid"] == proc.pid


def test_waiting_process_gets_the_lock_once_released(tmp_path, holder):
    proc, release = holder
    queue = CTX.Queue()
    waiter = CTX.Process(target=try_lock, args=(tmp_path, queue, True))
    waiter.start()
    time.sleep(0.5)
    assert queue.empty(), "the waiter took a lock that was still held"
    released_at = time.monotonic()
    release.set()
    outcome, got_at, messages = queue.get(timeout=20)
    waiter.join(20)
    assert outcome == "got" and got_at >= released_at
    assert len(messages) == 1 and f"held by pid {proc.pid}" in messages[0]
    assert read_holder(tmp_path / LOCK_NAME)["pid"] == waiter.pid


def test_wait_with_timeout_gives_up_naming_the_holder(tmp_path, holder):
    proc, _ = holder
    start = time.monotonic()
    with pytest.raises(RunsLocked, match=f"pid {proc.pid}"):
        RunsLock(tmp_path, wait=True, timeout_s=0.3, poll_s=0.05, log=lambda m: None).acquire()
    assert time.monotonic() - start >= 0.3


def test_a_killed_holder_frees_the_lock(tmp_path):
    held, release = CTX.Event(), CTX.Event()
    proc = CTX.Process(target=hold, args=(tmp_path, held, release))
    proc.start()
    assert held.wait(20)
    os.kill(proc.pid, signal.SIGKILL)
    proc.join(20)
    with RunsLock(tmp_path) as lock:  # no stale lock: the kernel dropped it with the process
        assert lock.held
        assert json.loads((tmp_path / LOCK_NAME).read_text())["pid"] == os.getpid()
    assert not lock.held


def test_same_process_twice_is_an_error_not_a_deadlock(tmp_path):
    with RunsLock(tmp_path):
        with pytest.raises(RuntimeError, match="already held by this process"):
            RunsLock(tmp_path, wait=True).acquire()
    with RunsLock(tmp_path):  # released on exit, taken again
        pass


def test_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="timeout_s must be"):
        RunsLock(tmp_path, timeout_s=-1)
    with pytest.raises(ValueError, match="poll_s must be"):
        RunsLock(tmp_path, poll_s=0)
    with pytest.raises(ValueError, match="plain file name"):
        RunsLock(tmp_path, name="a/b")

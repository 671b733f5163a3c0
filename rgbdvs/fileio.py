"""Atomic file writes: a reader (or a later run) sees the old file or the new one, never half.

``atomic_write(path, write_fn)`` calls ``write_fn(tmp)`` on a temporary name in the same folder,
unique per process and call (``.{name}.{pid}.{random}.tmp``, so two concurrent writers never
share one), fsyncs it, and renames it over ``path`` with ``os.replace``.
"""

from __future__ import annotations

import os
import secrets
import shutil
from pathlib import Path
from typing import Callable


def temp_path(path: Path) -> Path:
    """A temporary sibling of ``path`` that no other process or call uses."""
    return path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")


def atomic_write(path: str | Path, write_fn: Callable[[Path], object]) -> Path:
    """Write ``path`` through ``write_fn(tmp)``, then fsync and rename; return ``path``.

    The temporary file is removed if ``write_fn`` raises; ``path`` is then left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_path(path)
    try:
        write_fn(tmp)
        if not tmp.is_file():
            raise FileNotFoundError(f"atomic_write: the writer for {path} did not create {tmp}")
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())  # the bytes are on disk before the name points at them
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def write_checked(path: str | Path, data: bytes) -> Path:
    """``data`` into ``path`` atomically, its size on disk checked before the rename (a writer
    that reports success on a short write, as cv2.imwrite on a full disk, leaves nothing)."""
    def write(tmp: Path) -> None:
        try:
            tmp.write_bytes(data)
        except OSError as exc:  # ENOSPC, EFBIG: the error names the file, not only the errno
            raise OSError(exc.errno, f"could not write {path}: {exc.strerror}") from None
        if tmp.stat().st_size != len(data):
            raise OSError(f"short write of {path}: {tmp.stat().st_size} of {len(data)} bytes on disk")
    return atomic_write(path, write)


def write_text(path: str | Path, text: str) -> Path:
    """``Path.write_text``, atomically."""
    return atomic_write(path, lambda tmp: tmp.write_text(text))


def copy_file(source: str | Path, dest: str | Path) -> Path:
    """``shutil.copyfile``, atomically (a kill mid-copy leaves the old ``dest`` or none)."""
    return atomic_write(dest, lambda tmp: shutil.copyfile(source, tmp))


def read_table(path: str | Path, columns=()):
    """The CSV table at ``path`` (a ``pandas.DataFrame``) holding at least ``columns``; anything
    else (not text, not a table, a column missing) is a ValueError naming the file."""
    import pandas as pd

    path = Path(path)
    try:
        frame = pd.read_csv(path)
    except (UnicodeDecodeError, pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        raise ValueError(f"{path}: not a CSV table ({type(exc).__name__}: {str(exc)[:200]})") from None
    missing = [c for c in columns if c not in frame.columns]
    if missing:
        raise ValueError(f"{path}: no column(s) {', '.join(missing)} (it has {', '.join(map(str, frame.columns[:12]))})")
    return frame

"""Writing files: so that a crash at any moment leaves the old file or the new one whole,
and into folders checked before any work starts."""

from __future__ import annotations

import os
from pathlib import Path


def make_folder(folder: Path, error: type[Exception], what: str) -> None:
    """Make ``folder`` and its parents, or raise ``error`` saying why ``what`` cannot be
    written there: a one-line error before a run starts, not a traceback half-way."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise error(f"cannot write {what} in {folder}: {exc.strerror or exc}") from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise error(f"cannot write {what} in {folder}: permission denied")


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to a temporary file in the same folder, fsync it, rename it over
    ``path``, and fsync the folder (so the rename itself survives a power cut)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    folder = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(folder)
    finally:
        os.close(folder)

"""Child processes of ``swarm run``: started as ``python -m swarm ...`` in their own
session, logging to a file, dying with their parent, and stopped in order."""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

log = logging.getLogger("swarm.run")

STOP_GRACE_S = 15.0


@dataclass
class Child:
    name: str
    process: subprocess.Popen[bytes]
    log_path: Path

    def alive(self) -> bool:
        return self.process.poll() is None


def child_env() -> dict[str, str]:
    env = dict(os.environ)
    env["SWARM_DIE_WITH_PARENT"] = "1"
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


def start_child(name: str, args: list[str], logs: Path) -> Child:
    logs.mkdir(parents=True, exist_ok=True)
    path = logs / f"{name}.log"
    with path.open("wb") as fh:
        proc = subprocess.Popen(
            [sys.executable, "-m", "swarm", *args],
            stdout=fh,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
            env=child_env(),
        )
    return Child(name, proc, path)


def stop_children(
    children: list[Child], grace_s: float = STOP_GRACE_S, wait_first_s: float = 0.0
) -> None:
    """Give them ``wait_first_s`` to exit by themselves, then SIGTERM, then SIGKILL what is
    still there after ``grace_s``; reap them all."""
    deadline = time.monotonic() + wait_first_s
    for child in children:
        with contextlib.suppress(subprocess.TimeoutExpired):
            child.process.wait(timeout=max(0.0, deadline - time.monotonic()))
    for child in children:
        if child.alive():
            child.process.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    for child in children:
        try:
            child.process.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            log.warning("%s did not stop in %.0f s; killing it", child.name, grace_s)
            child.process.kill()
            child.process.wait()


def log_tail(path: Path, lines: int = 15) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return ""

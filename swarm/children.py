"""The parts of ``swarm run``: child processes started as ``python -m swarm ...`` in
their own session, logging to a file, dying with their parent, and stopped in order; or,
with the in-process transport, threads of this process with the same life cycle."""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from swarm.cores import pin, relay_env

log = logging.getLogger("swarm.run")

STOP_GRACE_S = 15.0


@dataclass
class Child:
    """A child process; ``robots`` are the robots its agents drive, if any."""

    name: str
    process: subprocess.Popen[bytes]
    log_path: Path
    robots: tuple[str, ...] = ()

    def alive(self) -> bool:
        return self.process.poll() is None

    @property
    def returncode(self) -> int | None:
        return self.process.poll()

    def terminate(self) -> None:
        self.process.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.process.kill()

    def wait(self, timeout: float) -> bool:
        """True once it has exited; False if it is still running after ``timeout``."""
        try:
            self.process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            return False
        return True


@dataclass
class ThreadChild:
    """A part run as a thread of this process (``--transport inproc``): ``target``
    returns the exit code, ``stop`` asks it to finish as SIGTERM asks a process."""

    name: str
    target: Callable[[], int]
    stop: Callable[[], None]
    log_path: Path
    robots: tuple[str, ...] = ()
    _code: list[int] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._thread = threading.Thread(target=self._main, name=self.name, daemon=True)
        self._thread.start()

    def _main(self) -> None:
        try:
            self._code.append(self.target())
        except Exception:
            logging.getLogger("swarm.run").exception("%s failed", self.name)
            self._code.append(1)

    def alive(self) -> bool:
        return self._thread.is_alive()

    @property
    def returncode(self) -> int | None:
        return self._code[0] if self._code else None

    def terminate(self) -> None:
        self.stop()

    def kill(self) -> None:
        self.stop()  # a thread cannot be killed; it is a daemon and dies with the process

    def wait(self, timeout: float) -> bool:
        self._thread.join(timeout)
        return not self._thread.is_alive()


Part = Child | ThreadChild


def child_env() -> dict[str, str]:
    env = dict(os.environ)
    env["SWARM_DIE_WITH_PARENT"] = "1"
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


def start_child(
    name: str,
    args: list[str],
    logs: Path,
    robots: tuple[str, ...] = (),
    cores: set[int] | None = None,
    relay: bool = False,
) -> Child:
    """Start ``python -m swarm ARGS``; ``cores``: the cores it stays on, ``relay``: as a
    part of a lockstep relay there (SCHED_BATCH, and Zenoh's runtime: swarm.cores)."""
    logs.mkdir(parents=True, exist_ok=True)
    path = logs / f"{name}.log"
    relay = relay and cores is not None  # nothing of it where nothing is pinned
    with path.open("wb") as fh:
        proc = subprocess.Popen(
            [sys.executable, "-m", "swarm", *args],
            stdout=fh,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
            env=relay_env(child_env()) if relay else child_env(),
        )
    pin(proc.pid, cores, relay)  # its threads, all started later, inherit both
    return Child(name, proc, path, robots)


def stop_children(
    children: list[Part], grace_s: float = STOP_GRACE_S, wait_first_s: float = 0.0
) -> None:
    """Give them ``wait_first_s`` to exit by themselves, then SIGTERM, then SIGKILL what is
    still there after ``grace_s``; reap them all."""
    deadline = time.monotonic() + wait_first_s
    for child in children:
        child.wait(max(0.0, deadline - time.monotonic()))
    for child in children:
        if child.alive():
            child.terminate()
    deadline = time.monotonic() + grace_s
    for child in children:
        if not child.wait(max(0.0, deadline - time.monotonic())):
            log.warning("%s did not stop in %.0f s; killing it", child.name, grace_s)
            child.kill()
            child.wait(grace_s)


def log_warnings(folder: Path) -> dict[str, list[str]]:
    """The WARNING and ERROR lines of each ``*.log`` in ``folder``, by file name, each
    without its time and role: what a run's parts said that its user should read."""
    found: dict[str, list[str]] = {}
    for path in sorted(folder.glob("*.log")):
        try:
            text = path.read_text(errors="replace")
        except OSError:
            continue
        for line in text.splitlines():
            for level in (" WARNING ", " ERROR "):
                if level in line:
                    found.setdefault(path.name, []).append(line.split(level, 1)[1])
                    break
    return found


def log_tail(path: Path, lines: int = 15) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return ""

"""In-process trials started from a warm fork server instead of a fresh interpreter.

A ``swarm run --transport inproc`` trial spends most of its first second importing
modules and loading numba's compiled kernels; over the 70 trials of the paper's protocol
that is a minute of CPU. Here a fork server (:mod:`multiprocessing`'s ``forkserver``, a
clean single-threaded process started once) imports everything and loads the kernels
once (:mod:`swarm.experiment.preload`); each trial is a fork of it running the same
``swarm run`` command line, in a process group of its own, its output in its log file.

A trial's results do not depend on how it was started: the same command, the same seeds.
Trials over Zenoh keep starting fresh interpreters: their ``swarm run`` starts a process
tree of its own, and a fork of a process that has touched Zenoh's runtime is not safe.

As with any ``multiprocessing`` program, the server imports the launching program's
``__main__`` (as ``__mp_main__``): ``python -m swarm`` and the ``swarm`` script are safe.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.forkserver
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

_CONTEXT: Any = None


def _context() -> Any:
    global _CONTEXT
    if _CONTEXT is None:
        _CONTEXT = multiprocessing.get_context("forkserver")
        _CONTEXT.set_forkserver_preload(["swarm.experiment.preload"])
    return _CONTEXT


def start_server() -> None:
    """Start the warm server now, so that its imports (about a second) run beside the
    launching process's own (the figures' matplotlib and scipy, another second) instead
    of after them, when the first trial asks for it."""
    _context()
    multiprocessing.forkserver.ensure_running()


class ForkedTrial:
    """A trial forked from the warm server, supervised like a :class:`subprocess.Popen`
    (``pid``, ``poll``, ``wait``, ``returncode``: negative for a signal)."""

    def __init__(self, args: list[str], log: Path) -> None:
        self.args = args
        self._process = _context().Process(
            target=_trial_main, args=(args, str(log)), name=f"trial {log.parent.name}"
        )
        self._process.start()
        self.pid: int = self._process.pid

    @property
    def sentinel(self) -> int:
        """Ready once the trial has exited (for :func:`multiprocessing.connection.wait`)."""
        return self._process.sentinel

    @property
    def returncode(self) -> int | None:
        return self._process.exitcode

    def poll(self) -> int | None:
        return self._process.exitcode

    def wait(self, timeout: float | None = None) -> int:
        self._process.join(timeout)
        code = self._process.exitcode
        if code is None:
            raise subprocess.TimeoutExpired(self.args, timeout or 0.0)
        return code


def _trial_main(args: list[str], log: str) -> None:
    """In the fork: a process group of its own (the runner stops a trial by its group),
    output to the trial's log, then the ``swarm`` command line as a fresh process runs it."""
    os.setsid()
    fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    os.close(null)
    os.environ["SWARM_DIE_WITH_PARENT"] = "1"
    from swarm.experiment.preload import TRIAL_COMMAND  # the server's, built once

    code: Any = 0
    try:
        TRIAL_COMMAND(args=args, prog_name="swarm")
    except SystemExit as exc:
        code = exc.code
    except BaseException:  # noqa: BLE001 - reported in the trial's log, as a process would
        import traceback

        traceback.print_exc()
        code = 1
    sys.stdout.flush()
    sys.stderr.flush()
    # Skip the fork server's exit handlers: they belong to the server, not to this trial.
    os._exit(code if isinstance(code, int) else (0 if code is None else 1))

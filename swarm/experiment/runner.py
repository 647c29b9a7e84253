"""Runs an experiment's trials as real ``swarm run`` processes, several at once (a trial in
process forks from a warm server: :mod:`swarm.experiment.forked`).

Resumable: a trial whose ``summary.json`` says it completed is never run again. A trial
that fails is retried once, then reported as failed (never silently dropped).
"""

from __future__ import annotations

import contextlib
import json
import logging
import multiprocessing.connection
import os
import signal
import subprocess
import sys
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from swarm.experiment.forked import ForkedTrial
from swarm.experiment.protocol import Protocol, Trial

TrialProcess = subprocess.Popen[bytes] | ForkedTrial

log = logging.getLogger("swarm.experiment")

RETRIES = 1
# How long a mode's trials take, in rank: the knowledge exchange costs the most.
MODE_COST = {"hybrid": 2, "rl": 1, "random": 0}


@dataclass
class TrialState:
    trial: Trial
    attempts: int = 0
    done: bool = False
    failed: bool = False
    wall_s: float = 0.0


@dataclass
class Progress:
    total: dict[str, int]
    done: dict[str, int] = field(default_factory=dict)
    running: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    started: float = field(default_factory=time.monotonic)
    run_walls: list[float] = field(default_factory=list)


def trial_dir(out: Path, trial: Trial) -> Path:
    return out / "trials" / trial.name


def completed(out: Path, trial: Trial) -> bool:
    summary = trial_dir(out, trial) / "summary.json"
    try:
        return bool(json.loads(summary.read_text()).get("completed"))
    except (OSError, ValueError):
        return False


def _tag(trial_folder: Path) -> str:
    """A short tag of the experiment folder, so that experiments run at once never share a
    world prefix."""
    return format(zlib.crc32(str(trial_folder.resolve().parent.parent).encode()), "08x")


def _command(protocol: Protocol, trial: Trial, out: Path, jobs: int = 1) -> list[str]:
    # Trials run side by side share the cores: pinned, every trial's simulator would take
    # the same one (swarm.cores).
    alone = [] if jobs == 1 else ["--no-pin-cores"]
    return [
        sys.executable,
        "-m",
        "swarm",
        "run",
        "--mode",
        trial.mode,
        "--seed",
        str(trial.seed),
        "--duration",
        str(protocol.duration),
        "--robots",
        str(protocol.robots),
        "--world",
        protocol.world,
        "--world-id",
        trial.world_id(_tag(out)),
        "--out",
        str(out),
        "--no-progress",
        "--no-plots",
        "--transport",
        protocol.transport,
        *alone,
    ]


def _start(command: list[str], folder: Path, in_process: bool) -> TrialProcess:
    """A trial in process forks from the warm server (swarm.experiment.forked); a trial
    over Zenoh is a fresh ``swarm run`` process tree. ``command`` is ``python -m swarm
    ...``; the fork runs what follows."""
    if in_process:
        return ForkedTrial(command[3:], folder / "run.log")
    with (folder / "run.log").open("ab") as fh:
        return subprocess.Popen(
            command,
            stdout=fh,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
            env={**os.environ, "SWARM_DIE_WITH_PARENT": "1"},
        )


def run_trials(
    protocol: Protocol,
    out: Path,
    jobs: int,
    on_progress: Callable[[Progress], None] | None = None,
    should_stop: Callable[[], bool] = lambda: False,
) -> Progress:
    """Run every trial not yet completed; return how it went."""
    trials = protocol.all_trials()
    progress = Progress(
        total={m: n for m, n in protocol.trials.items()}, done={m: 0 for m in protocol.trials}
    )
    todo: list[TrialState] = []
    for trial in trials:
        if completed(out, trial):
            progress.done[trial.mode] += 1
        else:
            todo.append(TrialState(trial))
    # The longest trials first: the last to finish are then short ones, and less of the
    # machine idles while they do. (Only the order of running; the results' order is the
    # protocol's.)
    todo.sort(key=lambda state: -MODE_COST.get(state.trial.mode, 0))
    running: dict[str, tuple[TrialState, TrialProcess, float]] = {}
    try:
        while (todo or running) and not should_stop():
            while todo and len(running) < jobs:
                state = todo.pop(0)
                state.attempts += 1
                folder = trial_dir(out, state.trial)
                folder.mkdir(parents=True, exist_ok=True)
                command = _command(protocol, state.trial, folder, jobs)
                in_process = protocol.transport == "inproc"
                running[state.trial.name] = (
                    state,
                    _start(command, folder, in_process),
                    time.monotonic(),
                )
            progress.running = sorted(running)
            if on_progress:
                on_progress(progress)
            finished = _wait_any([p for _, p, _ in running.values()], timeout=0.5)
            for name in [n for n, (_, p, _) in running.items() if p in finished]:
                state, proc, t0 = running.pop(name)
                if proc.returncode == 0 and completed(out, state.trial):
                    progress.done[state.trial.mode] += 1
                    progress.run_walls.append(time.monotonic() - t0)
                elif state.attempts <= RETRIES:
                    log.warning("trial %s failed (exit %s); retrying", name, proc.returncode)
                    todo.insert(0, state)
                else:
                    log.error(
                        "trial %s failed twice; see %s",
                        name,
                        trial_dir(out, state.trial) / "run.log",
                    )
                    progress.failed.append(name)
    finally:
        # Interrupted: stop what runs (each trial's whole process group), keep what is done.
        for _, proc, _ in running.values():
            _signal_group(proc, signal.SIGTERM)
        for _, proc, _ in running.values():
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                _signal_group(proc, signal.SIGKILL)
                proc.wait()
    progress.running = []
    if on_progress:
        on_progress(progress)
    return progress


def _signal_group(proc: TrialProcess, sig: int) -> None:
    try:
        os.killpg(proc.pid, sig)
    except ProcessLookupError:  # a fork that has not made its group yet
        with contextlib.suppress(ProcessLookupError):
            os.kill(proc.pid, sig)


def _wait_any(procs: list[TrialProcess], timeout: float) -> list[TrialProcess]:
    """The processes that have exited, waiting up to ``timeout`` for the first one: on the
    forked trials' sentinels, or polling the others."""
    sentinels = [getattr(p, "sentinel", None) for p in procs]
    if procs and None not in sentinels:
        multiprocessing.connection.wait(sentinels, timeout)
        return [p for p in procs if p.poll() is not None]
    deadline = time.monotonic() + timeout
    while True:
        done = [p for p in procs if p.poll() is not None]
        if done or time.monotonic() >= deadline:
            return done
        time.sleep(0.05)  # supervision of whole runs, not part of any result

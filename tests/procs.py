"""Real processes and real Zenoh sessions for the integration tests.

Every process a test starts is registered with a :class:`ProcessGroup`, which stops it
by PID (SIGTERM, then SIGKILL) when the test ends. Nothing waits on a fixed sleep: tests
wait for a condition (a sample, a liveliness token, a process exit) with a deadline that
only bounds a failure.
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from swarm.inbox import Inbox
from swarm.keys import WorldKeys
from swarm.messages import MessageError, Odometry, RobotStatus, WorldState, decode
from swarm.transport import Endpoints, free_port, loopback_endpoint, open_session

DEADLINE_S = 120.0


def children(pid: int) -> list[int]:
    """The PIDs of a process's children (every thread's)."""
    found = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        found += [int(x) for x in (task / "children").read_text().split()]
    return found


def descendants(pid: int) -> list[int]:
    """Its children, their children, and so on."""
    return [p for child in children(pid) for p in (child, *descendants(child))]


def gone(pid: int) -> bool:
    """The process has exited (a zombie not yet reaped counts as gone)."""
    try:
        return "zombie" in Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return True


def gone_within(pid: int, seconds: float) -> bool:
    """Wait for process ``pid`` (anyone's child) to exit, at most ``seconds`` (its pidfd:
    no polling)."""
    try:
        fd = os.pidfd_open(pid)
    except ProcessLookupError:
        return True
    try:
        return bool(select.select([fd], [], [], seconds)[0])
    finally:
        os.close(fd)


def exited_within(proc: subprocess.Popen[Any], seconds: float) -> bool:
    return gone_within(proc.pid, seconds)


class ProcessGroup:
    def __init__(self, logs: Path) -> None:
        self.logs = logs
        self.procs: dict[str, subprocess.Popen[bytes]] = {}

    def start(
        self, name: str, *args: str, env: dict[str, str] | None = None
    ) -> subprocess.Popen[bytes]:
        self.logs.mkdir(parents=True, exist_ok=True)
        with (self.logs / f"{name}.log").open("wb") as fh:
            proc = subprocess.Popen(
                [sys.executable, "-m", "swarm", *args],
                stdout=fh,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})},
                start_new_session=True,
            )
        self.procs[name] = proc
        return proc

    def log(self, name: str) -> str:
        return (self.logs / f"{name}.log").read_text(errors="replace")

    def wait(self, name: str, timeout: float = DEADLINE_S) -> int:
        return self.procs[name].wait(timeout=timeout)

    def stop_all(self) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc in self.procs.values():
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


class Observer:
    """A Zenoh session in the test process that records a world's samples."""

    def __init__(
        self, endpoint: str, world_id: str, mode: str = "peer", config_file: Path | None = None
    ) -> None:
        self.keys = WorldKeys(world_id)
        self.session = open_session(
            Endpoints(connect=(endpoint,), mode=mode, config_file=config_file)
        )
        self.inbox = Inbox()
        self.entities: list[Any] = []
        self.status: dict[str, list[RobotStatus]] = {}
        self.world_states: list[WorldState] = []
        self.odom: dict[str, list[Odometry]] = {}
        self.agents: set[str] = set()
        self.sim_alive = False
        k = self.keys
        self.entities.append(
            self.session.declare_subscriber(k.all_status, self.inbox.callback("status"))
        )
        self.entities.append(
            self.session.declare_subscriber(k.world_state, self.inbox.callback("world"))
        )
        self.entities.append(
            self.session.liveliness().declare_subscriber(
                k.alive_agents, self.inbox.callback("agent"), history=True
            )
        )
        self.entities.append(
            self.session.liveliness().declare_subscriber(
                k.alive_sim, self.inbox.callback("sim"), history=True
            )
        )

    def watch_odometry(self, robot: str) -> None:
        key = self.keys.robot(robot).odom
        self.entities.append(self.session.declare_subscriber(key, self.inbox.callback("odom")))

    def exchange_events(self, robot: str) -> list:
        """A list that fills with the ExchangeEvents of ``robot``'s agent."""
        from swarm.messages import ExchangeEvent

        events: list = []
        key = self.keys.robot(robot).exchange_events
        self.entities.append(
            self.session.declare_subscriber(
                key, lambda s: events.append(decode(ExchangeEvent, s.payload.to_bytes()))
            )
        )
        return events

    def declare_observer_token(self, name: str = "test") -> None:
        self.entities.append(
            self.session.liveliness().declare_token(self.keys.alive_observer(name))
        )

    def _take(self, timeout: float) -> bool:
        item = self.inbox.get(timeout=timeout)
        if item is None:
            return False
        name = self.keys.robot_of(item.key)
        try:
            if item.tag == "status" and name:
                self.status.setdefault(name, []).append(decode(RobotStatus, item.payload))
            elif item.tag == "odom" and name:
                self.odom.setdefault(name, []).append(decode(Odometry, item.payload))
            elif item.tag == "world":
                self.world_states.append(decode(WorldState, item.payload))
            elif item.tag == "agent" and name:
                (self.agents.add if item.alive else self.agents.discard)(name)
            elif item.tag == "sim":
                self.sim_alive = item.alive
        except MessageError:
            pass
        return True

    def wait_for(
        self, condition: Callable[[], bool], what: str, timeout: float = DEADLINE_S
    ) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"timed out waiting for {what}")
            self._take(min(left, 0.5))

    def sim_time(self, robot: str) -> float:
        st = self.status.get(robot)
        return st[-1].time if st else -1.0

    def ended(self) -> bool:
        return any(w.state == "ended" for w in self.world_states)

    def close(self) -> None:
        for entity in reversed(self.entities):
            entity.undeclare()
        self.session.close()


def new_endpoint() -> str:
    return loopback_endpoint(free_port())

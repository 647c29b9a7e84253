"""The simulator's Zenoh face: each robot's driver key space, the clock and the world loop.

Two clocks drive the world:
- lockstep: each tick publishes every robot's sense frame and waits until every live
  agent has answered it with a velocity command, then steps. An agent's liveliness token
  decides whether it is waited for: when it goes, the world stops waiting (the robot's
  watchdog stops it), and when an agent for that robot comes back it is waited for again
  from the next tick on.
- real time with a factor: ticks are paced by the wall clock and use the latest command.
"""

from __future__ import annotations

import logging
import math
import signal
import time
from dataclasses import dataclass
from typing import Any

import zenoh

from simulator.engine import Engine
from swarm.config import SwarmConfig, config_to_dict
from swarm.drops import DropCounter
from swarm.keys import RobotKeys, WorldKeys
from swarm.messages import (
    Clock,
    MessageError,
    TaskCommand,
    VelocityCommand,
    WorldState,
    decode,
)
from swarm.transport import (
    Endpoints,
    Inbound,
    Inbox,
    close_session,
    declare_liveliness_watch,
    open_session,
)

log = logging.getLogger("swarm.sim")

WAIT_LOG_PERIOD_S = 5.0


@dataclass(frozen=True)
class SimOptions:
    world_id: str = "default"
    seed: int = 1
    duration: float | None = None  # simulated s; None: until stopped
    rtf: float | None = None  # None: lockstep; else real-time factor
    wait_for_agents: bool = True  # lockstep: start when every robot has an agent
    observers: tuple[str, ...] = ()  # liveliness names to wait for before the first step
    endpoints: Endpoints = Endpoints()


class _RobotFace:
    """The publishers of one robot's driver key space."""

    def __init__(self, session: zenoh.Session, keys: RobotKeys) -> None:
        block = zenoh.CongestionControl.BLOCK
        self.keys = keys
        self.sense = session.declare_publisher(keys.sense, congestion_control=block, express=True)
        self.status = session.declare_publisher(keys.status, congestion_control=block)
        self.event = session.declare_publisher(keys.event, congestion_control=block)
        # Driver-style streams are encoded only while somebody subscribes to them.
        self.streams: dict[str, Any] = {}
        self.matched: dict[str, bool] = {}
        self._listeners = []
        for name in ("odom", "sonar", "fiducials", "power", "task_state"):
            pub = session.declare_publisher(getattr(keys, name), congestion_control=block)
            self.streams[name] = pub
            self.matched[name] = False
            self._listeners.append(pub.declare_matching_listener(self._on_match(name)))

    def refresh_matching(self) -> None:
        """Ask Zenoh now whether each stream has a subscriber, instead of waiting for the
        listener: before the first step, so that an observer misses no early sample."""
        for name, pub in self.streams.items():
            self.matched[name] = pub.matching_status.matching

    def _on_match(self, name: str) -> Any:
        def on_status(status: zenoh.MatchingStatus) -> None:
            self.matched[name] = status.matching

        return on_status

    def undeclare(self) -> None:
        for listener in self._listeners:
            listener.undeclare()
        for pub in (self.sense, self.status, self.event, *self.streams.values()):
            pub.undeclare()


class SimDriver:
    """Runs one world on a Zenoh session until its duration is reached or it is stopped."""

    def __init__(self, cfg: SwarmConfig, options: SimOptions) -> None:
        self.cfg = cfg
        self.options = options
        self.engine = Engine(cfg.world, options.seed)
        self.keys = WorldKeys(options.world_id)
        self.inbox = Inbox()
        self.drops = DropCounter(log)
        self.live_agents: set[str] = set()
        self.live_observers: set[str] = set()
        self.stop_requested = False
        self.ticks_per_second = round(1.0 / cfg.world.dt)

    # ---- signals --------------------------------------------------------------------------

    def request_stop(self, *_: Any) -> None:
        self.stop_requested = True
        self.inbox.wake("stop")

    def install_signal_handlers(self) -> None:
        signal.signal(signal.SIGTERM, self.request_stop)
        signal.signal(signal.SIGINT, self.request_stop)

    # ---- the process ---------------------------------------------------------------------

    def run(self) -> int:
        session = open_session(self.options.endpoints)
        declared: list[Any] = []
        faces: list[_RobotFace] = []
        try:
            self._declare(session, declared, faces)
            self.faces = faces
            self._wait_for_start()
            self._world_state(session, "running")
            if self.options.rtf is None:
                self._run_lockstep()
            else:
                self._run_realtime(self.options.rtf)
            self._publish_status()
            self._world_state(session, "ended")
            log.info(
                "world %s ended at t=%.1f s (tick %d); drops: %s",
                self.keys.world,
                self.engine.time,
                self.engine.tick,
                self.drops.as_dict() or 0,
            )
            return 0
        finally:
            close_session(session, [*declared, *faces])

    def _declare(
        self, session: zenoh.Session, declared: list[Any], faces: list[_RobotFace]
    ) -> None:
        keys = self.keys
        self.session = session
        self.clock_pub = session.declare_publisher(keys.clock)
        self.clock_matched = False

        def on_clock_match(status: zenoh.MatchingStatus) -> None:
            self.clock_matched = status.matching

        declared.append(self.clock_pub)
        declared.append(self.clock_pub.declare_matching_listener(on_clock_match))
        declared.append(
            session.declare_publisher(
                keys.world_state, congestion_control=zenoh.CongestionControl.BLOCK
            )
        )
        self.world_pub = declared[-1]
        declared.append(session.declare_subscriber(keys.all_commands, self.inbox.callback("cmd")))
        geometry = self.engine.sonar_geometry().encode()
        for name in self.engine.names:
            rk = keys.robot(name)
            faces.append(_RobotFace(session, rk))
            declared.append(
                session.declare_queryable(rk.sonar_geometry, _answer(rk.sonar_geometry, geometry))
            )
        declared.append(declare_liveliness_watch(session, keys.alive_agents, self.inbox, "agent"))
        declared.append(
            declare_liveliness_watch(session, keys.alive_observers, self.inbox, "observer")
        )
        liveliness = session.liveliness()
        declared.append(liveliness.declare_token(keys.alive_sim))
        for name in self.engine.names:
            declared.append(liveliness.declare_token(keys.alive_robot(name)))

    def _world_state(self, session: zenoh.Session, state: str) -> None:
        e = self.engine
        msg = WorldState(
            state,
            e.tick,
            e.time,
            self.options.seed,
            self.cfg.world.dt,
            e.names,
            "lockstep" if self.options.rtf is None else "realtime",
            {
                "world": config_to_dict(self.cfg.world),
                "duration": self.options.duration,
                "dropped": self.drops.as_dict(),
            },
        )
        self.world_pub.put(msg.encode())

    # ---- inbox handling ------------------------------------------------------------------

    def _handle(self, item: Inbound) -> str | None:
        """Apply one inbox item; return the robot name if it was a command for this tick."""
        if item.tag == "cmd":
            return self._on_command(item)
        if item.tag == "observer":
            name = item.key.rsplit("/", 1)[-1]
            (self.live_observers.add if item.alive else self.live_observers.discard)(name)
            return None
        if item.tag == "agent":
            name = self.keys.robot_of(item.key)
            if name is None or name not in self.engine.index:
                return None
            if item.alive:
                if name not in self.live_agents:
                    log.info("agent for %s is live", name)
                self.live_agents.add(name)
            else:
                log.warning("agent for %s is gone; its robot stops by the watchdog", name)
                self.live_agents.discard(name)
        return None

    def _on_command(self, item: Inbound) -> str | None:
        name = self.keys.robot_of(item.key)
        index = self.engine.index.get(name) if name is not None else None
        if index is None:
            self.drops.drop("unknown robot", item.key, "no such robot in this world")
            return None
        try:
            if item.key.endswith("/cmd/vel"):
                cmd = decode(VelocityCommand, item.payload)
                self.engine.command(index, cmd.v, cmd.w)
                return name if cmd.tick == self.engine.tick else None
            if item.key.endswith("/cmd/task"):
                self.engine.set_actuator(index, decode(TaskCommand, item.payload).on)
                return None
        except MessageError as exc:
            self.drops.drop("invalid", item.key, str(exc))
            return None
        self.drops.drop("unknown key", item.key, "not a command key")
        return None

    def _drain(self) -> None:
        while (item := self.inbox.get(timeout=0)) is not None:
            self._handle(item)

    # ---- publishing ----------------------------------------------------------------------

    def _publish_tick(self) -> None:
        e = self.engine
        if self.clock_matched:
            self.clock_pub.put(Clock(e.tick, e.time).encode())
        status_due = e.tick % self.ticks_per_second == 0
        for i, face in enumerate(self.faces):
            if status_due:
                face.status.put(e.status(i).encode())
            matched = face.matched
            if matched["odom"]:
                face.streams["odom"].put(e.odometry(i).encode())
            if matched["sonar"]:
                face.streams["sonar"].put(e.sonar(i).encode())
            if matched["fiducials"]:
                face.streams["fiducials"].put(e.fiducials(i).encode())
            if matched["power"]:
                face.streams["power"].put(e.power(i).encode())
            if matched["task_state"]:
                face.streams["task_state"].put(e.task_state(i).encode())
            face.sense.put(e.sense(i).encode())

    def _publish_status(self) -> None:
        for i, face in enumerate(self.faces):
            face.status.put(self.engine.status(i).encode())

    def _step(self) -> None:
        for i, event in self.engine.step():
            self.faces[i].event.put(event.encode())
            if event.event == "death":
                log.info(
                    "%s died at t=%.1f s after %.1f s",
                    self.engine.names[i],
                    event.time,
                    event.lifetime,
                )

    def _done(self) -> bool:
        if self.stop_requested:
            return True
        d = self.options.duration
        return d is not None and self.engine.tick >= round(d / self.cfg.world.dt)

    # ---- the clocks ----------------------------------------------------------------------

    def _missing(self) -> list[str]:
        missing = [f"observer {n}" for n in self.options.observers if n not in self.live_observers]
        if self.options.rtf is None and self.options.wait_for_agents:
            missing += [f"agent {n}" for n in self.engine.names if n not in self.live_agents]
        return missing

    def _wait_for_start(self) -> None:
        """Before the first step: every observer, and in lockstep every robot's agent."""
        last_log = time.monotonic()
        while (missing := self._missing()) and not self.stop_requested:
            item = self.inbox.get(timeout=WAIT_LOG_PERIOD_S)
            if item is not None:
                self._handle(item)
            elif time.monotonic() - last_log >= WAIT_LOG_PERIOD_S:
                log.info("waiting for %s", ", ".join(missing))
                last_log = time.monotonic()
        for face in self.faces:
            face.refresh_matching()
        self.clock_matched = self.clock_pub.matching_status.matching

    def _run_lockstep(self) -> None:
        names = self.engine.names
        while not self._done():
            awaited = {n for n in names if n in self.live_agents}
            self._publish_tick()
            waited = 0.0
            while awaited and not self.stop_requested:
                item = self.inbox.get(timeout=WAIT_LOG_PERIOD_S)
                if item is None:
                    waited += WAIT_LOG_PERIOD_S
                    log.info(
                        "tick %d: waiting %.0f s for %s", self.engine.tick, waited, sorted(awaited)
                    )
                    continue
                answered = self._handle(item)
                if answered is not None:
                    awaited.discard(answered)
                awaited &= self.live_agents
            if self.stop_requested:
                break
            self._step()

    def _run_realtime(self, rtf: float) -> None:
        period = self.cfg.world.dt / rtf
        deadline = time.monotonic()
        while not self._done():
            self._publish_tick()
            deadline += period
            while not self.stop_requested:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                item = self.inbox.get(timeout=left)
                if item is not None:
                    self._handle(item)
            self._drain()
            if self.stop_requested:
                break
            self._step()
            lag = time.monotonic() - deadline
            if lag > 10 * period:
                log.warning("real time lags by %.2f s; resetting the schedule", lag)
                deadline = time.monotonic()


def _answer(key: str, payload: bytes) -> Any:
    def on_query(query: zenoh.Query) -> None:
        query.reply(key, payload)

    return on_query


def run_simulator(cfg: SwarmConfig, options: SimOptions) -> int:
    """Run a world until its duration or a signal; return the process exit code."""
    if options.rtf is not None and not (options.rtf > 0 and math.isfinite(options.rtf)):
        raise ValueError("--rtf must be a positive number or 'max'")
    driver = SimDriver(cfg, options)
    driver.install_signal_handlers()
    return driver.run()

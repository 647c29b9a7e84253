"""The agent process: wires one robot's key space on Zenoh to an :class:`AgentCore`.

It knows nothing of the simulator. It waits for its robot to appear (the robot's
liveliness token), asks for the sonar geometry, declares its own token, and then answers
every sense frame with a velocity command. It exits cleanly when the world ends (the
world state says so, or the simulator's token goes) or on SIGINT/SIGTERM. A client that
loses its router sees every token go: it waits for the router to come back, and leaves
only when the router is there and the simulator's token stays gone.
"""

from __future__ import annotations

import logging
import signal
import time
from dataclasses import dataclass
from typing import Any

import zenoh

from agents.behaviors import Sonars
from agents.core import AgentCore, agent_rng
from agents.exchange import KnowledgeExchange
from swarm.config import SwarmConfig
from swarm.drops import DropCounter
from swarm.keys import WorldKeys
from swarm.messages import MessageError, SenseFrame, SonarGeometry, WorldState, decode
from swarm.transport import (
    Endpoints,
    Inbound,
    Inbox,
    close_session,
    declare_liveliness_watch,
    open_session,
)

log = logging.getLogger("swarm.agent")

GEOMETRY_TIMEOUT_S = 2.0
WAIT_LOG_PERIOD_S = 5.0
SIM_GONE_GRACE_S = 1.0  # with a router: how long the simulator's token must stay gone


@dataclass(frozen=True)
class AgentOptions:
    robot: str
    mode: str = "rl"
    seed: int = 1
    world_id: str = "default"
    endpoints: Endpoints = Endpoints()


class AgentProcess:
    def __init__(self, cfg: SwarmConfig, options: AgentOptions) -> None:
        self.cfg = cfg
        self.options = options
        self.keys = WorldKeys(options.world_id)
        self.robot = self.keys.robot(options.robot)
        self.inbox = Inbox()
        self.drops = DropCounter(log)
        self.stop_requested = False
        self.core: AgentCore | None = None
        self.skipped_frames = 0
        self.last_world_state: tuple[int, float] | None = None
        self.sim_gone_at: float | None = None  # when the simulator's token went (router)
        self.router_lost = False

    def request_stop(self, *_: Any) -> None:
        self.stop_requested = True
        self.inbox.wake("stop")

    def install_signal_handlers(self) -> None:
        signal.signal(signal.SIGTERM, self.request_stop)
        signal.signal(signal.SIGINT, self.request_stop)

    def run(self) -> int:
        session = open_session(self.options.endpoints)
        declared: list[Any] = []
        try:
            return self._run(session, declared)
        finally:
            close_session(session, declared)

    def _run(self, session: zenoh.Session, declared: list[Any]) -> int:
        rk = self.robot
        block = zenoh.CongestionControl.BLOCK
        declared.append(session.declare_subscriber(rk.sense, self.inbox.callback("sense")))
        declared.append(
            session.declare_subscriber(self.keys.world_state, self.inbox.callback("world"))
        )
        declared.append(declare_liveliness_watch(session, self.keys.alive_sim, self.inbox, "sim"))
        declared.append(declare_liveliness_watch(session, rk.alive_robot, self.inbox, "robot"))
        cmd_vel = session.declare_publisher(rk.cmd_vel, congestion_control=block, express=True)
        cmd_task = session.declare_publisher(rk.cmd_task, congestion_control=block)
        telemetry = session.declare_publisher(rk.telemetry, congestion_control=block)
        declared += [cmd_vel, cmd_task, telemetry]

        geometry = self._join(session)
        if geometry is None:
            return 0
        exchange = None
        if self.options.mode == "hybrid":
            seed, name = self.options.seed, rk.name
            exchange = KnowledgeExchange(
                session,
                self.keys,
                rk,
                self.cfg,
                lambda stream: agent_rng(seed, name, stream),
                self.drops,
            )
            declared.append(exchange)  # undeclared before the session closes
        self.core = core = AgentCore(
            self.cfg,
            self.options.mode,
            self.options.seed,
            rk.name,
            Sonars.from_geometry(geometry),
            exchange=exchange,
            ticks_per_second=round(1 / self.cfg.world.dt),
        )
        declared.append(session.liveliness().declare_token(rk.alive_agent))
        log.info(
            "agent for %s is live (mode %s, seed %d)", rk.name, self.options.mode, self.options.seed
        )

        end: tuple[int, float] | None = None
        had_router = bool(session.info.routers_zid())
        publishers = (cmd_vel, cmd_task, telemetry)
        while not self.stop_requested:
            first = self.inbox.get(timeout=None if self.sim_gone_at is None else 0.25)
            # Whatever queued up while we were busy: answer only the newest sense frame.
            # In lockstep there is never more than one; when an agent joins late or falls
            # behind the real-time clock, older frames are history.
            newest = None
            for item in (first, *self.inbox.drain()) if first is not None else ():
                if item.tag == "sense":
                    if newest is not None:
                        self.skipped_frames += 1
                    newest = item
                elif item.tag == "world" and self._world_ended(item.payload):
                    log.info("world %s ended; agent for %s exits", self.keys.world, rk.name)
                    end = self.last_world_state
                    self.stop_requested = True
                elif item.tag == "sim" and item.alive and self.sim_gone_at is not None:
                    log.info("simulator is back; agent for %s carries on", rk.name)
                    self.sim_gone_at, self.router_lost = None, False
                elif item.tag == "sim" and not item.alive and had_router:
                    self.sim_gone_at = time.monotonic()  # our link, or the simulator?
                elif item.tag == "sim" and not item.alive:
                    log.info("simulator is gone; agent for %s exits", rk.name)
                    self.stop_requested = True
            self._check_sim_gone(session)
            if newest is not None and not self.stop_requested:
                self._answer(core, newest, *publishers)
        if self.skipped_frames or self.drops.total:
            log.info("skipped %d old frames; dropped %s", self.skipped_frames, self.drops.as_dict())
        if core.last_frame is not None:
            final = core.telemetry(core.last_frame, False, final=True, at=end)
            telemetry.put(final.encode())
        return 0

    def _check_sim_gone(self, session: zenoh.Session) -> None:
        """The simulator's token went: leave if it stays gone while the router is there."""
        if self.sim_gone_at is None:
            return
        now = time.monotonic()
        if not session.info.routers_zid():
            if not self.router_lost:
                log.warning("lost the router; agent for %s waits for it", self.robot.name)
            self.router_lost, self.sim_gone_at = True, now
        elif now - self.sim_gone_at >= SIM_GONE_GRACE_S:
            log.info("simulator is gone; agent for %s exits", self.robot.name)
            self.stop_requested = True

    def _join(self, session: zenoh.Session) -> SonarGeometry | None:
        """Wait for the robot to appear, then ask for its sonar geometry (Player's request).

        Returns None when asked to stop, or when the world ends before the agent joined.
        """
        robot_alive = False
        while not self.stop_requested:
            if robot_alive:
                geometry = self._ask_geometry(session)
                if geometry is not None:
                    return geometry
                log.info("no sonar geometry from %s yet; asking again", self.robot.name)
            item = self.inbox.get(timeout=0 if robot_alive else WAIT_LOG_PERIOD_S)
            if item is None:
                if not robot_alive:
                    log.info("waiting for robot %s to appear", self.robot.name)
            elif item.tag == "robot":
                robot_alive = item.alive
            elif item.tag == "world" and self._world_ended(item.payload):
                log.info("world %s ended before the agent joined", self.keys.world)
                return None
        return None

    def _world_ended(self, payload: bytes) -> bool:
        try:
            state = decode(WorldState, payload)
        except MessageError as exc:
            self.drops.drop("invalid", self.keys.world_state, str(exc))
            return False
        self.last_world_state = (state.tick, state.time)
        return state.state == "ended"

    def _answer(
        self, core: AgentCore, item: Inbound, cmd_vel: Any, cmd_task: Any, telemetry: Any
    ) -> None:
        """Decode one sense frame and publish the core's answer to it."""
        try:
            frame = decode(SenseFrame, item.payload)
        except MessageError as exc:
            self.drops.drop("invalid", item.key, str(exc))
            return
        if len(frame.sonar.ranges) != len(core.sonars.cos):
            self.drops.drop("invalid", item.key, "sonar count differs from the geometry")
            return
        out = core.on_sense(frame)
        # Exchange before answering: in lockstep the world cannot step past this tick
        # until every exchange of the tick is over, which keeps the exchange deterministic.
        core.exchange.after_frame(core, frame)
        if out.telemetry is not None:
            telemetry.put(out.telemetry.encode())
        if out.task is not None:
            cmd_task.put(out.task.encode())
        cmd_vel.put(out.velocity.encode())

    def _ask_geometry(self, session: zenoh.Session) -> SonarGeometry | None:
        for reply in session.get(self.robot.sonar_geometry, timeout=GEOMETRY_TIMEOUT_S):
            if reply.ok is None:
                continue
            try:
                return decode(SonarGeometry, reply.ok.payload.to_bytes())
            except MessageError as exc:
                self.drops.drop("invalid", self.robot.sonar_geometry, str(exc))
        return None


def run_agent(cfg: SwarmConfig, options: AgentOptions) -> int:
    """Run one agent until its world ends or a signal; return the process exit code."""
    process = AgentProcess(cfg, options)
    process.install_signal_handlers()
    return process.run()

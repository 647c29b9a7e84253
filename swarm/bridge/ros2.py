"""``swarm bridge ros2``: one real robot's ROS 2 driver behind the robot key space.

The bridge plays the simulator's part for one robot, in real time. It declares the
robot's liveliness token once the driver's odometry and sonar arrive, answers the sonar
geometry query with a real Pioneer 2DX's sonar poses, and publishes a sense frame every
``world.dt`` of wall-clock time from the driver's latest readings and the emulator's
levels. Each velocity command is clamped to the robot's limits and sent on at once as a
Twist; without a command for ``robot.watchdog_s`` it sends a zero Twist. It never owns
the world unless told to (``--own-world``): then it also declares the simulator's token
and publishes the world state and clock, so that agents end with it.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import Any

import zenoh

from swarm.bridge import cdr
from swarm.bridge.emulator import Emulator
from swarm.bridge.geometry import Pose2D, real_sonar_poses, sonar_geometry
from swarm.bridge.inputs import DriverInputs
from swarm.bridge.topics import RosKeys
from swarm.config import SwarmConfig, config_to_dict
from swarm.drops import DropCounter
from swarm.inbox import Inbound, Inbox
from swarm.keys import WorldKeys
from swarm.messages import (
    Clock,
    MessageError,
    Odometry,
    TaskCommand,
    VelocityCommand,
    WorldState,
    decode,
)
from swarm.signals import on_stop_signal
from swarm.transport import (
    Endpoints,
    close_session,
    declare_liveliness_watch,
    open_session,
)

log = logging.getLogger("swarm.bridge")

PEER_STALE_S = 1.0  # another robot's pose older than this is not seen by the finder
ENABLE_MOTORS_TIMEOUT_S = 5.0
ENABLE_MOTORS_RETRY_S = 1.0  # between calls of enable_motors until the driver answers
WAIT_LOG_PERIOD_S = 5.0


@dataclass(frozen=True)
class BridgeOptions:
    robot: str
    namespace: str
    driver: str = "rosaria"
    world_id: str = "default"
    seed: int = 1
    origin: tuple[float, float, float] | None = None  # world pose of the odom frame
    own_world: bool = False
    duration: float | None = None  # wall-clock s; None: until stopped
    stale_s: float = 1.0
    enable_motors: bool = True
    endpoints: Endpoints = Endpoints()


def clamp(v: float, w: float, max_v: float, max_w: float) -> tuple[float, float]:
    """A command within the robot's speed limits."""
    return min(max(v, -max_v), max_v), min(max(w, -max_w), max_w)


class _Streams:
    """The driver-style streams (odom, sonar, ...), published while someone listens."""

    NAMES = ("odom", "sonar", "fiducials", "power", "task_state")

    def __init__(self, session: zenoh.Session, rk: Any) -> None:
        block = zenoh.CongestionControl.BLOCK
        self.pubs = {
            n: session.declare_publisher(getattr(rk, n), congestion_control=block)
            for n in self.NAMES
        }
        self.matched = dict.fromkeys(self.NAMES, False)
        self.listeners = [p.declare_matching_listener(self._on(n)) for n, p in self.pubs.items()]

    def _on(self, name: str) -> Any:
        def on_status(status: zenoh.MatchingStatus) -> None:
            self.matched[name] = status.matching

        return on_status

    def put(self, name: str, payload: bytes) -> None:
        if self.matched[name]:
            self.pubs[name].put(payload)

    def undeclare(self) -> None:
        for entity in (*self.listeners, *self.pubs.values()):
            entity.undeclare()


class Ros2Bridge:
    """Runs the bridge of one robot until stopped (or its duration is over)."""

    def __init__(self, cfg: SwarmConfig, options: BridgeOptions) -> None:
        self.cfg = cfg
        self.options = options
        self.model = cfg.world.robot
        self.ros = RosKeys.of(options.namespace, options.driver)
        self.keys = WorldKeys(options.world_id)
        self.rk = self.keys.robot(options.robot)
        self.inbox = Inbox()
        self.drops = DropCounter(log)
        w = cfg.world
        origin = options.origin or (w.width / 2, w.height / 2, 0.0)
        self.inputs = DriverInputs(
            self.ros, self.model, real_sonar_poses(self.model), Pose2D(*origin), self.drops, log
        )
        self.emulator = Emulator(w, options.robot, options.seed, None)
        self.stop_requested = False
        self.tick = 0
        self.agent_live = False
        self.clock_running = False
        self.last_command = -math.inf
        self.motors_commanded = False
        self.forwarded = 0
        self.peers: dict[str, tuple[float, float, float]] = {}  # name -> (x, y, arrival)
        self.ticks_per_second = round(1.0 / w.dt)
        self.robot_token: Any = None

    def request_stop(self, *_: Any) -> None:
        self.stop_requested = True
        self.inbox.wake("stop")

    def install_signal_handlers(self) -> None:
        on_stop_signal(self.request_stop)

    def run(self) -> int:
        session = open_session(self.options.endpoints)
        declared: list[Any] = []
        try:
            return self._run(session, declared)
        finally:
            close_session(session, declared)

    # ---- set-up ---------------------------------------------------------------------------

    def _run(self, session: zenoh.Session, declared: list[Any]) -> int:
        rk, ros, block = self.rk, self.ros, zenoh.CongestionControl.BLOCK
        self.session = session
        self.twist = session.declare_publisher(ros.cmd_vel, congestion_control=block, express=True)
        declared.append(self.twist)
        for key in (ros.pose, ros.sonar, ros.battery):
            declared.append(session.declare_subscriber(key, self.inbox.callback("ros")))
        declared.append(session.declare_subscriber(rk.cmd_vel, self.inbox.callback("cmd_vel")))
        declared.append(session.declare_subscriber(rk.cmd_task, self.inbox.callback("cmd_task")))
        declared.append(
            session.declare_subscriber(
                f"{self.keys.prefix}/robot/*/odom", self.inbox.callback("peer")
            )
        )
        declared.append(declare_liveliness_watch(session, rk.alive_agent, self.inbox, "agent"))
        geometry = sonar_geometry(self.model).encode()

        def on_geometry(query: zenoh.Query) -> None:
            query.reply(rk.sonar_geometry, geometry)

        declared.append(session.declare_queryable(rk.sonar_geometry, on_geometry))
        self.sense = session.declare_publisher(rk.sense, congestion_control=block, express=True)
        self.status = session.declare_publisher(rk.status, congestion_control=block)
        self.event = session.declare_publisher(rk.event, congestion_control=block)
        self.streams = _Streams(session, rk)
        declared += [self.sense, self.status, self.event, self.streams]
        if self.options.own_world:
            self.world_pub = session.declare_publisher(
                self.keys.world_state, congestion_control=block
            )
            self.clock_pub = session.declare_publisher(self.keys.clock)
            declared += [self.world_pub, self.clock_pub]
            declared.append(session.liveliness().declare_token(self.keys.alive_sim))
        self.motors_enabled = not (self.options.enable_motors and ros.enable_motors)
        self.next_enable = time.monotonic()
        log.info(
            "bridge for %s: %s driver on %s/*, world %s",
            rk.name,
            ros.driver.name,
            ros.namespace or "(no namespace)",
            self.keys.world,
        )
        try:
            self._loop(session, declared)
        finally:
            self._finish()
        return 0

    def _enable_motors(self, session: zenoh.Session, key: str, now: float) -> None:
        """Call the driver's enable_motors service (a Zenoh queryable through
        zenoh-bridge-ros2dds) without waiting for the answer; again every second until it
        answers: the driver's service may not be known to our session yet."""
        if self.motors_enabled or now < self.next_enable:
            return
        self.next_enable = now + ENABLE_MOTORS_RETRY_S

        def on_reply(reply: zenoh.Reply) -> None:
            if reply.ok is not None:
                if not self.motors_enabled:
                    log.info("motors enabled (%s answered)", key)
                self.motors_enabled = True
            else:
                log.warning("%s failed: %s", key, reply.err.payload.to_string())

        session.get(key, on_reply, payload=cdr.encode_empty(), timeout=ENABLE_MOTORS_TIMEOUT_S)

    # ---- the loop ---------------------------------------------------------------------------

    def _loop(self, session: zenoh.Session, declared: list[Any]) -> None:
        period = self.cfg.world.dt
        started = time.monotonic()
        deadline = started
        last_wait_log = started
        while not self.stop_requested:
            now = time.monotonic()
            d = self.options.duration
            if d is not None and now - started >= d:
                log.info("duration of %.1f s is over", d)
                break
            left = deadline - now
            if left > 0:
                item = self.inbox.get(timeout=left)
                if item is not None:
                    self._handle(item, time.monotonic())
                continue
            deadline += period
            if now - deadline > 10 * period:
                deadline = now
            if self.ros.enable_motors:
                self._enable_motors(session, self.ros.enable_motors, now)
            self._watchdog(now)
            if not self.inputs.fresh(now, self.options.stale_s):
                if self.clock_running:
                    log.warning("no fresh odometry and sonar from the driver: pausing the robot")
                    self.clock_running = False
                elif now - last_wait_log >= WAIT_LOG_PERIOD_S:
                    log.info(
                        "waiting for odometry and sonar on %s, %s", self.ros.pose, self.ros.sonar
                    )
                    last_wait_log = now
                continue
            if self.robot_token is None:
                self.robot_token = session.liveliness().declare_token(self.rk.alive_robot)
                declared.append(self.robot_token)
                log.info("robot %s is live", self.rk.name)
            if not self.agent_live and self.tick == 0:
                continue  # the clock starts with the first agent
            if not self.clock_running:
                self.clock_running = True
                if self.tick == 0 and self.options.own_world:
                    self._world_state("running")
            self._publish_tick(now)

    def _handle(self, item: Inbound, now: float) -> None:
        if item.tag == "ros":
            self.inputs.on_sample(item.key, item.payload, now)
        elif item.tag == "cmd_vel":
            self._on_velocity(item, now)
        elif item.tag == "cmd_task":
            try:
                self.emulator.actuator = decode(TaskCommand, item.payload).on
            except MessageError as exc:
                self.drops.drop("invalid", item.key, str(exc))
        elif item.tag == "peer":
            self._on_peer(item, now)
        elif item.tag == "agent":
            if item.alive and not self.agent_live:
                log.info("agent for %s is live", self.rk.name)
            elif not item.alive and self.agent_live:
                log.warning("agent for %s is gone; the watchdog stops the robot", self.rk.name)
            self.agent_live = item.alive

    def _on_velocity(self, item: Inbound, now: float) -> None:
        try:
            cmd = decode(VelocityCommand, item.payload)
        except MessageError as exc:
            self.drops.drop("invalid", item.key, str(exc))
            return
        v, w = clamp(cmd.v, cmd.w, self.model.max_v, self.model.max_w)
        self.twist.put(cdr.encode_twist(v, w))
        self.last_command = now
        self.motors_commanded = True
        self.forwarded += 1

    def _on_peer(self, item: Inbound, now: float) -> None:
        name = self.keys.robot_of(item.key)
        if name is None or name == self.rk.name:
            return
        try:
            odom = decode(Odometry, item.payload)
        except MessageError as exc:
            self.drops.drop("invalid", item.key, str(exc))
            return
        self.peers[name] = (odom.x, odom.y, now)

    def _watchdog(self, now: float) -> None:
        """The motor watchdog: a zero Twist once commands stop for watchdog_s."""
        if self.motors_commanded and now - self.last_command > self.model.watchdog_s:
            log.info("no command for %.1f s: stopping the motors", self.model.watchdog_s)
            self.twist.put(cdr.encode_twist(0.0, 0.0))
            self.motors_commanded = False

    # ---- publishing ---------------------------------------------------------------------------

    def _publish_tick(self, now: float) -> None:
        t = self.tick * self.cfg.world.dt
        odom = self.inputs.odometry(t)
        sonar = self.inputs.sonar(t)
        others = [(x, y) for x, y, at in self.peers.values() if now - at <= PEER_STALE_S]
        frame = self.emulator.sense(self.tick, t, odom, sonar, others)
        if self.options.own_world:
            self.clock_pub.put(Clock(self.tick, t).encode())
        self.streams.put("odom", odom.encode())
        self.streams.put("sonar", sonar.encode())
        self.streams.put("fiducials", frame.fiducials.encode())
        self.streams.put("power", frame.power.encode())
        self.streams.put("task_state", frame.task.encode())
        if self.tick % self.ticks_per_second == 0:
            self.status.put(self._status(t, odom, now).encode())
        self.sense.put(frame.encode())
        for event in self.emulator.step(odom.x, odom.y, t):
            self.event.put(event.encode())
            if event.event == "death":
                log.info("%s died (emulated) at t=%.1f s", self.rk.name, t)
        self.tick += 1

    def _status(self, t: float, odom: Odometry, now: float) -> Any:
        commanded = now - self.last_command <= self.model.watchdog_s
        return self.emulator.status(t, odom, commanded)

    def _world_state(self, state: str) -> None:
        info = {"world": config_to_dict(self.cfg.world), "bridge": self.ros.driver.name}
        info["dropped"] = self.drops.as_dict()
        msg = WorldState(
            state,
            self.tick,
            self.tick * self.cfg.world.dt,
            self.options.seed,
            self.cfg.world.dt,
            (self.rk.name,),
            "realtime",
            info,
        )
        self.world_pub.put(msg.encode())

    def _finish(self) -> None:
        """Stop the motors; report; end the world if the bridge owns it."""
        self.twist.put(cdr.encode_twist(0.0, 0.0))
        if self.options.own_world:
            self._world_state("ended")
        if self.inputs.pose is not None and self.tick > 0:
            t = self.tick * self.cfg.world.dt
            self.status.put(self._status(t, self.inputs.odometry(t), time.monotonic()).encode())
        log.info(
            "bridge for %s stops after %d ticks; %d commands forwarded; drops: %s",
            self.rk.name,
            self.tick,
            self.forwarded,
            self.drops.as_dict() or 0,
        )


def run_bridge(cfg: SwarmConfig, options: BridgeOptions) -> int:
    """Run a ROS 2 bridge until a signal or its duration; return the exit code."""
    if options.duration is not None and not (
        options.duration > 0 and math.isfinite(options.duration)
    ):
        raise ValueError("--duration must be a positive number of seconds")
    bridge = Ros2Bridge(cfg, options)
    bridge.install_signal_handlers()
    return bridge.run()

"""An unchanged agent drives a stand-in ROS 2 robot through ``swarm bridge ros2``.

The stand-in (tests/standin_ros2_robot.py) speaks raw CDR on the keys zenoh-bridge-ros2dds
would give a RosAria driver in namespace ``pioneer1``; the test's own session watches
both sides: the driver's keys (read with rosbags directly) and the robot key space.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rosbags.typesys import Stores, get_typestore

from swarm.inbox import Inbox
from swarm.keys import WorldKeys
from swarm.messages import SenseFrame, VelocityCommand, decode
from swarm.transport import Endpoints, close_session, open_session
from tests.procs import ProcessGroup, new_endpoint
from tests.standin_ros2_robot import odometry_cdr, twist_of

STANDIN = Path(__file__).resolve().parent / "standin_ros2_robot.py"
NS = "pioneer1"
ORIGIN = (4.0, 3.0)  # --start-pose: the stand-in's odom origin in the arena, facing +x
TS = get_typestore(Stores.ROS2_HUMBLE)
DEADLINE_S = 60.0


def start_standin(procs: ProcessGroup, endpoint: str) -> subprocess.Popen[bytes]:
    """The stand-in robot, registered with the group so that it is stopped by PID."""
    procs.logs.mkdir(parents=True, exist_ok=True)
    with (procs.logs / "standin.log").open("wb") as fh:
        proc = subprocess.Popen(
            [sys.executable, str(STANDIN), "--listen", endpoint, "--ns", NS],
            stdout=fh,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
            start_new_session=True,
        )
    procs.procs["standin"] = proc
    return proc


class Watch:
    """The test's session on both sides of the bridge."""

    def __init__(self, endpoints: tuple[str, ...], world_id: str) -> None:
        self.rk = WorldKeys(world_id).robot("r0")
        self.session = open_session(Endpoints(connect=endpoints))
        self.inbox = Inbox()
        self.twists: list[tuple[float, float]] = []
        self.poses: list[tuple[float, float]] = []  # the stand-in's own odometry
        self.frames: list[SenseFrame] = []
        self.answered: set[int] = set()  # ticks of the agent's velocity commands
        self.entities: list[Any] = [
            self.session.declare_subscriber(f"{NS}/cmd_vel", self.inbox.callback("twist")),
            self.session.declare_subscriber(f"{NS}/pose", self.inbox.callback("pose")),
            self.session.declare_subscriber(self.rk.sense, self.inbox.callback("sense")),
            self.session.declare_subscriber(self.rk.cmd_vel, self.inbox.callback("cmd")),
        ]

    def _take(self, timeout: float) -> None:
        item = self.inbox.get(timeout=timeout)
        if item is None:
            return
        try:  # the test itself puts bad samples on some of these keys
            if item.tag == "twist":
                self.twists.append(twist_of(item.payload))
            elif item.tag == "pose":
                p = TS.deserialize_cdr(item.payload, "nav_msgs/msg/Odometry").pose.pose.position
                self.poses.append((float(p.x), float(p.y)))
            elif item.tag == "sense":
                self.frames.append(decode(SenseFrame, item.payload))
            elif item.tag == "cmd":
                self.answered.add(decode(VelocityCommand, item.payload).tick)
        except Exception:
            return

    def wait_for(self, condition: Callable[[], bool], what: str) -> None:
        deadline = time.monotonic() + DEADLINE_S
        while not condition():
            left = deadline - time.monotonic()
            assert left > 0, f"timed out waiting for {what}"
            self._take(min(left, 0.2))

    def close(self) -> None:
        close_session(self.session, self.entities)


def _start(procs: ProcessGroup, world_id: str) -> tuple[str, str]:
    robot_ep, swarm_ep = new_endpoint(), new_endpoint()
    start_standin(procs, robot_ep)
    procs.start(
        "bridge",
        *("bridge", "ros2", "--robot", "r0", "--ros-namespace", NS, "--world-id", world_id),
        *("--own-world", "--start-pose", f"{ORIGIN[0]},{ORIGIN[1]},0"),
        *("--connect", robot_ep, "--listen", swarm_ep),
    )
    procs.start("agent", "agent", "--robot", "r0", "--world-id", world_id, "--connect", swarm_ep)
    return robot_ep, swarm_ep


def _moved(frame: SenseFrame) -> float:
    return math.hypot(frame.odom.x - ORIGIN[0], frame.odom.y - ORIGIN[1])


def test_an_unchanged_agent_drives_the_stand_in_and_sees_its_odometry(procs):
    watch = Watch(_start(procs, "bridged"), "bridged")
    try:
        # The agent's commands reach the robot as Twists, within the Pioneer's limits...
        watch.wait_for(lambda: any(v != 0.0 for v, _ in watch.twists), "a moving Twist")
        assert all(abs(v) <= 0.5 and abs(w) <= math.pi / 2 + 1e-9 for v, w in watch.twists)
        # ...the stand-in moves...
        watch.wait_for(lambda: any(math.hypot(*p) > 0.2 for p in watch.poses), "motion")
        # ...and its odometry comes back to the agent in sense frames the agent answers.
        watch.wait_for(
            lambda: any(_moved(f) > 0.2 and f.tick in watch.answered for f in watch.frames),
            "a sense frame with the moved pose, answered by the agent",
        )
        frame = next(f for f in watch.frames if _moved(f) > 0.2 and f.tick in watch.answered)
        assert any(
            math.hypot(ORIGIN[0] + x - frame.odom.x, ORIGIN[1] + y - frame.odom.y) < 1e-9
            for x, y in watch.poses
        ), "the frame's odometry is one of the stand-in's poses, in the world frame"
        assert len(frame.sonar.ranges) == 8 and all(0 < r <= 5.0 for r in frame.sonar.ranges)
        assert frame.power.levels[0] < 1.0  # the emulated tanks drain
        assert "motors enabled" in procs.log("standin")
        # Stopping the bridge ends the world: the agent exits, the motors get a zero Twist.
        procs.procs["bridge"].send_signal(signal.SIGTERM)
        assert procs.wait("bridge", timeout=30) == 0, procs.log("bridge")
        assert procs.wait("agent", timeout=30) == 0, procs.log("agent")
        watch.wait_for(lambda: watch.twists[-1] == (0.0, 0.0), "a zero Twist at the end")
        assert "drops: 0" in procs.log("bridge")
    finally:
        watch.close()


def test_bad_samples_are_dropped_and_the_watchdog_stops_a_robot_without_agent(procs):
    watch = Watch(_start(procs, "dropped"), "dropped")
    try:
        watch.wait_for(lambda: any(v != 0.0 for v, _ in watch.twists), "a moving Twist")
        bad = [b"garbage", odometry_cdr(math.nan, 0.0, 0.0, 0.0, 0.0, 0.0), b"\x00\x01\x00\x00"]
        for payload in bad:
            watch.session.put(f"{NS}/pose", payload)
        watch.session.put(f"{NS}/sonar", b"\x00\x01\x00\x00\xff\xff\xff\xff")
        watch.session.put(watch.rk.cmd_vel, b"\xc1 not msgpack")
        ticks = len(watch.frames)
        watch.wait_for(
            lambda: (
                "dropped sample on pioneer1/pose" in procs.log("bridge")
                and "dropped sample on pioneer1/sonar" in procs.log("bridge")
                and f"dropped sample on {watch.rk.cmd_vel}" in procs.log("bridge")
            ),
            "the bridge to log its drops",
        )
        watch.wait_for(lambda: len(watch.frames) > ticks + 5, "sense frames after the drops")
        # The agent dies hard: the bridge's watchdog sends a zero Twist 0.5 s later.
        procs.procs["agent"].kill()
        procs.wait("agent", timeout=30)
        watch.wait_for(
            lambda: "stopping the motors" in procs.log("bridge") and watch.twists[-1] == (0, 0),
            "the watchdog's zero Twist",
        )
        assert procs.procs["bridge"].poll() is None, "the bridge survives bad input"
        procs.procs["bridge"].send_signal(signal.SIGTERM)
        assert procs.wait("bridge", timeout=30) == 0, procs.log("bridge")
    finally:
        watch.close()

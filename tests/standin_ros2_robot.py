"""A stand-in for a Pioneer running RosAria behind zenoh-bridge-ros2dds, for the tests.

It speaks raw CDR (built with rosbags directly, independently of ``swarm.bridge``) on
the keys zenoh-bridge-ros2dds would use for a driver in namespace NS: it takes
``NS/cmd_vel`` (geometry_msgs/Twist), integrates a unicycle with the Pioneer's
acceleration limits and RosAria's 0.6 s command timeout, and publishes ``NS/pose``
(nav_msgs/Odometry), ``NS/sonar`` (sensor_msgs/PointCloud, 16 echoes in ARIA's sonar
order, ray-cast against a box of walls) and ``NS/battery_state_of_charge``
(std_msgs/Float32) at 10 Hz. It answers ``NS/enable_motors``.

    python tests/standin_ros2_robot.py --listen tcp/127.0.0.1:PORT --ns NS
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_typestore

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from swarm.transport import Endpoints, close_session, open_session  # noqa: E402

TS = get_typestore(Stores.ROS2_HUMBLE)
T = TS.types
# ARIA's p2dx sonar table (mm, mm, deg), sonar 0 at the front left.
SONARS = (
    (69, 136, 90), (114, 119, 50), (148, 78, 30), (166, 27, 10),
    (166, -27, -10), (148, -78, -30), (114, -119, -50), (69, -136, -90),
    (-157, 136, 90), (-203, 119, 130), (-237, 78, 150), (-255, 27, 170),
    (-255, -27, -170), (-237, -78, -150), (-203, -119, -130), (-157, -136, -90),
)  # fmt: skip
MAX_RANGE = 5.0
RATE_HZ = 10.0
CMD_TIMEOUT_S = 0.6
ACCEL_V, ACCEL_W = 0.3, math.radians(100.0)


def header(stamp: float, frame: str) -> object:
    sec = int(stamp)
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=int((stamp - sec) * 1e9)),
        frame_id=frame,
    )


def odometry_cdr(x: float, y: float, yaw: float, v: float, w: float, stamp: float) -> bytes:
    vec = T["geometry_msgs/msg/Vector3"]
    pose = T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
        orientation=T["geometry_msgs/msg/Quaternion"](
            x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
        ),
    )
    twist = T["geometry_msgs/msg/Twist"](
        linear=vec(x=v, y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=w)
    )
    msg = T["nav_msgs/msg/Odometry"](
        header=header(stamp, "odom"),
        child_frame_id="base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)),
    )
    return bytes(TS.serialize_cdr(msg, "nav_msgs/msg/Odometry"))


def point_cloud_cdr(points: list[tuple[float, float]], stamp: float) -> bytes:
    p32 = T["geometry_msgs/msg/Point32"]
    msg = T["sensor_msgs/msg/PointCloud"](
        header=header(stamp, "base_link"),
        points=[p32(x=float(x), y=float(y), z=0.0) for x, y in points],
        channels=[],
    )
    return bytes(TS.serialize_cdr(msg, "sensor_msgs/msg/PointCloud"))


def float32_cdr(value: float) -> bytes:
    return bytes(TS.serialize_cdr(T["std_msgs/msg/Float32"](data=value), "std_msgs/msg/Float32"))


def twist_of(raw: bytes) -> tuple[float, float]:
    msg = TS.deserialize_cdr(raw, "geometry_msgs/msg/Twist")
    return float(msg.linear.x), float(msg.angular.z)


def wall_distance(ox: float, oy: float, a: float, box: tuple[float, ...]) -> float:
    """Distance from (ox, oy) along heading a to the inside of an axis-aligned box."""
    xmin, ymin, xmax, ymax = box
    c, s = math.cos(a), math.sin(a)
    ts = []
    if c > 1e-9:
        ts.append((xmax - ox) / c)
    if c < -1e-9:
        ts.append((xmin - ox) / c)
    if s > 1e-9:
        ts.append((ymax - oy) / s)
    if s < -1e-9:
        ts.append((ymin - oy) / s)
    return max(0.0, min(min(ts), MAX_RANGE))


def sonar_points(
    x: float, y: float, yaw: float, box: tuple[float, ...]
) -> list[tuple[float, float]]:
    """RosAria's echoes: each sonar's pose plus its range along its axis, robot frame."""
    c, s = math.cos(yaw), math.sin(yaw)
    out = []
    for sx_mm, sy_mm, deg in SONARS:
        sx, sy, a = sx_mm / 1000, sy_mm / 1000, math.radians(deg)
        r = wall_distance(x + c * sx - s * sy, y + s * sx + c * sy, yaw + a, box)
        out.append((sx + r * math.cos(a), sy + r * math.sin(a)))
    return out


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--listen", required=True)
    parser.add_argument("--ns", required=True)
    parser.add_argument("--box", default="-3.5,-2.5,3.5,2.5", help="walls in the odom frame")
    args = parser.parse_args()
    box = tuple(float(v) for v in args.box.split(","))
    ns = args.ns
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    lock = threading.Lock()
    target = {"v": 0.0, "w": 0.0, "at": -math.inf, "count": 0}

    def on_cmd(sample: object) -> None:
        try:
            v, w = twist_of(sample.payload.to_bytes())
        except Exception as exc:  # a stand-in ignores what it cannot read, like a driver
            print(f"bad cmd_vel: {exc}", flush=True)
            return
        with lock:
            target.update(v=v, w=w, at=time.monotonic(), count=target["count"] + 1)

    def on_enable(query: object) -> None:
        print("motors enabled", flush=True)
        query.reply(
            f"{ns}/enable_motors",
            bytes(TS.serialize_cdr(T["std_msgs/msg/Empty"](), "std_msgs/msg/Empty")),
        )

    session = open_session(Endpoints(listen=(args.listen,)))
    entities: list = []
    try:
        entities.append(session.declare_subscriber(f"{ns}/cmd_vel", on_cmd))
        entities.append(session.declare_queryable(f"{ns}/enable_motors", on_enable))
        pose_pub = session.declare_publisher(f"{ns}/pose")
        sonar_pub = session.declare_publisher(f"{ns}/sonar")
        battery_pub = session.declare_publisher(f"{ns}/battery_state_of_charge")
        entities += [pose_pub, sonar_pub, battery_pub]
        print(f"stand-in robot on {ns}/* listening on {args.listen}", flush=True)
        x = y = yaw = v = w = 0.0
        dt = 1.0 / RATE_HZ
        start = next_at = time.monotonic()
        while not stop.is_set():
            now = time.monotonic()
            with lock:
                fresh = now - target["at"] <= CMD_TIMEOUT_S
                gv, gw = (target["v"], target["w"]) if fresh else (0.0, 0.0)
            v += min(max(gv - v, -ACCEL_V * dt), ACCEL_V * dt)
            w += min(max(gw - w, -ACCEL_W * dt), ACCEL_W * dt)
            x += v * math.cos(yaw) * dt
            y += v * math.sin(yaw) * dt
            yaw = (yaw + w * dt + math.pi) % (2 * math.pi) - math.pi
            stamp = now - start
            pose_pub.put(odometry_cdr(x, y, yaw, v, w, stamp))
            sonar_pub.put(point_cloud_cdr(sonar_points(x, y, yaw, box), stamp))
            battery_pub.put(float32_cdr(0.87))
            next_at += dt
            stop.wait(max(0.0, next_at - time.monotonic()))
        print(f"stand-in stops at ({x:.3f}, {y:.3f}) after {target['count']} commands", flush=True)
    finally:
        close_session(session, entities)
    return 0


if __name__ == "__main__":
    sys.exit(main())

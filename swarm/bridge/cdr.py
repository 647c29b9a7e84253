"""ROS 2 messages as zenoh-bridge-ros2dds carries them: raw CDR bytes, through rosbags.

zenoh-bridge-ros2dds routes a ROS 2 topic ``/NS/TOPIC`` to the Zenoh key ``NS/TOPIC``
with the DDS sample as it is: the 4-byte CDR encapsulation header (``00 01 00 00``,
little-endian) and the serialized message. The decoders here turn such a payload into
plain values and raise :class:`CdrError` for anything that is not a valid message of the
expected type: bytes rosbags cannot deserialize, NaN or infinite numbers, absurd sizes.
"""

from __future__ import annotations

import functools
import math
from typing import Any, NamedTuple

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

TWIST = "geometry_msgs/msg/Twist"
ODOMETRY = "nav_msgs/msg/Odometry"
POINT_CLOUD = "sensor_msgs/msg/PointCloud"
FLOAT32 = "std_msgs/msg/Float32"
EMPTY = "std_msgs/msg/Empty"  # serializes as std_srvs/srv/Empty_Request does
P2OS_SONAR = "p2os_msgs/msg/SonarArray"
P2OS_BATTERY = "p2os_msgs/msg/BatteryState"

_P2OS_MSGS = {
    P2OS_SONAR: "std_msgs/Header header\nint32 ranges_count\nfloat64[] ranges\n",
    P2OS_BATTERY: "std_msgs/Header header\nfloat64 voltage\n",
}

MAX_PAYLOAD = 1 << 16  # a Pioneer's sonar cloud is well under 1 KB
MAX_POINTS = 64  # a Pioneer has at most 16 sonars (a front and a rear ring)
MAX_COORD = 1000.0  # m: an odometry or sonar point beyond this is not a Pioneer's


class CdrError(ValueError):
    """A payload that is not a valid CDR message of the expected type."""


class OdomReading(NamedTuple):
    """A driver's odometry in its own odom frame: pose and body velocity."""

    x: float
    y: float
    yaw: float
    v: float
    w: float


@functools.cache
def typestore() -> Typestore:
    """The ROS 2 Humble typestore, with p2os_msgs' SonarArray and BatteryState added."""
    ts = get_typestore(Stores.ROS2_HUMBLE)
    types: dict[str, Any] = {}
    for name, text in _P2OS_MSGS.items():
        types.update(get_types_from_msg(text, name))
    ts.register(types)
    return ts


def _deserialize(raw: bytes, msgtype: str) -> Any:
    if len(raw) > MAX_PAYLOAD:
        raise CdrError(f"{msgtype}: {len(raw)} bytes, more than {MAX_PAYLOAD}")
    if len(raw) < 4 or raw[0] != 0 or raw[1] not in (0, 1):
        raise CdrError(f"{msgtype}: no CDR encapsulation header")
    try:
        return typestore().deserialize_cdr(raw, msgtype)
    except Exception as exc:  # rosbags raises several unrelated types on bad bytes
        raise CdrError(f"{msgtype}: not valid CDR: {type(exc).__name__}: {exc}") from None


def _finite(value: float, what: str, bound: float = math.inf) -> float:
    value = float(value)
    if not math.isfinite(value) or abs(value) > bound:
        raise CdrError(f"{what}: {value!r} is not a finite number within {bound:g}")
    return value


def yaw_of(qx: float, qy: float, qz: float, qw: float) -> float:
    """The yaw (rotation about z) of a quaternion; CdrError if it is not a unit one."""
    norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if not math.isfinite(norm) or abs(norm - 1.0) > 0.05:
        raise CdrError(f"orientation is not a unit quaternion (norm {norm:g})")
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


# ---- what the bridge sends -----------------------------------------------------------


def encode_twist(v: float, w: float) -> bytes:
    """A geometry_msgs/msg/Twist: forward speed ``v`` (m/s) and turn rate ``w`` (rad/s)."""
    ts = typestore()
    vec = ts.types["geometry_msgs/msg/Vector3"]
    msg = ts.types[TWIST](
        linear=vec(x=float(v), y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=float(w))
    )
    return bytes(ts.serialize_cdr(msg, TWIST))


def encode_empty() -> bytes:
    """An empty request (std_srvs/srv/Empty), as RosAria's ``enable_motors`` takes."""
    ts = typestore()
    return bytes(ts.serialize_cdr(ts.types[EMPTY](), EMPTY))


# ---- what the driver sends -----------------------------------------------------------


def decode_twist(raw: bytes) -> tuple[float, float]:
    """The (v, w) of a Twist; the other four components are ignored."""
    msg = _deserialize(raw, TWIST)
    return _finite(msg.linear.x, "twist.linear.x"), _finite(msg.angular.z, "twist.angular.z")


def decode_odometry(raw: bytes) -> OdomReading:
    """A nav_msgs/msg/Odometry (RosAria's and p2os' ``pose``) as a planar reading."""
    msg = _deserialize(raw, ODOMETRY)
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    t = msg.twist.twist
    return OdomReading(
        _finite(p.x, "pose.position.x", MAX_COORD),
        _finite(p.y, "pose.position.y", MAX_COORD),
        yaw_of(
            _finite(q.x, "orientation.x"),
            _finite(q.y, "orientation.y"),
            _finite(q.z, "orientation.z"),
            _finite(q.w, "orientation.w"),
        ),
        _finite(t.linear.x, "twist.linear.x", 100.0),
        _finite(t.angular.z, "twist.angular.z", 100.0),
    )


def decode_point_cloud(raw: bytes) -> list[tuple[float, float]]:
    """A sensor_msgs/msg/PointCloud (RosAria's ``sonar``): one (x, y) a sonar reading,
    in the robot's frame (RosAria puts each echo at the sonar's pose plus its range)."""
    msg = _deserialize(raw, POINT_CLOUD)
    if len(msg.points) > MAX_POINTS:
        raise CdrError(f"point cloud of {len(msg.points)} points, more than {MAX_POINTS}")
    return [
        (_finite(p.x, "point.x", MAX_COORD), _finite(p.y, "point.y", MAX_COORD)) for p in msg.points
    ]


def decode_sonar_array(raw: bytes) -> list[float]:
    """A p2os_msgs/msg/SonarArray (p2os' ``sonar``): ranges (m) in the robot's sonar order."""
    msg = _deserialize(raw, P2OS_SONAR)
    ranges = [float(r) for r in msg.ranges]
    if len(ranges) > MAX_POINTS:
        raise CdrError(f"sonar array of {len(ranges)} ranges, more than {MAX_POINTS}")
    for r in ranges:
        if not (math.isfinite(r) and 0.0 <= r <= MAX_COORD):
            raise CdrError(f"sonar range {r!r} is not a finite distance")
    return ranges


def decode_float32(raw: bytes) -> float:
    """A std_msgs/msg/Float32 (RosAria's ``battery_state_of_charge``)."""
    return _finite(_deserialize(raw, FLOAT32).data, "float32.data")


def decode_p2os_battery(raw: bytes) -> float:
    """A p2os_msgs/msg/BatteryState (p2os' ``battery_state``): the voltage, V."""
    return _finite(_deserialize(raw, P2OS_BATTERY).voltage, "battery.voltage", 1000.0)

"""From recorded samples to ROS messages: standard types where ROS has them, swarm_msgs
(shipped as .msg files and stored in the bag) for the rest.

Topics, per robot NAME: ``/NAME/odom`` (nav_msgs/Odometry), ``/NAME/cmd_vel``
(geometry_msgs/Twist), ``/NAME/sonar`` (one sensor_msgs/Range per sonar, each in its own
frame ``NAME/sonar_K``: a Range is what a sonar measures, and each keeps its cone),
``/NAME/power/R`` and ``/NAME/power/B`` (sensor_msgs/BatteryState, one per resource),
``/NAME/fiducials``, ``/NAME/task_state``, ``/NAME/cmd_task``, ``/NAME/status``,
``/NAME/event``, ``/NAME/telemetry``, ``/NAME/exchange`` (swarm_msgs); and ``/clock``,
``/tf`` (world -> NAME/base_link at each odometry sample), ``/tf_static``
(NAME/base_link -> NAME/sonar_K) and ``/swarm/world_state``. The ``sense`` bundle is not
exported: it carries the same readings as the per-sensor topics.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from importlib import resources
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from swarm import messages as m
from swarm.keys import WorldKeys, check_name

SWARM_MSGS = (
    "FiducialDetection",
    "Fiducials",
    "TaskState",
    "TaskCommand",
    "RobotStatus",
    "RobotEvent",
    "Telemetry",
    "ExchangeEvent",
    "WorldState",
)


def typestore_for(store: Stores) -> Typestore:
    """A typestore with the standard messages of ``store`` and swarm_msgs registered."""
    ts = get_typestore(store)
    folder = resources.files("swarm") / "recording" / "swarm_msgs" / "msg"
    types: dict[str, Any] = {}
    for name in SWARM_MSGS:
        text = (folder / f"{name}.msg").read_text()
        types.update(get_types_from_msg(text, f"swarm_msgs/msg/{name}"))
    if "tf2_msgs/msg/TFMessage" not in ts.types:  # ROS 1 stores lack it; tf2 defines it so
        types.update(
            get_types_from_msg(
                "geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"
            )
        )
    ts.register(types)
    return ts


class Builder:
    """Builds typestore messages by name, filling the fields it is not given with zeros,
    empty arrays or NaN (ROS's "unknown" for floats), so that one call site serves the
    ROS 1 and ROS 2 definitions alike."""

    def __init__(self, ts: Typestore) -> None:
        self.ts = ts

    def __call__(self, msgtype: str, **values: Any) -> Any:
        _, fields = self.ts.fielddefs[msgtype]
        args = {}
        for name, (node, info) in fields:
            if name in values:
                args[name] = values[name]
            else:
                args[name] = self._default(int(node), info)
        return self.ts.types[msgtype](**args)

    def _default(self, node: int, info: Any) -> Any:
        if node == 1:  # a primitive
            kind = info[0]
            if kind in ("float32", "float64"):
                return math.nan
            if kind == "string":
                return ""
            if kind == "bool":
                return False
            return 0
        if node == 2:  # a nested message
            return self(info)
        # arrays and sequences
        inner, *rest = info
        if int(inner[0]) == 1 and inner[1][0] not in ("string",):
            length = rest[0] if rest and node == 3 else 0
            return np.zeros(length, dtype=np.dtype(_NUMPY.get(inner[1][0], "float64")))
        return []


_NUMPY = {
    "float32": "float32",
    "float64": "float64",
    "int8": "int8",
    "uint8": "uint8",
    "int16": "int16",
    "uint16": "uint16",
    "int32": "int32",
    "uint32": "uint32",
    "int64": "int64",
    "uint64": "uint64",
    "bool": "bool",
}


def stamp_ns(time_s: float | None) -> int:
    return round((time_s or 0.0) * 1e9)


class RosConverter:
    """Turns one recorded sample into the (topic, msgtype, message, stamp_ns) it exports."""

    def __init__(
        self,
        ts: Typestore,
        world_id: str,
        sonar: Sequence[tuple[float, float, float]],
        cone: float,
        max_range: float,
    ) -> None:
        self.ts = ts
        self.make = Builder(ts)
        self.keys = WorldKeys(world_id)
        self.sonar = list(sonar)
        self.cone = cone
        self.max_range = max_range
        self.robots: list[str] = []

    # ---- building blocks ----------------------------------------------------------------

    def _time(self, ns: int) -> Any:
        return self.make(
            "builtin_interfaces/msg/Time", sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000
        )

    def header(self, ns: int, frame: str) -> Any:
        return self.make("std_msgs/msg/Header", stamp=self._time(ns), frame_id=frame)

    def _quat(self, yaw: float) -> Any:
        return self.make(
            "geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
        )

    def _vec(self, x: float, y: float, z: float) -> Any:
        return self.make("geometry_msgs/msg/Vector3", x=x, y=y, z=z)

    def _transform(self, ns: int, parent: str, child: str, x: float, y: float, yaw: float) -> Any:
        tf = self.make(
            "geometry_msgs/msg/Transform",
            translation=self._vec(x, y, 0.0),
            rotation=self._quat(yaw),
        )
        return self.make(
            "geometry_msgs/msg/TransformStamped",
            header=self.header(ns, parent),
            child_frame_id=child,
            transform=tf,
        )

    def static_transforms(self, robots: Sequence[str]) -> Any:
        transforms = [
            self._transform(0, f"{r}/base_link", f"{r}/sonar_{k}", x, y, yaw)
            for r in robots
            for k, (x, y, yaw) in enumerate(self.sonar)
        ]
        return self.make("tf2_msgs/msg/TFMessage", transforms=transforms)

    # ---- the conversion -----------------------------------------------------------------

    def convert(self, key: str, payload: bytes, sim_time: float | None) -> list[tuple]:
        """The ROS messages of one sample; raises MessageError for a payload that is bad."""
        ns = stamp_ns(sim_time)
        prefix = self.keys.prefix + "/"
        if not key.startswith(prefix):
            return []
        rest = key[len(prefix) :]
        if rest == "clock":
            c = m.decode(m.Clock, payload)
            t = stamp_ns(c.time)
            return [
                (
                    "/clock",
                    "rosgraph_msgs/msg/Clock",
                    self.make("rosgraph_msgs/msg/Clock", clock=self._time(t)),
                    t,
                )
            ]
        if rest == "world/state":
            w = m.decode(m.WorldState, payload)
            t = stamp_ns(w.time)
            return [
                (
                    "/swarm/world_state",
                    "swarm_msgs/msg/WorldState",
                    self.make(
                        "swarm_msgs/msg/WorldState",
                        header=self.header(t, "world"),
                        state=w.state,
                        tick=w.tick,
                        seed=w.seed,
                        dt=w.dt,
                        robots=list(w.robots),
                        clock=w.clock,
                    ),
                    t,
                )
            ]
        parts = rest.split("/")
        if len(parts) == 3 and parts[:2] == ["batch", "cmd"]:
            return self._cmd_batch(payload, ns)
        if len(parts) < 3 or parts[0] not in ("robot", "agent"):
            return []
        name, what = parts[1], "/".join(parts[2:])
        convert = getattr(self, f"_{parts[0]}_{what.replace('/', '_')}", None)
        return convert(name, payload, ns) if convert is not None else []

    def _robot_odom(self, name: str, payload: bytes, ns: int) -> list[tuple]:
        o = m.decode(m.Odometry, payload)
        t = stamp_ns(o.time)
        pose = self.make(
            "geometry_msgs/msg/Pose",
            position=self.make("geometry_msgs/msg/Point", x=o.x, y=o.y, z=0.0),
            orientation=self._quat(o.yaw),
        )
        twist = self.make(
            "geometry_msgs/msg/Twist",
            linear=self._vec(o.v, 0.0, 0.0),
            angular=self._vec(0.0, 0.0, o.w),
        )
        odom = self.make(
            "nav_msgs/msg/Odometry",
            header=self.header(t, "world"),
            child_frame_id=f"{name}/base_link",
            pose=self.make(
                "geometry_msgs/msg/PoseWithCovariance", pose=pose, covariance=np.zeros(36)
            ),
            twist=self.make(
                "geometry_msgs/msg/TwistWithCovariance", twist=twist, covariance=np.zeros(36)
            ),
        )
        tf = self.make(
            "tf2_msgs/msg/TFMessage",
            transforms=[self._transform(t, "world", f"{name}/base_link", o.x, o.y, o.yaw)],
        )
        return [
            (f"/{name}/odom", "nav_msgs/msg/Odometry", odom, t),
            ("/tf", "tf2_msgs/msg/TFMessage", tf, t),
        ]

    def _robot_sonar(self, name: str, payload: bytes, ns: int) -> list[tuple]:
        s = m.decode(m.SonarScan, payload)
        t = stamp_ns(s.time)
        return [
            (
                f"/{name}/sonar",
                "sensor_msgs/msg/Range",
                self.make(
                    "sensor_msgs/msg/Range",
                    header=self.header(t, f"{name}/sonar_{k}"),
                    radiation_type=0,
                    field_of_view=self.cone,
                    min_range=0.0,
                    max_range=self.max_range,
                    range=r,
                ),
                t,
            )
            for k, r in enumerate(s.ranges)
        ]

    def _robot_power(self, name: str, payload: bytes, ns: int) -> list[tuple]:
        p = m.decode(m.Power, payload)
        t = stamp_ns(p.time)
        out = []
        for res, level, refilling in zip(p.resources, p.levels, p.refilling):
            out.append(
                (
                    f"/{name}/power/{res}",
                    "sensor_msgs/msg/BatteryState",
                    self.make(
                        "sensor_msgs/msg/BatteryState",
                        header=self.header(t, f"{name}/base_link"),
                        percentage=level,
                        power_supply_status=1 if refilling else 2,
                        present=True,
                        location=res,
                    ),
                    t,
                )
            )
        return out

    def _robot_fiducials(self, name: str, payload: bytes, ns: int) -> list[tuple]:
        f = m.decode(m.Fiducials, payload)
        t = stamp_ns(f.time)
        det = [
            self.make(
                "swarm_msgs/msg/FiducialDetection",
                kind=d.kind,
                id=d.id,
                range=d.range,
                bearing=d.bearing,
            )
            for d in f.detections
        ]
        return [
            (
                f"/{name}/fiducials",
                "swarm_msgs/msg/Fiducials",
                self.make(
                    "swarm_msgs/msg/Fiducials",
                    header=self.header(t, f"{name}/base_link"),
                    detections=det,
                ),
                t,
            )
        ]

    def _robot_task_state(self, name: str, payload: bytes, ns: int) -> list[tuple]:
        s = m.decode(m.TaskState, payload)
        t = stamp_ns(s.time)
        return [
            (
                f"/{name}/task_state",
                "swarm_msgs/msg/TaskState",
                self.make(
                    "swarm_msgs/msg/TaskState",
                    header=self.header(t, f"{name}/base_link"),
                    in_area=s.in_area,
                    working=s.working,
                    points=s.points,
                ),
                t,
            )
        ]

    def _robot_status(self, name: str, payload: bytes, ns: int) -> list[tuple]:
        s = m.decode(m.RobotStatus, payload)
        t = stamp_ns(s.time)
        return [
            (
                f"/{name}/status",
                "swarm_msgs/msg/RobotStatus",
                self.make(
                    "swarm_msgs/msg/RobotStatus",
                    header=self.header(t, "world"),
                    alive=s.alive,
                    lifetime=s.lifetime,
                    task_points=s.task_points,
                    deaths=s.deaths,
                    total_task_points=s.total_task_points,
                    x=s.x,
                    y=s.y,
                    yaw=s.yaw,
                    levels=np.array(s.levels, dtype=np.float64),
                    commanded=s.commanded,
                ),
                t,
            )
        ]

    def _robot_event(self, name: str, payload: bytes, ns: int) -> list[tuple]:
        e = m.decode(m.RobotEvent, payload)
        t = stamp_ns(e.time)
        return [
            (
                f"/{name}/event",
                "swarm_msgs/msg/RobotEvent",
                self.make(
                    "swarm_msgs/msg/RobotEvent",
                    header=self.header(t, "world"),
                    event=e.event,
                    deaths=e.deaths,
                    lifetime=e.lifetime,
                    task_points=e.task_points,
                    x=e.x,
                    y=e.y,
                ),
                t,
            )
        ]

    def _robot_cmd_vel(self, name: str, payload: bytes, ns: int) -> list[tuple]:
        c = m.decode(m.VelocityCommand, payload)
        twist = self.make(
            "geometry_msgs/msg/Twist",
            linear=self._vec(c.v, 0.0, 0.0),
            angular=self._vec(0.0, 0.0, c.w),
        )
        return [(f"/{name}/cmd_vel", "geometry_msgs/msg/Twist", twist, ns)]

    def _cmd_batch(self, payload: bytes, ns: int) -> list[tuple]:
        """A host's command batch as each robot's ``cmd_vel`` (and ``cmd_task`` when the
        actuator changes), the topics a host of one robot would have given."""
        b = m.decode(m.CommandBatch, payload)
        out = []
        for name, v, w, task in zip(b.robots, b.v, b.w, b.task):
            try:
                check_name("robot name", name)
            except ValueError as exc:
                raise m.MessageError(str(exc)) from None
            if task >= 0:
                out += self._robot_cmd_task(name, m.TaskCommand(b.tick, task == 1).encode(), ns)
            out += self._robot_cmd_vel(name, m.VelocityCommand(b.tick, v, w).encode(), ns)
        return out

    def _robot_cmd_task(self, name: str, payload: bytes, ns: int) -> list[tuple]:
        c = m.decode(m.TaskCommand, payload)
        return [
            (
                f"/{name}/cmd_task",
                "swarm_msgs/msg/TaskCommand",
                self.make(
                    "swarm_msgs/msg/TaskCommand",
                    header=self.header(ns, f"{name}/base_link"),
                    tick=c.tick,
                    on=c.on,
                ),
                ns,
            )
        ]

    def _agent_telemetry(self, name: str, payload: bytes, ns: int) -> list[tuple]:
        x = m.decode(m.Telemetry, payload)
        t = stamp_ns(x.time)
        return [
            (
                f"/{name}/telemetry",
                "swarm_msgs/msg/Telemetry",
                self.make(
                    "swarm_msgs/msg/Telemetry",
                    header=self.header(t, f"{name}/base_link"),
                    tick=x.tick,
                    mode=x.mode,
                    state=x.state,
                    action=x.action,
                    decision=x.decision,
                    reward=x.reward,
                    thresholds=np.array(x.thresholds, dtype=np.float64),
                    expert=x.expert,
                    epsilon=x.epsilon,
                    updates=x.updates,
                    q=np.array(x.q, dtype=np.float64),
                    exchanges=x.exchanges,
                    final=x.final,
                    dropped=x.dropped,
                ),
                t,
            )
        ]

    def _agent_telemetry_exchange(self, name: str, payload: bytes, ns: int) -> list[tuple]:
        e = m.decode(m.ExchangeEvent, payload)
        t = stamp_ns(e.time)
        return [
            (
                f"/{name}/exchange",
                "swarm_msgs/msg/ExchangeEvent",
                self.make(
                    "swarm_msgs/msg/ExchangeEvent",
                    header=self.header(t, f"{name}/base_link"),
                    tick=e.tick,
                    role=e.role,
                    peers=e.peers,
                    before=np.array(e.before, dtype=np.float64),
                    after=np.array(e.after, dtype=np.float64),
                    weights=np.array(e.weights, dtype=np.float64),
                    dropped=e.dropped,
                ),
                t,
            )
        ]

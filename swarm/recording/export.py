"""``swarm export``: a session log to a ROS bag (rosbag2 MCAP or sqlite3, or rosbag1),
with the rosbags library, timestamps in simulation time."""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores

from swarm.config import RobotModel, parse_config
from swarm.files import make_folder
from swarm.messages import MessageError
from swarm.pioneer import sonar_poses
from swarm.recording.logfile import LogIssue, LogReader
from swarm.recording.rosconvert import RosConverter, typestore_for

log = logging.getLogger("swarm.export")

FORMATS = ("rosbag2", "rosbag1")
STORAGES = ("mcap", "sqlite3")


class ExportError(ValueError):
    """The export cannot be done as asked (bad options, an existing output)."""


@dataclass
class ExportResult:
    out: Path
    samples: int = 0
    messages: Counter[str] = field(default_factory=Counter)  # per topic
    skipped: Counter[str] = field(default_factory=Counter)  # per reason
    issues: list[LogIssue] = field(default_factory=list)


def _robot_model(header: dict[str, Any]) -> RobotModel:
    config = header.get("config")
    if isinstance(config, dict):
        try:
            return parse_config({"world": {"robot": config["world"]["robot"]}}).world.robot
        except (KeyError, TypeError, ValueError):
            log.warning("the log header's configuration does not parse; Pioneer defaults used")
    return RobotModel()


class _Bag:
    """One interface over the rosbag2 and rosbag1 writers."""

    def __init__(self, fmt: str, storage: str, out: Path) -> None:
        self.fmt = fmt
        if fmt == "rosbag2":
            self.ts = typestore_for(Stores.ROS2_HUMBLE)
            plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
            self.writer: Any = Writer2(out, version=9, storage_plugin=plugin)
            self.serialize = self.ts.serialize_cdr
        else:
            self.ts = typestore_for(Stores.ROS1_NOETIC)
            self.writer = Writer1(out)
            self.serialize = self.ts.serialize_ros1
        self.connections: dict[str, Any] = {}

    def __enter__(self) -> _Bag:
        self.writer.open()
        return self

    def __exit__(self, *_: object) -> None:
        self.writer.close()

    def write(self, topic: str, msgtype: str, msg: Any, stamp: int) -> None:
        conn = self.connections.get(topic)
        if conn is None:
            extra = {"latching": 1} if self.fmt == "rosbag1" and topic == "/tf_static" else {}
            conn = self.writer.add_connection(topic, msgtype, typestore=self.ts, **extra)
            self.connections[topic] = conn
        self.writer.write(conn, stamp, self.serialize(msg, msgtype))


def export_log(
    log_path: str | Path,
    out: str | Path,
    fmt: str = "rosbag2",
    storage: str = "mcap",
    progress: Callable[[int, int], None] | None = None,
) -> ExportResult:
    """Export a session log; bad samples are skipped and counted, never fatal."""
    if fmt not in FORMATS:
        raise ExportError(f"unknown format {fmt!r}: one of {', '.join(FORMATS)}")
    if storage not in STORAGES:
        raise ExportError(f"unknown storage {storage!r}: one of {', '.join(STORAGES)}")
    out = Path(out)
    if out.exists():
        raise ExportError(f"{out} exists; choose a new path")
    reader = LogReader.open(log_path)
    make_folder(out.parent, ExportError, "the bag")
    samples = list(reader.samples())
    result = ExportResult(out, issues=list(reader.issues))
    world_id = str(reader.header.get("world_id", "default"))
    model = _robot_model(reader.header)
    robots = sorted(
        {
            s.key.split("/")[3]
            for s in samples
            if s.key.startswith(f"swarm/{world_id}/robot/") and s.key.count("/") >= 4
        }
    )
    with _Bag(fmt, storage, out) as bag:
        converter = RosConverter(
            bag.ts,
            world_id,
            sonar_poses(model),
            math.radians(model.sonar_cone_deg),
            model.sonar_max,
        )
        if robots:
            bag.write(
                "/tf_static", "tf2_msgs/msg/TFMessage", converter.static_transforms(robots), 0
            )
            result.messages["/tf_static"] += 1
        for i, sample in enumerate(samples):
            result.samples += 1
            if sample.kind != "put":
                result.skipped["delete"] += 1
                continue
            try:
                converted = converter.convert(sample.key, sample.payload, sample.sim_time)
            except MessageError:
                result.skipped["invalid payload"] += 1
                continue
            if not converted:
                result.skipped["not exported (sense bundle or unknown key)"] += 1
            for topic, msgtype, msg, stamp in converted:
                try:
                    bag.write(topic, msgtype, msg, stamp)
                except (ValueError, TypeError, OverflowError) as exc:
                    result.skipped[f"not serializable: {type(exc).__name__}"] += 1
                    continue
                result.messages[topic] += 1
            if progress is not None and (i % 500 == 0 or i == len(samples) - 1):
                progress(i + 1, len(samples))
    return result

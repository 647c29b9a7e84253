"""A recorded session exported to rosbag2 (MCAP, sqlite3) and rosbag1, read back by
independent readers: rosbags' AnyReader, and mcap + mcap-ros2-support for MCAP."""

from __future__ import annotations

import math
import random
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader

from swarm import messages as m
from swarm.recording.export import export_log
from swarm.recording.logfile import LogReader

SONARS = 8


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    base = tmp_path_factory.mktemp("session")
    log = base / "session.zlog"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "swarm",
            "run",
            "--duration",
            "60",
            "--out",
            str(base / "run"),
            "--no-progress",
            "--no-plots",
            "--record",
            str(log),
            "--mode",
            "hybrid",
        ],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert done.returncode == 0, done.stderr
    return log


def expected_topics(log: Path) -> Counter[str]:
    """What each recorded key becomes in the bag (the mapping docs/recording.md gives)."""
    out: Counter[str] = Counter()
    robots = set()
    for s in LogReader.open(log).samples():
        parts = s.key.split("/")[2:]
        if parts == ["clock"]:
            out["/clock"] += 1
        elif parts == ["world", "state"]:
            out["/swarm/world_state"] += 1
        elif parts[0] == "robot":
            name, what = parts[1], "/".join(parts[2:])
            robots.add(name)
            if what == "odom":
                out[f"/{name}/odom"] += 1
                out["/tf"] += 1
            elif what == "sonar":
                out[f"/{name}/sonar"] += SONARS
            elif what == "power":
                out[f"/{name}/power/R"] += 1
                out[f"/{name}/power/B"] += 1
            elif what != "sense":
                topic = {
                    "task/state": "task_state",
                    "cmd/vel": "cmd_vel",
                    "cmd/task": "cmd_task",
                }.get(what, what)
                out[f"/{name}/{topic}"] += 1
        elif parts[0] == "agent":
            topic = "exchange" if parts[2:] == ["telemetry", "exchange"] else "telemetry"
            out[f"/{parts[1]}/{topic}"] += 1
    out["/tf_static"] = 1 if robots else 0
    return out


def read_bag(path: Path) -> tuple[Counter[str], dict[str, list]]:
    counts: Counter[str] = Counter()
    some: dict[str, list] = {}
    with AnyReader([path]) as reader:
        for conn, stamp, raw in reader.messages():
            counts[conn.topic] += 1
            if (
                conn.topic in ("/r1/odom", "/r1/sonar", "/r1/telemetry", "/r1/status")
                and len(some.setdefault(conn.topic, [])) < 2000
            ):
                some[conn.topic].append((stamp, reader.deserialize(raw, conn.msgtype)))
    return counts, some


@pytest.mark.parametrize(
    ("fmt", "storage", "name"),
    [
        ("rosbag2", "mcap", "bag_mcap"),
        ("rosbag2", "sqlite3", "bag_sqlite"),
        ("rosbag1", "mcap", "session.bag"),
    ],
)
def test_every_topic_reads_back_with_the_log_counts_and_values(
    session, tmp_path, fmt, storage, name
):
    out = tmp_path / name
    result = export_log(session, out, fmt, storage)
    counts, some = read_bag(out)
    assert counts == expected_topics(session)
    assert dict(result.messages) == dict(counts)
    recorded = [s for s in LogReader.open(session).samples()]
    odom = [m.decode(m.Odometry, s.payload) for s in recorded if s.key.endswith("/r1/odom")]
    for (stamp, msg), original in zip(some["/r1/odom"], odom):
        assert stamp == round(original.time * 1e9)  # simulation time
        assert msg.pose.pose.position.x == original.x and msg.pose.pose.position.y == original.y
        yaw = 2 * math.atan2(msg.pose.pose.orientation.z, msg.pose.pose.orientation.w)
        assert math.isclose(math.remainder(yaw - original.yaw, 2 * math.pi), 0, abs_tol=1e-9)
        assert msg.twist.twist.linear.x == original.v and msg.child_frame_id == "r1/base_link"
    sonar = [m.decode(m.SonarScan, s.payload) for s in recorded if s.key.endswith("/r1/sonar")]
    ranges = [r for scan in sonar for r in scan.ranges]
    got = some["/r1/sonar"]
    assert [msg.range for _, msg in got] == pytest.approx(ranges[: len(got)], abs=1e-6)
    assert {msg.header.frame_id for _, msg in got} == {f"r1/sonar_{k}" for k in range(SONARS)}
    tele = [m.decode(m.Telemetry, s.payload) for s in recorded if s.key.endswith("/r1/telemetry")]
    for (_, msg), original in zip(some["/r1/telemetry"], tele):
        assert list(msg.thresholds) == list(original.thresholds) and msg.action == original.action
    status = [m.decode(m.RobotStatus, s.payload) for s in recorded if s.key.endswith("/r1/status")]
    for (_, msg), original in zip(some["/r1/status"], status):
        assert list(msg.levels) == list(original.levels) and msg.deaths == original.deaths


def test_mcap_reads_with_the_independent_mcap_readers(session, tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out = tmp_path / "bag"
    export_log(session, out, "rosbag2", "mcap")
    files = list(out.glob("*.mcap"))
    assert len(files) == 1
    counts: Counter[str] = Counter()
    with files[0].open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, channel, _, decoded in reader.iter_decoded_messages():
            counts[channel.topic] += 1
            if channel.topic == "/r0/fiducials":
                assert all(
                    d.kind in ("station_R", "station_B", "task", "robot")
                    for d in decoded.detections
                )
    assert counts == expected_topics(session)


def test_a_damaged_log_is_reported_and_the_rest_exported(session, tmp_path):
    data = bytearray(session.read_bytes())
    middle = len(data) // 2
    data[middle] ^= 0xFF  # one byte: one frame, where eight could span two
    data += bytes(random.Random(1).randrange(256) for _ in range(300))
    damaged = tmp_path / "damaged.zlog"
    damaged.write_bytes(bytes(data))
    result = export_log(damaged, tmp_path / "bag", "rosbag2", "mcap")
    assert [i.what for i in result.issues] == ["corrupted frame", "garbage at the end"]
    assert result.samples == sum(1 for _ in LogReader.open(session).samples()) - 1
    counts, _ = read_bag(tmp_path / "bag")
    assert sum(counts.values()) >= sum(expected_topics(session).values()) - SONARS
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "swarm",
            "export",
            str(damaged),
            "--out",
            str(tmp_path / "bag2"),
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0
    assert "corrupted frame" in done.stderr and "garbage at the end" in done.stderr


def test_a_hosted_run_exports_its_command_batches_as_each_robots_cmd_vel(tmp_path):
    log = tmp_path / "hosted.zlog"
    done = subprocess.run(
        [sys.executable, "-m", "swarm", "run", "--duration", "20", "--out", str(tmp_path / "r")]
        + ["--no-progress", "--no-plots", "--record", str(log), "--agents-per-process", "3"],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert done.returncode == 0, done.stderr
    batches = [s for s in LogReader.open(log).samples() if "/batch/cmd/" in s.key]
    assert len(batches) == 200  # one per tick, for all three robots
    export_log(log, tmp_path / "bag", "rosbag2", "mcap")
    counts, _ = read_bag(tmp_path / "bag")
    for r in ("r0", "r1", "r2"):
        assert counts[f"/{r}/cmd_vel"] == 200
    task_changes = sum(
        1 for s in batches for t in m.decode(m.CommandBatch, s.payload).task if t >= 0
    )
    assert sum(counts[f"/{r}/cmd_task"] for r in ("r0", "r1", "r2")) == task_changes > 0

"""The ROS 2 bridge's pieces alone: CDR both ways (read back by an independent rosbags
reader or written by one), sonar geometry, driver keys, the emulator, and bad input."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
import pytest
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from swarm.bridge import BridgeError, cdr
from swarm.bridge.emulator import Emulator, draw_consumption, markers
from swarm.bridge.geometry import (
    SONAR_TOLERANCE,
    Pose2D,
    odom_to_world,
    points_from_ranges,
    ranges_from_points,
    real_sonar_poses,
    sonar_geometry,
)
from swarm.bridge.inputs import DriverInputs
from swarm.bridge.ros2 import clamp
from swarm.bridge.topics import DRIVERS, RosKeys, check_namespace
from swarm.config import RobotModel, WorldConfig
from swarm.drops import DropCounter
from swarm.messages import Odometry, SonarScan
from tests.standin_ros2_robot import (
    float32_cdr,
    odometry_cdr,
    point_cloud_cdr,
    sonar_points,
    twist_of,
)

MODEL = RobotModel()


# ---- CDR ---------------------------------------------------------------------------------


def test_a_twist_is_52_bytes_of_cdr_that_rosbags_reads_back():
    raw = cdr.encode_twist(0.25, -0.5)
    assert raw[:4] == b"\x00\x01\x00\x00" and len(raw) == 52
    assert twist_of(raw) == (0.25, -0.5)
    assert cdr.decode_twist(raw) == (0.25, -0.5)


def test_odometry_written_by_rosbags_decodes_to_a_planar_reading():
    got = cdr.decode_odometry(odometry_cdr(1.5, -2.0, 2.5, 0.3, -0.2, 12.25))
    assert got.x == 1.5 and got.y == -2.0
    assert got.yaw == pytest.approx(2.5) and got.v == 0.3 and got.w == -0.2


def test_a_point_cloud_and_a_float32_decode():
    assert cdr.decode_point_cloud(point_cloud_cdr([(1.0, 2.0), (-0.5, 0.25)], 1.0)) == [
        (1.0, 2.0),
        (-0.5, 0.25),
    ]
    assert cdr.decode_float32(float32_cdr(0.5)) == 0.5


def test_a_p2os_sonar_array_written_with_its_own_definition_decodes():
    ts = get_typestore(Stores.ROS2_HUMBLE)
    text = "std_msgs/Header header\nint32 ranges_count\nfloat64[] ranges\n"
    ts.register(get_types_from_msg(text, "p2os_msgs/msg/SonarArray"))
    header = ts.types["std_msgs/msg/Header"](
        stamp=ts.types["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id="base_link"
    )
    msg = ts.types["p2os_msgs/msg/SonarArray"](
        header=header, ranges_count=3, ranges=np.array([0.5, 1.0, 5.0])
    )
    raw = bytes(ts.serialize_cdr(msg, "p2os_msgs/msg/SonarArray"))
    assert cdr.decode_sonar_array(raw) == [0.5, 1.0, 5.0]


def _bad_payloads() -> list[tuple[str, bytes]]:
    twist = cdr.encode_twist(0.1, 0.1)
    return [
        ("empty", b""),
        ("no header", b"garbage!" * 8),
        ("truncated", odometry_cdr(1, 2, 0, 0, 0, 0)[:40]),
        ("wrong type", twist),
        ("NaN position", odometry_cdr(math.nan, 0.0, 0.0, 0.0, 0.0, 0.0)),
        ("infinite speed", odometry_cdr(0.0, 0.0, 0.0, math.inf, 0.0, 0.0)),
        ("absurd position", odometry_cdr(1e6, 0.0, 0.0, 0.0, 0.0, 0.0)),
        ("too big", b"\x00\x01\x00\x00" + bytes(cdr.MAX_PAYLOAD)),
    ]


@pytest.mark.parametrize(("what", "raw"), _bad_payloads())
def test_bad_odometry_is_a_cdr_error(what, raw):
    with pytest.raises(cdr.CdrError):
        cdr.decode_odometry(raw)


def test_a_zero_quaternion_and_too_many_points_are_cdr_errors():
    raw = bytearray(odometry_cdr(0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    ts = cdr.typestore()
    msg = ts.deserialize_cdr(bytes(raw), cdr.ODOMETRY)
    msg.pose.pose.orientation.w = 0.0
    with pytest.raises(cdr.CdrError, match="unit quaternion"):
        cdr.decode_odometry(bytes(ts.serialize_cdr(msg, cdr.ODOMETRY)))
    with pytest.raises(cdr.CdrError, match="more than"):
        cdr.decode_point_cloud(point_cloud_cdr([(1.0, 1.0)] * (cdr.MAX_POINTS + 1), 0.0))
    with pytest.raises(cdr.CdrError):
        cdr.decode_point_cloud(point_cloud_cdr([(math.nan, 1.0)], 0.0))


# ---- geometry ---------------------------------------------------------------------------


def test_the_geometry_has_the_configured_headings_at_aria_positions():
    poses = real_sonar_poses(MODEL)
    assert [round(math.degrees(p.yaw)) for p in poses] == [-90, -50, -30, -10, 10, 30, 50, 90]
    assert poses[-1] == Pose2D(0.069, 0.136, math.pi / 2)  # ARIA's sonar 0
    geometry = sonar_geometry(MODEL)
    assert len(geometry.poses) == 8 and geometry.max_range == MODEL.sonar_max


def test_echoes_in_aria_order_become_ranges_in_geometry_order():
    poses = real_sonar_poses(MODEL)
    ranges = [0.3, 0.6, 1.0, 1.5, 2.0, 2.5, 3.0, 6.0] + [0.4] * 8  # front ring, then rear
    got, unused = ranges_from_points(points_from_ranges(ranges), poses, 0.0, 5.0, SONAR_TOLERANCE)
    assert got == pytest.approx([5.0, 3.0, 2.5, 2.0, 1.5, 1.0, 0.6, 0.3])
    assert unused == 8  # the rear ring: no configured sonar


def test_the_stand_in_cloud_matches_its_wall_distances():
    box = (-4.0, -3.0, 4.0, 3.0)
    points = sonar_points(0.0, 0.0, 0.0, box)
    got, _ = ranges_from_points(points, real_sonar_poses(MODEL), 0.0, 5.0, SONAR_TOLERANCE)
    assert got[0] == pytest.approx(3.0 - 0.136)  # right side, facing -y
    assert got[-1] == pytest.approx(3.0 - 0.136)  # left side, facing +y


def test_odom_poses_land_in_the_world_frame():
    origin = Pose2D(4.0, 3.0, math.pi / 2)
    p = odom_to_world(origin, 1.0, 0.0, 0.0)
    assert (p.x, p.y, p.yaw) == pytest.approx((4.0, 4.0, math.pi / 2))


# ---- keys ------------------------------------------------------------------------------


def test_driver_keys_follow_zenoh_bridge_ros2dds():
    keys = RosKeys.of("/pioneer1/", "rosaria")
    assert (keys.cmd_vel, keys.pose, keys.sonar) == (
        "pioneer1/cmd_vel",
        "pioneer1/pose",
        "pioneer1/sonar",
    )
    assert keys.battery == "pioneer1/battery_state_of_charge"
    assert RosKeys.of("lab/p1", "p2os").battery == "lab/p1/battery_state"
    assert RosKeys.of("/", "rosaria").cmd_vel == "cmd_vel"
    for bad in ("a/*", "a b", "a//b", "$x"):
        with pytest.raises(BridgeError):
            check_namespace(bad)
    with pytest.raises(BridgeError, match="unknown driver"):
        RosKeys.of("ns", "player")


def test_docs_bridge_md_lists_every_driver_topic_with_its_type():
    doc = (Path(__file__).resolve().parents[1] / "docs" / "bridge.md").read_text()
    rows = [line for line in doc.splitlines() if line.startswith("| `NS/")]
    for profile in DRIVERS.values():
        for topic, msgtype in (profile.cmd_vel, profile.pose, profile.sonar, profile.battery):
            assert any(f"`NS/{topic}`" in r and msgtype in r for r in rows), (topic, msgtype)
        if profile.enable_motors:
            assert any(f"`NS/{profile.enable_motors}`" in r for r in rows)


def test_commands_are_clamped_to_the_pioneer_limits():
    assert clamp(2.0, -9.0, MODEL.max_v, MODEL.max_w) == (0.5, -MODEL.max_w)
    assert clamp(0.1, 0.2, MODEL.max_v, MODEL.max_w) == (0.1, 0.2)


# ---- the emulator ----------------------------------------------------------------------


def test_levels_drain_refill_at_a_station_and_a_dry_tank_kills():
    world = WorldConfig()
    emu = Emulator(world, "r0", 1, (0.01, 0.5))
    assert emu.step(4.0, 3.0, 0.0) == []
    assert emu.levels == pytest.approx([1.0 - 0.001, 1.0 - 0.05])
    b = next(s for s in world.stations if s.resource == "B")
    emu.step(b.x, b.y, 0.1)
    assert emu.refilling == [False, True]
    events, steps = [], 0
    while not events and steps < 100:
        events = emu.step(4.0, 3.0, 0.2 + steps * 0.1)
        steps += 1
    assert [e.event for e in events] == ["death", "restart"] and steps < 25
    assert emu.deaths == 1 and emu.levels == [1.0, 1.0] and emu.lifetime == 0.0
    assert (events[1].x, events[1].y) == (4.0, 3.0)  # a real robot restarts where it died


def test_task_points_need_the_area_and_the_actuator():
    world = WorldConfig()
    emu = Emulator(world, "r0", 1, (0.0, 0.0))
    ta = world.task_area
    emu.step(ta.x, ta.y, 0.0)
    emu.actuator = True
    for _ in range(10):
        emu.step(ta.x, ta.y, 0.0)
    assert emu.points == pytest.approx(1.0)
    assert emu.task_state(1.0, ta.x, ta.y).working


def test_the_emulated_finder_sees_markers_and_other_robots():
    world = WorldConfig()
    emu = Emulator(world, "r0", 1, None)
    found = emu.fiducials(0.0, 4.0, 3.0, 0.0, [(5.0, 3.0)]).detections
    kinds = [(f.kind, f.id) for f in found]
    assert kinds == [(m.kind, m.id) for m in markers(world)] + [("robot", -1)]
    task = next(f for f in found if f.kind == "task")
    assert task.range == pytest.approx(4.0) and task.bearing == pytest.approx(math.pi)
    assert found[-1].range == pytest.approx(1.0) and found[-1].bearing == pytest.approx(0.0)


def test_consumption_is_drawn_per_robot_and_seed_within_the_range():
    world = WorldConfig()
    a = draw_consumption(world, "r0", 1)
    assert a == draw_consumption(world, "r0", 1) != draw_consumption(world, "r1", 1)
    assert all(0.010 <= c <= 0.020 for c in a)


# ---- driver inputs: bad samples are counted drops --------------------------------------


def _inputs(driver: str = "rosaria") -> tuple[DriverInputs, DropCounter]:
    drops = DropCounter(logging.getLogger("test.bridge"))
    keys = RosKeys.of("ns", driver)
    origin = Pose2D(4.0, 3.0, 0.0)
    log = logging.getLogger("test.bridge")
    return DriverInputs(keys, MODEL, real_sonar_poses(MODEL), origin, drops, log), drops


def test_bad_driver_samples_are_dropped_and_counted_never_raised():
    inputs, drops = _inputs()
    for _, raw in _bad_payloads():
        assert not inputs.on_sample("ns/pose", raw, 1.0)
        assert not inputs.on_sample("ns/sonar", raw, 1.0)
    assert not inputs.on_sample("ns/battery_state_of_charge", float32_cdr(1.5), 1.0)
    assert not inputs.on_sample("ns/battery_state_of_charge", float32_cdr(math.nan), 1.0)
    assert not inputs.on_sample("ns/other", b"", 1.0)
    assert drops.counts["invalid"] == 2 * len(_bad_payloads()) + 2
    assert drops.counts["unknown key"] == 1
    assert inputs.pose is None and not inputs.fresh(1.0, 1.0)


def test_good_driver_samples_make_odometry_and_sonar_in_the_world_frame():
    inputs, drops = _inputs()
    assert inputs.on_sample("ns/pose", odometry_cdr(1.0, 0.5, 0.0, 0.2, 0.0, 0.0), 10.0)
    points = sonar_points(1.0, 0.5, 0.0, (-4.0, -3.0, 4.0, 3.0))
    assert inputs.on_sample("ns/sonar", point_cloud_cdr(points, 0.0), 10.2)
    assert inputs.on_sample("ns/battery_state_of_charge", float32_cdr(0.5), 10.2)
    assert drops.total == 0 and inputs.battery == 0.5
    assert inputs.fresh(10.5, 1.0) and not inputs.fresh(11.1, 1.0)
    odom = inputs.odometry(3.0)
    assert isinstance(odom, Odometry) and (odom.x, odom.y, odom.v) == (5.0, 3.5, 0.2)
    sonar = inputs.sonar(3.0)
    assert isinstance(sonar, SonarScan) and sonar.ranges[-1] == pytest.approx(2.5 - 0.136)

"""Unit tests of the sonar ray caster and the fiducial finder, against known geometry."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from simulator.engine import Engine
from simulator.sensors import box_segments, cast_rays, range_bearing
from swarm.config import RobotModel, load_config
from swarm.pioneer import sonar_poses

MAX = 5.0
PAPER = load_config("paper").world
POSES = sonar_poses(RobotModel())
ANGLES = [-90.0, -50.0, -30.0, -10.0, 10.0, 30.0, 50.0, 90.0]
FRONT = (3, 4)  # the sonars at -10 and +10 degrees


def ray(origin, angle_deg, segments, seg_owner, ray_owner=0, max_range=MAX) -> float:
    a = math.radians(angle_deg)
    return float(
        cast_rays(
            np.array([origin], dtype=float),
            np.array([[math.cos(a), math.sin(a)]]),
            np.array(segments, dtype=float).reshape(-1, 2, 2),
            np.array([ray_owner]),
            np.array(seg_owner),
            max_range,
        )[0]
    )


def place(engine: Engine, poses) -> Engine:
    engine.place(list(poses))
    return engine


def sonar_origin(pose, k):
    """World position and direction of sonar k of a robot at ``pose``."""
    x, y, yaw = pose
    sx, sy, syaw = POSES[k]
    c, s = math.cos(yaw), math.sin(yaw)
    return x + c * sx - s * sy, y + s * sx + c * sy, yaw + syaw


# ---- cast_rays with hand-made segments ---------------------------------------------------


def test_ray_hits_wall_at_known_distance():
    wall = [[(2.0, -1.0), (2.0, 1.0)]]
    assert ray((0.0, 0.0), 0.0, wall, [-1]) == pytest.approx(2.0)
    # at 30 degrees the same wall is 2 / cos(30) away (the hit is at y = 1.155: off the
    # segment, which ends at y = 1)
    assert ray((0.0, 0.0), 25.0, wall, [-1]) == pytest.approx(2.0 / math.cos(math.radians(25)))
    assert ray((0.0, 0.0), 30.0, wall, [-1]) == MAX


def test_ray_from_offset_origin_and_diagonal_wall():
    wall = [[(0.0, 4.0), (4.0, 0.0)]]  # the line x + y = 4
    # from (1, 1) along 45 degrees: hits (2, 2) at sqrt(2)
    assert ray((1.0, 1.0), 45.0, wall, [-1]) == pytest.approx(math.sqrt(2.0))


def test_ray_parallel_to_wall_sees_nothing():
    wall = [[(0.0, 1.0), (5.0, 1.0)]]
    assert ray((0.0, 0.0), 0.0, wall, [-1]) == MAX
    assert ray((0.0, 0.0), 180.0, wall, [-1]) == MAX


def test_ray_ignores_walls_behind_it_and_beyond_max_range():
    behind = [[(-2.0, -1.0), (-2.0, 1.0)]]
    assert ray((0.0, 0.0), 0.0, behind, [-1]) == MAX
    far = [[(7.0, -1.0), (7.0, 1.0)]]
    assert ray((0.0, 0.0), 0.0, far, [-1]) == MAX
    assert ray((0.0, 0.0), 0.0, far, [-1], max_range=10.0) == pytest.approx(7.0)


def test_ray_reports_nearest_of_several_segments():
    segs = [
        [(3.0, -1.0), (3.0, 1.0)],
        [(1.5, -1.0), (1.5, 1.0)],
        [(4.0, -1.0), (4.0, 1.0)],
    ]
    assert ray((0.0, 0.0), 0.0, segs, [-1, -1, -1]) == pytest.approx(1.5)


def test_ray_ignores_its_own_body():
    segs = [
        [(0.2, -0.2), (0.2, 0.2)],  # the robot's own front edge
        [(3.0, -1.0), (3.0, 1.0)],  # a wall
    ]
    assert ray((0.0, 0.0), 0.0, segs, [0, -1], ray_owner=0) == pytest.approx(3.0)
    # another robot's sonar does see that edge
    assert ray((0.0, 0.0), 0.0, segs, [0, -1], ray_owner=1) == pytest.approx(0.2)


def test_rays_are_independent():
    wall = np.array([[(2.0, -5.0), (2.0, 5.0)]], dtype=float)
    got = cast_rays(
        np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0]]),
        np.array([[1.0, 0.0], [1.0, 0.0], [-1.0, 0.0]]),
        wall,
        np.array([0, 1, 2]),
        np.array([-1]),
        MAX,
    )
    assert got == pytest.approx([2.0, 1.0, MAX])


def test_box_segments_outline_the_body():
    segs = box_segments(np.array([[1.0, 2.0]]), np.array([0.0]), 0.44, 0.38)
    assert segs.shape == (4, 2, 2)
    corners = segs[:, 0, :]
    assert corners[:, 0].min() == pytest.approx(0.78)
    assert corners[:, 0].max() == pytest.approx(1.22)
    assert corners[:, 1].min() == pytest.approx(1.81)
    assert corners[:, 1].max() == pytest.approx(2.19)
    # closed: each edge ends where the next begins
    assert np.allclose(segs[:, 1, :], np.roll(segs[:, 0, :], -1, axis=0))


# ---- the sonar ring through the engine ---------------------------------------------------


def test_sonar_poses_sit_on_the_body_edge():
    assert len(POSES) == 8
    for (x, y, yaw), deg in zip(POSES, ANGLES):
        assert yaw == pytest.approx(math.radians(deg))
        on_front = abs(x - 0.22) < 1e-9
        on_side = abs(abs(y) - 0.19) < 1e-9
        assert on_front or on_side
        assert abs(x) <= 0.22 + 1e-9 and abs(y) <= 0.19 + 1e-9


@pytest.mark.parametrize(("x", "yaw"), [(6.0, 0.0), (5.0, 0.0), (7.0, 0.0)])
def test_front_sonars_read_distance_to_wall(x, yaw):
    world = dataclasses.replace(PAPER, robots=1)
    pose = (x, 3.0, yaw)
    engine = place(Engine(world, 0), [pose])
    ranges = engine.sonar(0).ranges
    assert len(ranges) == 8
    for k in FRONT:
        ox, _, a = sonar_origin(pose, k)
        expected = (8.0 - ox) / math.cos(a)  # the right wall is x = 8
        assert ranges[k] == pytest.approx(expected, abs=1e-9)
    # the +-90 degree sonars look at the walls y = 0 and y = 6 from the body sides
    assert ranges[0] == pytest.approx(3.0 - 0.19, abs=1e-9)
    assert ranges[7] == pytest.approx(3.0 - 0.19, abs=1e-9)


def test_front_sonars_facing_the_bottom_wall():
    world = dataclasses.replace(PAPER, robots=1)
    pose = (4.0, 1.5, -math.pi / 2)
    engine = place(Engine(world, 0), [pose])
    ranges = engine.sonar(0).ranges
    for k in FRONT:
        _, oy, a = sonar_origin(pose, k)
        assert ranges[k] == pytest.approx(oy / -math.sin(a), abs=1e-9)
        assert ranges[k] == pytest.approx((1.5 - 0.22) / math.cos(math.radians(10)), abs=1e-9)


def test_sonar_max_range_in_open_space():
    world = dataclasses.replace(PAPER, width=30.0, height=30.0, robots=1)
    engine = place(Engine(world, 0), [(15.0, 15.0, 0.7)])
    scan = engine.sonar(0)
    assert scan.ranges == pytest.approx((5.0,) * 8)
    geometry = engine.sonar_geometry()
    assert geometry.max_range == 5.0
    assert len(geometry.poses) == 8
    assert geometry.cone == pytest.approx(math.radians(15.0))


def test_sonar_sees_other_robot_box():
    world = dataclasses.replace(PAPER, robots=2)
    a = (3.0, 3.0, 0.0)
    b = (4.0, 3.0, 0.0)  # body box x in [3.78, 4.22], y in [2.81, 3.19]
    engine = place(Engine(world, 0), [a, b])
    ranges = engine.sonar(0).ranges
    for k in FRONT:
        ox, _, ang = sonar_origin(a, k)
        assert ranges[k] == pytest.approx((3.78 - ox) / math.cos(ang), abs=1e-9)
    # with the other robot out of the way, the same sonars see the wall
    place(engine, [a, (4.0, 5.0, 0.0)])
    for k in FRONT:
        ox, _, ang = sonar_origin(a, k)
        assert engine.sonar(0).ranges[k] == pytest.approx((8.0 - ox) / math.cos(ang), abs=1e-9)
    # and robot b never sees its own body
    place(engine, [a, b])
    for k in FRONT:
        ox, _, ang = sonar_origin(b, k)
        assert engine.sonar(1).ranges[k] == pytest.approx((8.0 - ox) / math.cos(ang), abs=1e-9)


def test_sonar_cache_is_refreshed_after_step():
    world = dataclasses.replace(PAPER, robots=1)
    engine = place(Engine(world, 0), [(5.0, 3.0, 0.0)])
    before = engine.sonar(0).ranges[3]
    for _ in range(10):
        engine.command(0, 0.5, 0.0)
        engine.step()
    after = engine.sonar(0).ranges[3]
    moved = engine.pos[0, 0] - 5.0
    assert moved > 0.05
    assert before - after == pytest.approx(moved / math.cos(math.radians(10)), abs=1e-3)


# ---- the fiducial finder ---------------------------------------------------------------


def _rb(pos, yaw, target):
    r, b = range_bearing(np.array([pos], dtype=float), np.array([yaw]), np.array([target]))
    return float(r[0, 0]), float(b[0, 0])


@pytest.mark.parametrize(
    ("pos", "yaw", "target", "rng", "bearing"),
    [
        ((1.0, 1.0), 0.0, (2.0, 2.0), math.sqrt(2), math.pi / 4),
        ((1.0, 1.0), math.pi / 2, (2.0, 2.0), math.sqrt(2), -math.pi / 4),
        ((0.0, 0.0), 0.0, (0.0, 3.0), 3.0, math.pi / 2),
        ((0.0, 0.0), 0.0, (3.0, 0.0), 3.0, 0.0),
        ((2.0, 1.0), -math.pi / 2, (2.0, -1.0), 2.0, 0.0),
        # wrapping: -pi/2 - 3pi/4 = -5pi/4 is 3pi/4; pi/2 + 3pi/4 = 5pi/4 is -3pi/4
        ((0.0, 0.0), 3 * math.pi / 4, (0.0, -1.0), 1.0, 3 * math.pi / 4),
        ((0.0, 0.0), -3 * math.pi / 4, (0.0, 1.0), 1.0, -3 * math.pi / 4),
        ((0.0, 0.0), 7.0, (1.0, 0.0), 1.0, -7.0 + 2 * math.pi),
    ],
)
def test_range_bearing_known_targets(pos, yaw, target, rng, bearing):
    r, b = _rb(pos, yaw, target)
    assert r == pytest.approx(rng)
    assert b == pytest.approx(bearing)
    assert -math.pi < b <= math.pi


@pytest.mark.parametrize(
    ("pos", "yaw", "target"),
    [
        ((0.0, 0.0), 0.0, (-1.0, 0.0)),
        ((0.0, 0.0), math.pi / 2, (0.0, -1.0)),
    ],
)
def test_range_bearing_dead_astern_is_pi(pos, yaw, target):
    # range_bearing promises bearings in (-pi, pi]: straight behind is +pi, not -pi
    _, b = _rb(pos, yaw, target)
    assert -math.pi < b <= math.pi
    assert b == pytest.approx(math.pi)


def test_range_bearing_shapes():
    pos = np.array([[0.0, 0.0], [1.0, 0.0]])
    yaw = np.array([0.0, math.pi])
    targets = np.array([[2.0, 0.0], [0.0, 2.0], [1.0, 1.0]])
    r, b = range_bearing(pos, yaw, targets)
    assert r.shape == b.shape == (2, 3)
    assert r[1] == pytest.approx([1.0, math.sqrt(5), 1.0])
    assert b[1, 0] == pytest.approx(math.pi) or b[1, 0] == pytest.approx(-math.pi)
    assert b[1, 2] == pytest.approx(-math.pi / 2)


def test_engine_fiducials_markers_and_robots():
    world = dataclasses.replace(PAPER, robots=3)
    engine = place(Engine(world, 0), [(4.0, 3.0, 0.0), (5.0, 3.0, 0.0), (4.0, 1.0, 0.0)])
    found = engine.fiducials(0).detections
    markers = sorted((d.kind, d.id) for d in found if d.kind != "robot")
    assert markers == [("station_B", 3), ("station_R", 1), ("station_R", 2), ("task", 4)]
    by_id = {d.id: d for d in found if d.kind != "robot"}
    assert by_id[1].range == pytest.approx(5.0)  # (0, 6)
    assert by_id[1].bearing == pytest.approx(math.atan2(3.0, -4.0))
    assert by_id[2].range == pytest.approx(5.0)  # (0, 0)
    assert by_id[2].bearing == pytest.approx(math.atan2(-3.0, -4.0))
    assert by_id[3].range == pytest.approx(4.0)  # (8, 3): dead ahead
    assert by_id[3].bearing == pytest.approx(0.0)
    assert by_id[4].range == pytest.approx(4.0)  # (0, 3): dead astern
    assert abs(by_id[4].bearing) == pytest.approx(math.pi)
    robots = sorted((d.range, d.bearing) for d in found if d.kind == "robot")
    assert [d.id for d in found if d.kind == "robot"] == [-1, -1]
    assert robots[0] == pytest.approx((1.0, 0.0))
    assert robots[1] == pytest.approx((2.0, -math.pi / 2))


def test_engine_fiducials_in_robot_frame():
    world = dataclasses.replace(PAPER, robots=2)
    engine = place(Engine(world, 0), [(4.0, 3.0, math.pi / 2), (4.0, 4.5, 0.0)])
    found = engine.fiducials(0).detections
    robot = [d for d in found if d.kind == "robot"]
    assert len(robot) == 1
    assert robot[0].range == pytest.approx(1.5)
    assert robot[0].bearing == pytest.approx(0.0, abs=1e-12)  # straight ahead
    b_station = [d for d in found if d.kind == "station_B"][0]
    assert b_station.bearing == pytest.approx(-math.pi / 2)  # to the right
    # robot 1 faces +x and sees robot 0 on its right: bearing -pi/2
    other = [d for d in engine.fiducials(1).detections if d.kind == "robot"]
    assert other[0].range == pytest.approx(1.5)
    assert other[0].bearing == pytest.approx(-math.pi / 2)


def test_engine_fiducials_respect_range():
    model = dataclasses.replace(PAPER.robot, fiducial_range=4.5)
    world = dataclasses.replace(PAPER, robots=3, robot=model)
    engine = place(Engine(world, 0), [(4.0, 3.0, 0.0), (5.0, 3.0, 0.0), (7.6, 5.6, 0.0)])
    # robot 2 is sqrt(3.6^2 + 2.6^2) = 4.44 m away: in range
    found = engine.fiducials(0).detections
    kinds = sorted(d.kind for d in found)
    # the R stations are 5 m away: out of range; B station and task 4 m: in range
    assert kinds == ["robot", "robot", "station_B", "task"]
    assert all(d.range <= 4.5 for d in found)
    place(engine, [(4.0, 3.0, 0.0), (5.0, 3.0, 0.0), (7.7, 5.7, 0.0)])  # 4.58 m: out of range
    kinds = sorted(d.kind for d in engine.fiducials(0).detections)
    assert kinds == ["robot", "station_B", "task"]


def test_engine_fiducials_exclude_self():
    world = dataclasses.replace(PAPER, robots=1)
    engine = place(Engine(world, 0), [(4.0, 3.0, 0.0)])
    fid = engine.fiducials(0)
    assert [d for d in fid.detections if d.kind == "robot"] == []
    assert len(fid.detections) == 4
    assert fid.time == engine.time


def test_culled_sensing_reads_exactly_what_testing_every_pair_reads(monkeypatch):
    """Many robots packed close together: the numpy reference's neighbour search and ray
    cut must not change a single reading (the kernel is held to it in test_unit_kernels)."""
    import simulator.engine as engine_module

    world = dataclasses.replace(PAPER, robots=40, width=12.0, height=9.0, spawn_margin=0.5)
    culled = Engine(world, 5)
    for _ in range(30):
        culled.commands(np.arange(40), np.full(40, 0.4), np.linspace(-1, 1, 40))
        culled.step()
    monkeypatch.setattr(engine_module, "DENSE_MAX", 10_000)
    dense = Engine(world, 5)
    dense.place([(float(x), float(y), float(a)) for (x, y), a in zip(culled.pos, culled.yaw)])
    culled.place([(float(x), float(y), float(a)) for (x, y), a in zip(culled.pos, culled.yaw)])
    monkeypatch.setattr(engine_module, "DENSE_MAX", 0)
    a = culled.sense_arrays_numpy()
    monkeypatch.setattr(engine_module, "DENSE_MAX", 10_000)
    b = dense.sense_arrays_numpy()
    assert (a["sonar"] < PAPER.robot.sonar_max).sum() > 100  # robots do see each other
    assert len(a["robots_seen"][0]) > 40 * 5
    for key in ("sonar", "range", "bearing", "pose", "in_task"):
        assert np.array_equal(a[key], b[key]), key
    for x, y in zip(a["robots_seen"], b["robots_seen"]):
        assert np.array_equal(x, y)


def step_in_every_state(engine: Engine, rng: np.random.Generator, k: int) -> list:
    """Step ``k`` of 300 with random commands and actuators; at step 100 every robot
    dies and restarts. The step's events."""
    robots = len(engine.names)
    if k == 100:
        engine.resources.levels[:] = 0.001
    engine.commands(np.arange(robots), rng.uniform(-0.2, 0.5, robots), rng.uniform(-1, 1, robots))
    for i in range(robots):
        engine.set_actuator(i, bool(rng.integers(2)))
    return engine.step()


@pytest.mark.parametrize("robots", [1, 3, 20])
def test_encoded_frames_are_the_sense_frames_encoded(robots):
    """The simulator sends frames packed straight from the readings: byte for byte the
    frames the messages would encode, in every kind of state (markers and robots in
    view, deaths, restarts, actuators on)."""
    from simulator.frames import FrameBuffer
    from swarm.messages import SenseFrame, decode

    cfg = load_config("paper", robots=robots)
    engine = Engine(cfg.world, 3)
    engine._frame_buffer = FrameBuffer(robots, 64)  # too small: the encoder asks for more
    rng = np.random.default_rng(3)
    seen_robot = seen_marker = 0
    for k in range(300):
        step_in_every_state(engine, rng, k)
        frames = engine.encoded_frames()
        assert frames == [engine.sense(i).encode() for i in range(robots)]
        kinds = [d.kind for f in frames for d in decode(SenseFrame, f).fiducials.detections]
        seen_robot += kinds.count("robot")
        seen_marker += len(kinds) - kinds.count("robot")
    assert seen_marker > 0
    assert seen_robot > 0 or robots == 1
    assert all(life.deaths >= 1 for life in engine.lives)
    assert len(engine._frame_buffer.buf) >= sum(map(len, frames))


@pytest.mark.parametrize("robots", [1, 3, 20])
def test_the_sense_batch_is_the_batch_of_the_frames_encoded(robots):
    """A host's sense batch is written from the frames the encoder left in its buffer:
    byte for byte the SenseBatch the messages would encode, tick after tick, whether or
    not the frames were split out as well."""
    from simulator.frames import FrameBuffer
    from swarm.messages import SenseBatch

    cfg = load_config("paper", robots=robots)
    engine = Engine(cfg.world, 3)
    engine._frame_buffer = FrameBuffer(robots, 64)  # too small: both ask for more
    rng = np.random.default_rng(5)
    for k in range(150):
        step_in_every_state(engine, rng, k)
        split = k % 2 == 0
        got = engine.frames_and_layouts(False, split=split)[0]
        frames = engine.last_frames()
        assert got == (frames if split else [])
        assert frames == [engine.sense(i).encode() for i in range(robots)]
        expected = SenseBatch(engine.tick, engine.time, engine.names, tuple(frames)).encode()
        assert engine.last_sense_batch() == expected


@pytest.mark.parametrize("sizes", [[], [0], [255, 256], [65535, 65536, 3], [7] * 16])
@pytest.mark.parametrize("tick", [0, 127, 128, 65536, 2**33])
def test_a_sense_batch_of_frames_of_any_size_is_msgpacks_own(sizes, tick):
    """Every header size: the bins of frames of 255, 256, 65535 and 65536 bytes, an array
    of 16 frames, the tick in every integer form."""
    from simulator.frames import BatchLayout, FrameBuffer
    from swarm.messages import SenseBatch

    frames = [bytes([k % 251]) * size for k, size in enumerate(sizes)]
    out = FrameBuffer(len(frames), 16)
    data = b"".join(frames)
    out.buf = np.frombuffer(data or b"\0", dtype=np.uint8).copy()
    out.offsets[:] = np.cumsum([0, *sizes])
    out.size, out.tick, out.time = len(data), tick, tick * 0.1
    names = tuple(f"r{k}" for k in range(len(frames)))
    assert out.frames() == frames
    expected = SenseBatch(tick, tick * 0.1, names, tuple(frames)).encode()
    assert out.batch(BatchLayout(names)) == expected


@pytest.mark.parametrize("robots", [1, 3, 20])
def test_the_layouts_beside_the_frames_are_the_frames_as_an_agent_reads_them(robots):
    """In process a sample carries its frame's layout, which the agent takes instead of
    reading the bytes: bit for bit the layout of the decoded frame and of the agent's
    own reading, in every kind of state, and the bytes are those written without it."""
    from agents.frames import read_frame
    from swarm.frame_layout import DETECTION_WIDTH, DETECTIONS, HEAD, ROBOT, SONARS, frame_array
    from swarm.messages import SenseFrame, decode

    cfg = load_config("paper", robots=robots)
    engine = Engine(cfg.world, 3)
    rng = np.random.default_rng(4)
    detections = robots_seen = deaths = 0
    # The last tick's layouts and their copies, as an agent keeps its last frame.
    kept: list[tuple[np.ndarray, np.ndarray]] = []
    for k in range(300):
        deaths += sum(event.event == "death" for _, event in step_in_every_state(engine, rng, k))
        frames, layouts = engine.frames_and_layouts(True)
        assert frames == engine.encoded_frames()
        assert len(layouts) == robots
        for payload, layout in zip(frames, layouts):
            expected = frame_array(decode(SenseFrame, payload))
            assert layout.dtype == np.float64 and layout.shape == expected.shape
            assert layout.tobytes() == expected.tobytes()
            assert read_frame(payload).data[: len(expected)].tobytes() == expected.tobytes()
            detections += int(layout[DETECTIONS])
            start = HEAD + int(layout[SONARS])
            robots_seen += int((layout[start::DETECTION_WIDTH] == ROBOT).sum())
        for old, copy in kept:  # a tick later, the arrays of the last are as they were
            assert np.array_equal(old, copy)
            assert not any(np.shares_memory(old, layout) for layout in layouts)
        kept = [(layout, layout.copy()) for layout in layouts]
    assert detections > 0 and deaths >= robots
    assert robots_seen > 0 or robots == 1
    assert engine.frames_and_layouts(False)[1] == []

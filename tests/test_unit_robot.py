"""Unit tests of the Pioneer 2DX motor model: speed limits, acceleration limits, watchdog."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from simulator.engine import SUBSTEPS, Engine
from simulator.robot import clip_command, motor_step
from swarm.config import RobotModel, load_config

MODEL = RobotModel()
DT = 0.1
MAX_V = 0.5
MAX_W = math.radians(90.0)
ACCEL_V = 0.3
ACCEL_W = math.radians(100.0)


def big_world(robots: int = 1):
    """The paper's world in a 20 m x 20 m arena, so that nothing is near the robot."""
    world = load_config("paper").world
    return dataclasses.replace(world, width=20.0, height=20.0, robots=robots)


def assert_lagged(got: float, ideal: float, speed: float) -> None:
    """``got`` is ``ideal`` (the integral of the motor speed) less at most one physics
    substep at ``speed``: Chipmunk moves bodies with the velocity of the previous substep,
    so the body trails the motor by up to dt / SUBSTEPS, and the gap does not grow."""
    lag = abs(speed) * DT / SUBSTEPS
    lo, hi = sorted((ideal, ideal - math.copysign(lag, ideal)))
    assert lo - 0.003 <= got <= hi + 0.003, (got, ideal, lag)


def engine_at(pose, robots: int = 1) -> Engine:
    engine = Engine(big_world(robots), seed=0)
    engine.place([pose])
    return engine


# ---- clip_command --------------------------------------------------------------------


def test_model_defaults_match_pioneer():
    assert MODEL.max_v == 0.5
    assert MODEL.max_w == pytest.approx(MAX_W)
    assert MODEL.accel_v == 0.3
    assert MODEL.accel_w == pytest.approx(ACCEL_W)
    assert MODEL.watchdog_s == 0.5


@pytest.mark.parametrize(
    ("v", "w", "expected"),
    [
        (1.0, 3.0, (MAX_V, MAX_W)),
        (-1.0, -3.0, (-MAX_V, -MAX_W)),
        (0.7, -0.2, (MAX_V, -0.2)),
        (-0.2, 2.0, (-0.2, MAX_W)),
        (0.3, -1.0, (0.3, -1.0)),
        (0.5, MAX_W, (MAX_V, MAX_W)),
        (0.0, 0.0, (0.0, 0.0)),
    ],
)
def test_clip_command(v, w, expected):
    got = clip_command(MODEL, v, w)
    assert got == pytest.approx(expected)


# ---- motor_step ----------------------------------------------------------------------


def _step(current, target, last=0.0, now=0.0):
    return motor_step(
        MODEL,
        np.array([current], dtype=float),
        np.array([target], dtype=float),
        np.array([last]),
        now,
        DT,
    )[0]


def test_motor_step_limits_acceleration_both_signs():
    up = _step((0.0, 0.0), (MAX_V, MAX_W))
    assert up == pytest.approx((ACCEL_V * DT, ACCEL_W * DT))
    down = _step((0.0, 0.0), (-MAX_V, -MAX_W))
    assert down == pytest.approx((-ACCEL_V * DT, -ACCEL_W * DT))
    # decelerating is limited as well
    brake = _step((0.4, 1.0), (0.0, 0.0))
    assert brake == pytest.approx((0.4 - ACCEL_V * DT, 1.0 - ACCEL_W * DT))


def test_motor_step_small_change_is_reached_in_one_step():
    out = _step((0.2, 0.1), (0.21, 0.05))
    assert out == pytest.approx((0.21, 0.05))


def test_motor_step_reaches_target_without_overshoot():
    current = np.zeros(2)
    history = []
    for k in range(40):
        current = _step(current, (MAX_V, -MAX_W), last=k * DT, now=k * DT)
        history.append(current.copy())
    vs = [h[0] for h in history]
    ws = [h[1] for h in history]
    # 0.5 m/s at 0.03 m/s per step takes 17 steps; 90 deg/s at 10 deg/s per step takes 9
    assert vs[15] == pytest.approx(16 * ACCEL_V * DT)
    assert vs[16] == pytest.approx(MAX_V)
    assert ws[7] == pytest.approx(-8 * ACCEL_W * DT)
    assert ws[8] == pytest.approx(-MAX_W)
    assert max(vs) <= MAX_V + 1e-12
    assert min(ws) >= -MAX_W - 1e-12
    assert vs[-1] == pytest.approx(MAX_V)
    assert ws[-1] == pytest.approx(-MAX_W)
    steps = np.diff(np.array([[0.0, 0.0]] + history), axis=0)
    assert np.all(np.abs(steps[:, 0]) <= ACCEL_V * DT + 1e-12)
    assert np.all(np.abs(steps[:, 1]) <= ACCEL_W * DT + 1e-12)


def test_motor_step_stale_command_brakes():
    # the last command is 0.6 s old: more than the watchdog's 0.5 s
    out = _step((0.3, 0.5), (MAX_V, MAX_W), last=0.0, now=0.6)
    assert out == pytest.approx((0.3 - ACCEL_V * DT, 0.5 - ACCEL_W * DT))
    # exactly 0.5 s old still counts as fresh
    fresh = _step((0.3, 0.5), (MAX_V, MAX_W), last=0.0, now=0.5)
    assert fresh == pytest.approx((0.3 + ACCEL_V * DT, 0.5 + ACCEL_W * DT))


def test_motor_step_is_per_robot():
    out = motor_step(
        MODEL,
        np.zeros((2, 2)),
        np.array([[MAX_V, 0.0], [MAX_V, 0.0]]),
        np.array([0.0, -5.0]),  # robot 1's command is stale
        1.0 - 0.5,
        DT,
    )
    assert out[0] == pytest.approx((ACCEL_V * DT, 0.0))
    assert out[1] == pytest.approx((0.0, 0.0))


# ---- the watchdog through the engine ----------------------------------------------------


def test_watchdog_brakes_after_half_a_second_without_command():
    engine = engine_at((10.0, 10.0, 0.0))
    engine.command(0, MAX_V, 0.0)  # once, at t = 0
    vs = []
    commanded = []
    for _ in range(20):
        engine.step()
        vs.append(float(engine.motor[0, 0]))
        commanded.append(engine.status(0).commanded)
    # steps at t = 0.0 .. 0.5 still drive (accelerating), then the watchdog brakes
    expected = [0.03, 0.06, 0.09, 0.12, 0.15, 0.18, 0.15, 0.12, 0.09, 0.06, 0.03] + [0.0] * 9
    assert vs == pytest.approx(expected, abs=1e-9)
    assert engine.odometry(0).v == pytest.approx(0.0, abs=1e-12)
    # status reports the command as live up to 0.5 s after it
    assert commanded[:5] == [True] * 5
    assert commanded[5:] == [False] * 15
    # the robot has stopped moving
    before = engine.pos[0].copy()
    for _ in range(5):
        engine.step()
    assert np.hypot(*(engine.pos[0] - before)) < 1e-3


def test_watchdog_not_triggered_by_commands_within_period():
    engine = engine_at((10.0, 10.0, 0.0))
    for k in range(40):
        if k % 5 == 0:  # a command every 0.5 s keeps the motors on
            engine.command(0, MAX_V, 0.0)
        engine.step()
    assert engine.motor[0, 0] == pytest.approx(MAX_V)


def test_watchdog_also_stops_turning():
    engine = engine_at((10.0, 10.0, 0.0))
    engine.command(0, 0.0, MAX_W)
    for _ in range(30):
        engine.step()
    assert engine.motor[0, 1] == pytest.approx(0.0, abs=1e-12)
    yaw = float(engine.yaw[0])
    engine.step()
    assert float(engine.yaw[0]) == pytest.approx(yaw, abs=1e-4)


# ---- kinematics through the engine ---------------------------------------------------


def _ramp(target: float, accel: float, steps: int) -> list[float]:
    """The motor speed at each step when ramping from 0 towards ``target``."""
    out, v = [], 0.0
    for _ in range(steps):
        v = min(v + accel * DT, target) if target >= 0 else max(v - accel * DT, target)
        out.append(v)
    return out


@pytest.mark.parametrize(("v", "yaw"), [(MAX_V, 0.6), (0.3, -2.0), (-0.4, 2.5)])
def test_straight_drive_along_heading(v, yaw):
    start = (10.0, 10.0, yaw)
    engine = engine_at(start)
    steps = 40
    for _ in range(steps):
        engine.command(0, v, 0.0)
        engine.step()
    expected = sum(_ramp(v, ACCEL_V, steps)) * DT
    d = engine.pos[0] - np.array(start[:2])
    along = d[0] * math.cos(yaw) + d[1] * math.sin(yaw)
    across = -d[0] * math.sin(yaw) + d[1] * math.cos(yaw)
    assert_lagged(along, expected, v)
    assert abs(across) < 0.005
    assert float(engine.yaw[0]) == pytest.approx(yaw, abs=1e-3)
    assert engine.odometry(0).v == pytest.approx(v)


def test_straight_drive_full_speed_distance_by_hand():
    # 16 steps of 0.03 k m/s, then 24 steps at 0.5 m/s: 0.408 + 1.2 = 1.608 m in 4 s
    engine = engine_at((10.0, 10.0, 0.0))
    for _ in range(40):
        engine.command(0, 1.0, 0.0)  # clipped to 0.5 m/s
        engine.step()
    assert_lagged(engine.pos[0, 0] - 10.0, 1.608, MAX_V)
    # at cruise speed the robot covers exactly 0.05 m per step
    x = engine.pos[0, 0]
    engine.command(0, 1.0, 0.0)
    engine.step()
    assert engine.pos[0, 0] - x == pytest.approx(MAX_V * DT, abs=1e-4)
    assert engine.pos[0, 1] == pytest.approx(10.0, abs=0.005)


@pytest.mark.parametrize("w", [0.5, -1.0, MAX_W])
def test_turning_changes_yaw(w):
    engine = engine_at((10.0, 10.0, 0.3))
    steps = 20
    for _ in range(steps):
        engine.command(0, 0.0, w)
        engine.step()
    expected = sum(_ramp(w, ACCEL_W, steps)) * DT
    assert_lagged(float(engine.yaw[0]) - 0.3, expected, w)
    # turning on the spot does not move the centre
    assert np.hypot(*(engine.pos[0] - (10.0, 10.0))) < 0.005
    assert engine.odometry(0).w == pytest.approx(w)


def test_turn_rate_is_clipped():
    engine = engine_at((10.0, 10.0, 0.0))
    steps = 20
    for _ in range(steps):
        engine.command(0, 0.0, 10.0)
        engine.step()
    expected = sum(_ramp(MAX_W, ACCEL_W, steps)) * DT
    assert_lagged(float(engine.yaw[0]), expected, MAX_W)
    assert engine.motor[0, 1] == pytest.approx(MAX_W)


def test_drive_and_turn_follows_an_arc():
    engine = engine_at((10.0, 10.0, 0.0))
    v, w = 0.4, 0.4
    for _ in range(40):  # both speeds are reached well within 4 s
        engine.command(0, v, w)
        engine.step()
    points, yaws = [], []
    for _ in range(40):
        engine.command(0, v, w)
        engine.step()
        points.append(engine.pos[0].copy())
        yaws.append(float(engine.yaw[0]))
    # yaw grows at w, and the path is a circle of radius v / w = 1 m, at speed v
    assert yaws[-1] - yaws[0] == pytest.approx(w * 3.9, abs=1e-3)
    p = np.array(points)
    a = np.c_[2 * p, np.ones(len(p))]
    cx, cy, c = np.linalg.lstsq(a, (p**2).sum(1), rcond=None)[0]
    radius = math.sqrt(c + cx**2 + cy**2)
    assert radius == pytest.approx(v / w, abs=0.005)
    speeds = np.hypot(*np.diff(p, axis=0).T) / DT
    assert speeds == pytest.approx(v, abs=1e-3)
    # the centre lies to the robot's left (counter-clockwise turn)
    yaw = yaws[-1]
    to_centre = np.array([cx, cy]) - p[-1]
    assert to_centre @ np.array([-math.sin(yaw), math.cos(yaw)]) > 0.95


def test_stepping_makes_no_native_buffers(monkeypatch):
    """Each pymunk.batch.Buffer that is dropped leaks native memory (pymunk 7): the
    engine makes its buffers once, so that a long run's memory stays flat (the soak
    measured +28 % over four hours before)."""
    import pymunk.batch

    engine = Engine(load_config("paper", robots=3).world, 1)
    made = []
    real = pymunk.batch.Buffer

    def counting_buffer(*args, **kwargs):
        made.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(pymunk.batch, "Buffer", counting_buffer)
    everyone = np.arange(3)
    for _ in range(20):
        engine.sense_arrays()
        engine.commands(everyone, np.full(3, 0.3), np.full(3, 0.5))
        engine.step()
    assert made == []

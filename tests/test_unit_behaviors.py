"""Unit tests of the potential-field behaviours, and a closed loop of agent and simulator."""

from __future__ import annotations

import math

import pytest

from agents.behaviors import Sonars, nearest, steer
from agents.core import AgentCore
from simulator.engine import Engine
from swarm.config import BehaviorConfig, load_config, with_robots
from swarm.messages import Fiducial

CFG = load_config("paper")
B = BehaviorConfig()
SONARS = Sonars.from_geometry(Engine(load_config("paper").world, 1).sonar_geometry())
FREE = (5.0,) * 8
# sonar order: -90, -50, -30, -10, 10, 30, 50, 90 degrees
RIGHT_50, FRONT_R, FRONT_L, LEFT_50 = 1, 3, 4, 6


def echoes(**close: float) -> tuple[float, ...]:
    ranges = list(FREE)
    for index, r in close.items():
        ranges[int(index.removeprefix("s"))] = r
    return tuple(ranges)


def goal(range_: float, bearing: float, kind: str = "station_R") -> Fiducial:
    return Fiducial(kind, 1, range_, bearing)


def test_sonars_from_geometry():
    assert len(SONARS.x) == 8
    assert SONARS.max_range == 5.0
    assert SONARS.cos[FRONT_L] == pytest.approx(math.cos(math.radians(10)))
    assert SONARS.sin[FRONT_L] == pytest.approx(math.sin(math.radians(10)))
    assert SONARS.sin[0] == pytest.approx(-1.0)
    assert SONARS.x[FRONT_R] == pytest.approx(0.22)


def test_goal_ahead_drives_straight():
    v, w = steer(goal(3.0, 0.0), FREE, SONARS, (), B)
    assert v == pytest.approx(B.max_v)
    assert w == pytest.approx(0.0, abs=1e-12)


def test_goal_left_turns_left_and_right_turns_right():
    v, w = steer(goal(3.0, 0.5), FREE, SONARS, (), B)
    assert w == pytest.approx(B.turn_gain * 0.5)
    assert v == pytest.approx(B.max_v * math.cos(0.5))
    v, w = steer(goal(3.0, -0.5), FREE, SONARS, (), B)
    assert w == pytest.approx(-B.turn_gain * 0.5)
    assert v > 0


def test_turn_rate_is_limited():
    _, w = steer(goal(3.0, 1.4), FREE, SONARS, (), B)
    assert w == pytest.approx(B.max_w)
    _, w = steer(goal(3.0, -1.4), FREE, SONARS, (), B)
    assert w == pytest.approx(-B.max_w)


def test_goal_behind_turns_on_the_spot_when_front_is_clear():
    v, w = steer(goal(3.0, 2.8), FREE, SONARS, (), B)
    assert v == 0.0
    assert w == pytest.approx(B.max_w)


def test_goal_behind_with_blocked_front_backs_up():
    front = echoes(s3=0.2, s4=0.2)
    v, w = steer(goal(3.0, 2.8), front, SONARS, (), B)
    assert v == pytest.approx(-B.backup_speed)
    assert v < 0
    assert w > 0
    v, w = steer(goal(3.0, -2.8), front, SONARS, (), B)
    assert v < 0 and w < 0


def test_obstacle_on_the_right_pushes_heading_left():
    v0, w0 = steer(goal(3.0, 0.0), FREE, SONARS, (), B)
    v, w = steer(goal(3.0, 0.0), echoes(s1=0.2), SONARS, (), B)
    assert w > 0.1
    assert v < v0
    v, w = steer(goal(3.0, 0.0), echoes(s0=0.15), SONARS, (), B)
    assert w > 0.1


def test_obstacle_on_the_left_pushes_heading_right():
    v, w = steer(goal(3.0, 0.0), echoes(s6=0.2), SONARS, (), B)
    assert w < -0.1
    v, w = steer(goal(3.0, 0.0), echoes(s5=0.3), SONARS, (), B)
    assert w < -0.1


def test_far_echo_does_not_repel():
    v, w = steer(goal(3.0, 0.0), echoes(s1=0.71, s6=1.5), SONARS, (), B)
    assert (v, w) == pytest.approx((B.max_v, 0.0))


def test_repulsion_grows_as_echo_nears():
    turns = [steer(goal(3.0, 0.0), echoes(s1=r), SONARS, (), B)[1] for r in (0.6, 0.4, 0.2)]
    assert 0 < turns[0] < turns[1] < turns[2]


def test_repulsion_fades_near_the_goal():
    # goals stand on walls: within 0.5 m of the goal the wall's echo must not repel
    v, w = steer(goal(0.5, 0.0), echoes(s3=0.15, s4=0.15), SONARS, (), B, stop_range=0.3)
    assert v > 0
    assert w == pytest.approx(0.0, abs=1e-12)


def test_robot_detection_repels():
    other = Fiducial("robot", -1, 0.5, 0.4)  # a robot close, front-left
    v, w = steer(goal(3.0, 0.0), FREE, SONARS, (other,), B)
    assert w < 0
    far = Fiducial("robot", -1, 1.5, 0.4)
    assert steer(goal(3.0, 0.0), FREE, SONARS, (far,), B) == pytest.approx((B.max_v, 0.0))
    # a marker is not a robot: it never repels
    marker = Fiducial("task", 4, 0.5, 0.4)
    assert steer(goal(3.0, 0.0), FREE, SONARS, (marker,), B) == pytest.approx((B.max_v, 0.0))


def test_no_goal_nothing_near_stands_still():
    assert steer(None, FREE, SONARS, (), B) == (0.0, 0.0)


def test_no_goal_but_obstacle_moves_away():
    v, w = steer(None, echoes(s3=0.2, s4=0.2), SONARS, (), B)
    assert abs(w) == pytest.approx(B.max_w)  # turn away, either way
    assert v == pytest.approx(-B.backup_speed)  # backing off the obstacle


def test_speed_plan_stops_at_stop_range():
    v, _ = steer(goal(0.3, 0.0), FREE, SONARS, (), B, stop_range=0.3)
    assert v == pytest.approx(0.0, abs=1e-12)
    v, _ = steer(goal(0.25, 0.0), FREE, SONARS, (), B, stop_range=0.3)
    assert v == pytest.approx(0.0, abs=1e-12)
    # approaching: v = sqrt(2 a d) with a = 0.25 m/s^2 until it reaches max_v
    for d in (0.02, 0.1, 0.3):
        v, _ = steer(goal(0.3 + d, 0.0), FREE, SONARS, (), B, stop_range=0.3)
        assert v == pytest.approx(math.sqrt(2 * B.brake_accel * d))
    v, _ = steer(goal(1.0, 0.0), FREE, SONARS, (), B, stop_range=0.3)
    assert v == pytest.approx(B.max_v)
    speeds = [
        steer(goal(r, 0.0), FREE, SONARS, (), B, stop_range=0.45)[0]
        for r in (0.9, 0.7, 0.6, 0.5, 0.46)
    ]
    assert speeds == sorted(speeds, reverse=True)
    assert speeds[-1] < 0.1


def test_nearest():
    d = (
        Fiducial("station_R", 1, 4.0, 0.1),
        Fiducial("station_R", 2, 2.0, -0.1),
        Fiducial("station_B", 3, 1.0, 0.0),
        Fiducial("robot", -1, 0.5, 0.0),
    )
    assert nearest(d, "station_R").id == 2
    assert nearest(d, "station_B").id == 3
    assert nearest(d, "task") is None
    assert nearest((), "robot") is None


# ---- closed loop ----------------------------------------------------------------------------


def test_closed_loop_robot_refuels():
    cfg = with_robots(CFG, 1)
    engine = Engine(cfg.world, 0)
    agent = AgentCore(cfg, "rl", 0, "r0", Sonars.from_geometry(engine.sonar_geometry()))
    rises = 0
    prev = engine.status(0).levels
    max_v, max_w = 0.0, 0.0
    for _ in range(3000):  # 300 simulated seconds
        out = agent.on_sense(engine.sense(0))
        engine.command(0, out.velocity.v, out.velocity.w)
        if out.task:
            engine.set_actuator(0, out.task.on)
        engine.step()
        status = engine.status(0)
        power = engine.power(0)
        if any(r and x > p for r, x, p in zip(power.refilling, status.levels, prev)):
            rises += 1
        prev = status.levels
        max_v = max(max_v, abs(float(engine.motor[0, 0])))
        max_w = max(max_w, abs(float(engine.motor[0, 1])))
    assert rises >= 10  # at least a second of refuelling
    assert agent.learner.updates > 0
    assert max_v <= 0.5 + 1e-9 and max_w <= math.radians(90) + 1e-9
    assert max_v > 0.1  # it did drive
    assert engine.time == pytest.approx(300.0)

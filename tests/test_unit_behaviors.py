"""Unit tests of the potential-field behaviours, and a closed loop of agent and simulator."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.behaviors import Sonars, nearest, steer
from agents.core import AgentCore
from agents.frames import read_frame
from simulator.engine import Engine
from swarm.config import RESOURCE_TYPES, BehaviorConfig, load_config, with_robots
from swarm.messages import Fiducial, Fiducials, Odometry, Power, SenseFrame, SonarScan, TaskState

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


def _python_steer(goal, ranges, sonars, detections, cfg, stop_range=0.0):
    """The behaviour as it was written in Python before it was compiled: the reference
    that the kernel must match bit for bit, or seeded runs would change their results."""
    max_v, max_w = cfg.max_v, cfg.max_w
    fx = fy = 0.0
    goal_range = math.inf
    if goal is not None:
        goal_range = goal.range
        fx += cfg.attract_gain * math.cos(goal.bearing)
        fy += cfg.attract_gain * math.sin(goal.bearing)
    fade = min(1.0, max(0.0, (goal_range - 0.5) / 1.0))
    d0 = cfg.repel_distance
    for r, c, s in zip(ranges, sonars.cos, sonars.sin):
        if r < d0:
            push = cfg.repel_gain * (1.0 / max(r, 0.05) - 1.0 / d0) * fade
            fx -= push * c
            fy -= push * s
    d1 = cfg.robot_repel_distance
    for d in detections:
        if d.kind == "robot" and d.range < d1:
            push = cfg.repel_gain * (1.0 / max(d.range, 0.1) - 1.0 / d1)
            fx -= push * math.cos(d.bearing)
            fy -= push * math.sin(d.bearing)
    if fx == 0.0 and fy == 0.0:
        return 0.0, 0.0
    heading = math.atan2(fy, fx)
    w = max(-max_w, min(max_w, cfg.turn_gain * heading))
    if abs(heading) > math.pi / 2:
        blocked = any(r < cfg.front_clearance for r, c in zip(ranges, sonars.cos) if c > 0.5)
        return (-cfg.backup_speed if blocked else 0.0), w
    v = max_v * math.cos(heading)
    if goal is not None:
        v = min(v, math.sqrt(2.0 * cfg.brake_accel * max(0.0, goal_range - stop_range)))
    return v, w


_ranges = st.lists(st.floats(0.0, 5.0), min_size=8, max_size=8)
_detection = st.builds(
    Fiducial,
    st.sampled_from(["station_R", "station_B", "task", "robot", "beacon"]),
    st.integers(-1, 9),
    st.floats(0.0, 8.0),
    st.floats(-math.pi, math.pi),
)


@settings(max_examples=500, deadline=None)
@given(_ranges, st.lists(_detection, max_size=6), st.sampled_from([0, 1, 2, None]))
def test_the_compiled_behaviour_is_the_python_one_bit_for_bit(ranges, detections, action):
    """An agent's compiled answer to a frame (the view path) is the Python potential
    field's, to the last bit, for every action and any sonar and detections."""
    frame = SenseFrame(
        7,
        0.7,
        Odometry(0.7, 1.0, 1.0, 0.0, 0.0, 0.0),
        SonarScan(0.7, tuple(ranges)),
        Fiducials(0.7, tuple(detections)),
        Power(0.7, RESOURCE_TYPES, (0.5, 0.5), (False, False)),
        TaskState(0.7, bool(len(detections) % 2), False, 0.0),
        7.0,
        0,
    )
    agent = AgentCore(CFG, "rl", 1, "r0", SONARS)
    agent.action = action
    v, w, actuator = agent._behave(read_frame(frame.encode()))
    name = ("refuel_R", "refuel_B", "work", "work")[3 if action is None else action]
    if name == "work":
        goal = nearest(detections, "task")
        settled = frame.task.in_area and (goal is None or goal.range <= B.settle_range)
        expected = (
            (0.0, 0.0)
            if settled
            else _python_steer(goal, ranges, SONARS, detections, B, B.settle_range)
        )
        assert actuator
    else:
        goal = nearest(detections, "station_R" if name == "refuel_R" else "station_B")
        expected = _python_steer(goal, ranges, SONARS, detections, B, B.station_stop_range)
        assert not actuator
    assert (v, w) == expected
    assert [math.copysign(1.0, x) for x in (v, w)] == [math.copysign(1.0, x) for x in expected]

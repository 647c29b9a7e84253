"""The compiled step (simulator/step_kernels.py) computes what numpy computed, to the bit.

The references below are the numpy formulations the engine used before the kernels (and
that the kernels' docstrings state); hypothesis draws the states, stale commands, robots
at rest, on stations and in the task area, levels near 0 and 1 included.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from simulator import step_kernels
from simulator.resources import ResourceModel, ResourceStep
from swarm.config import RESOURCE_TYPES, load_config

WORLD = load_config("paper").world
MODEL = WORLD.robot
DT = WORLD.dt


def _motors_reference(motor, target, last_command, now, holding):
    stale = (now - last_command) > MODEL.watchdog_s + 1e-9
    change = target - motor
    change[stale] = 0.0 - motor[stale]
    limits = np.array([MODEL.accel_v * DT, MODEL.accel_w * DT])
    after = motor + np.minimum(np.maximum(change, -limits), limits)
    stopped = (target == 0.0).all(axis=1) | stale
    still = (after == 0.0).all(axis=1) & stopped
    return after, still, np.flatnonzero(still != holding)


# speeds and targets: often exactly zero or at a limit's distance, as in a run
_speed = st.one_of(
    st.just(0.0),
    st.sampled_from([MODEL.accel_v * DT, -MODEL.accel_w * DT, MODEL.max_v, -MODEL.max_w]),
    st.floats(-2.0, 2.0, allow_nan=False),
)


@st.composite
def _motor_states(draw):
    n = draw(st.integers(1, 40))
    motor = draw(hnp.arrays(float, (n, 2), elements=_speed))
    target = draw(hnp.arrays(float, (n, 2), elements=_speed))
    last = draw(hnp.arrays(float, n, elements=st.sampled_from([-math.inf, 0.0, 9.4, 9.5, 10.0])))
    holding = draw(hnp.arrays(bool, n))
    return motor, target, last, holding


@settings(max_examples=300, deadline=None)
@given(_motor_states())
def test_motors_match_numpy(state):
    motor, target, last, holding = state
    now = 10.0
    after, still, changed = _motors_reference(motor.copy(), target, last, now, holding)
    got_motor, got_holding = motor.copy(), holding.copy()
    got_changed = step_kernels.motors(
        got_motor,
        target,
        last,
        now,
        MODEL.watchdog_s + 1e-9,
        MODEL.accel_v * DT,
        MODEL.accel_w * DT,
        got_holding,
    )
    assert np.array_equal(got_motor, after)  # bit for bit, signs of zero aside
    assert np.array_equal(got_holding, still)
    assert got_changed.tolist() == changed.tolist()


@settings(max_examples=200, deadline=None)
@given(
    st.integers(1, 30).flatmap(
        lambda n: st.tuples(
            hnp.arrays(float, (n, 4), elements=st.floats(-10.0, 10.0)),
            hnp.arrays(float, (n, 2), elements=_speed),
        )
    )
)
def test_control_velocities_match_numpy(drawn):
    """Bodies and control bodies interleaved as in the space: robot i's body at row 2i."""
    half, motor = drawn
    state = np.concatenate([half, half[::-1]])
    n = len(motor)
    body_rows = np.arange(n, dtype=np.intp) * 2 % len(state)
    control_rows = (body_rows + 1) % len(state)
    if len(set(body_rows) | set(control_rows)) < 2 * n:
        return  # rows must be distinct, as in a space
    expected = state.copy()
    a = expected[body_rows, 0]
    expected[control_rows, 1] = motor[:, 0] * np.cos(a)
    expected[control_rows, 2] = motor[:, 0] * np.sin(a)
    expected[control_rows, 3] = motor[:, 1]
    got = np.full((len(state), 3), np.nan)
    step_kernels.control_velocities(state, body_rows, control_rows, motor, got)
    assert np.array_equal(got, expected[:, 1:])


def _resources_reference(model: ResourceModel, pos, actuator, dt):
    d = pos[:, None, :] - model._station_xy[None, :, :]
    inside = (d**2).sum(-1) <= model._station_r2[None, :]
    gain = inside @ model._gain
    refilling = (gain > 0) & (model.levels < 1.0)
    levels = np.minimum(np.maximum(model.levels + (gain - model.consumption) * dt, 0.0), 1.0)
    died = (levels <= 0.0).any(axis=1)
    in_task = ((pos - model._task_xy) ** 2).sum(-1) <= model._task_r2
    return levels, refilling, in_task, in_task & actuator, died


@st.composite
def _resource_states(draw):
    n = draw(st.integers(1, 30))
    places = [(s.x, s.y, s.radius) for s in WORLD.stations]
    ta = WORLD.task_area
    places.append((ta.x, ta.y, ta.radius))
    pos = []
    for _ in range(n):
        x, y, r = draw(st.sampled_from(places))
        # inside, on the rim, just outside, or anywhere
        k = draw(st.sampled_from([0.0, 0.5, 0.999999, 1.0, 1.000001, None]))
        angle = draw(st.floats(-math.pi, math.pi))
        if k is None:
            pos.append((draw(st.floats(0, WORLD.width)), draw(st.floats(0, WORLD.height))))
        else:
            pos.append((x + k * r * math.cos(angle), y + k * r * math.sin(angle)))
    level = st.one_of(st.sampled_from([0.0, 1e-6, 0.9999, 1.0]), st.floats(0.0, 1.0))
    levels = draw(hnp.arrays(float, (n, len(RESOURCE_TYPES)), elements=level))
    consumption = draw(hnp.arrays(float, (n, 2), elements=st.floats(0.0, 0.05)))
    actuator = draw(hnp.arrays(bool, n))
    return np.array(pos), levels, consumption, actuator


@settings(max_examples=300, deadline=None)
@given(_resource_states())
def test_resources_match_numpy(state):
    pos, levels, consumption, actuator = state
    model = ResourceModel(WORLD, consumption)
    model.levels = levels.copy()
    expected = _resources_reference(model, pos, actuator, DT)
    again = ResourceModel(WORLD, consumption)
    again.levels = levels.copy()
    n = len(pos)
    written_over = ResourceStep(  # the engine's last step, full of another step's values
        np.ones((n, 2), bool), np.ones(n, bool), np.ones(n, bool), np.ones(n, bool), np.arange(n)
    )
    step = model.step(pos, actuator, DT)
    into = again.step(pos, actuator, DT, into=written_over)
    assert into is written_over
    for field in ("refilling", "in_task", "working", "died", "dead"):
        assert np.array_equal(getattr(into, field), getattr(step, field)), field
    assert np.array_equal(again.levels, model.levels)
    assert np.array_equal(model.levels, expected[0])
    assert np.array_equal(step.refilling, expected[1])
    assert np.array_equal(step.in_task, expected[2])
    assert np.array_equal(step.working, expected[3])
    assert np.array_equal(step.died, expected[4])
    assert step.dead.tolist() == np.flatnonzero(expected[4]).tolist()
    assert np.array_equal(model.in_task_area(pos), expected[2])


@settings(max_examples=200, deadline=None)
@given(
    st.integers(0, 12).flatmap(
        lambda n: st.tuples(
            hnp.arrays(float, (n, 3), elements=st.floats(0.0, 10.0)),
            hnp.arrays(
                float, (n, 3), elements=st.floats(-math.pi, math.pi) | st.sampled_from([1.0, -1.0])
            ),
        )
    )
)
def test_in_view_matches_numpy(drawn):
    rng, bearing = drawn
    reach, half_fov = 8.0, 1.0  # bearings of exactly +-1.0 sit on the edge
    expected = (rng <= reach) & (bearing >= -half_fov) & (bearing <= half_fov)
    assert np.array_equal(step_kernels.in_view(rng, bearing, reach, half_fov), expected)
    flat = step_kernels.in_view(rng.ravel(), bearing.ravel(), reach, half_fov)
    assert np.array_equal(flat, expected.ravel())

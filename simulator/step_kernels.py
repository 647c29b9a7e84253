"""The per-step state updates of every robot in compiled loops (numba): motors, traction,
the control bodies' velocities and the resources.

Each one computes what the numpy formulation in its docstring computes, term for term,
so the numbers are the same to the bit (tests/test_unit_step_kernels.py holds them to
it). At a few robots numpy's cost is its per-call overhead, a microsecond or more for each
of the dozens of small operations of a step; these loops make one call each.
"""

from __future__ import annotations

import math
from functools import partial

import numpy as np

from simulator import chipmunk
from swarm.jit import compiled


@compiled
def motors(
    motor: np.ndarray,
    target: np.ndarray,
    last_command: np.ndarray,
    now: float,
    stale_after: float,
    limit_v: float,
    limit_w: float,
    holding: np.ndarray,
) -> np.ndarray:
    """Advance the wheel speeds ``motor`` (N, 2) in place by one step, and say whose
    traction must change.

    The speeds are :func:`simulator.robot.motor_step`'s: each moves toward its target by
    at most ``limit_v`` (``limit_w``), toward 0 for a robot whose last command is older
    than ``stale_after``. A robot holds (static friction) when its motors are at rest and
    it has nothing to do: its target is zero or its command stale. ``holding`` (N,) bool
    is updated in place; the indices whose flag changed are returned.
    """
    n = motor.shape[0]
    changed = np.empty(n, dtype=np.int64)
    count = 0
    for i in range(n):
        stale = (now - last_command[i]) > stale_after
        still = True
        for k in range(2):
            limit = limit_v if k == 0 else limit_w
            current = motor[i, k]
            change = 0.0 - current if stale else target[i, k] - current
            motor[i, k] = current + min(max(change, -limit), limit)
            still = still and motor[i, k] == 0.0
        stopped = stale or (target[i, 0] == 0.0 and target[i, 1] == 0.0)
        hold = still and stopped
        if hold != holding[i]:
            holding[i] = hold
            changed[count] = i
            count += 1
    return changed[:count]


@compiled
def control_velocities(
    state: np.ndarray,
    body_rows: np.ndarray,
    control_rows: np.ndarray,
    motor: np.ndarray,
    out: np.ndarray,
) -> None:
    """Write into ``out`` (B, 3) the (velocity x, velocity y, angular velocity) of every
    body of the space, from its (angle, vx, vy, w) rows ``state``: each robot's control
    body moves at its wheel speeds along its body's heading, every other body keeps its
    velocity."""
    out[:, :] = state[:, 1:]
    for i in range(body_rows.shape[0]):
        a = state[body_rows[i], 0]
        v = motor[i, 0]
        row = control_rows[i]
        out[row, 0] = v * math.cos(a)
        out[row, 1] = v * math.sin(a)
        out[row, 2] = motor[i, 1]


@compiled
def take_poses(state: np.ndarray, body_rows: np.ndarray, yaw: np.ndarray, pos: np.ndarray) -> None:
    """Each robot's (angle, x, y) from its body's row of the space's pose rows ``state``,
    into ``yaw`` (N,) and ``pos`` (N, 2)."""
    for i in range(body_rows.shape[0]):
        row = body_rows[i]
        yaw[i] = state[row, 0]
        pos[i, 0] = state[row, 1]
        pos[i, 1] = state[row, 2]


@compiled
def motors_and_controls(
    state: np.ndarray,
    body_rows: np.ndarray,
    control_rows: np.ndarray,
    out: np.ndarray,
    motor: np.ndarray,
    target: np.ndarray,
    last_command: np.ndarray,
    now: float,
    stale_after: float,
    limit_v: float,
    limit_w: float,
    holding: np.ndarray,
) -> np.ndarray:
    """:func:`motors`, then :func:`control_velocities` for the new wheel speeds, in one
    call: the first substep of a step. Returns :func:`motors`' indices."""
    changed = motors(motor, target, last_command, now, stale_after, limit_v, limit_w, holding)
    control_velocities(state, body_rows, control_rows, motor, out)
    return changed


@partial(compiled, depends_on=(chipmunk,))
def _read(functions: np.ndarray, space: int, table: int, header: np.ndarray, size: int) -> bool:
    """One read pass of chipmunk's batch iterator into ``table``'s array: True if it
    holds ``size`` elements, in the room it had (capacity ``header[1]`` unchanged)."""
    capacity = header[1]
    header[0] = 0
    chipmunk.each_body(
        functions[chipmunk.EACH_BODY], space, functions[chipmunk.GET_ITERATOR], table
    )
    return header[0] == size and header[1] == capacity


@partial(compiled, depends_on=(chipmunk,))
def step_bodies(
    functions: np.ndarray,
    space: int,
    tables: np.ndarray,
    rows: tuple[np.ndarray, np.ndarray, np.ndarray],
    headers: tuple[np.ndarray, np.ndarray, np.ndarray],
    robot_rows: tuple[np.ndarray, np.ndarray],
    joints: np.ndarray,
    traction: np.ndarray,
    half_width: float,
    wheels: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    now: float,
    stale_after: float,
    limit_v: float,
    limit_w: float,
    substeps: int,
    substep: float,
    yaw: np.ndarray,
    pos: np.ndarray,
) -> bool:
    """The physics of one step in one call, through chipmunk's own functions
    (:mod:`simulator.chipmunk`), as :meth:`simulator.engine.Engine._step_bodies` does it
    through pymunk: :func:`motors_and_controls` on the bodies' (angle, velocities) rows,
    the traction of the robots whose hold changed (``joints`` (N, 2) their pivot and
    gear, ``traction`` the (sliding, static) force), then ``substeps`` steps of
    ``substep`` s, the control velocities set before each; then the poses into ``yaw``
    and ``pos``.

    ``tables``, ``rows`` and ``headers`` are :class:`simulator.chipmunk.NativeSpace`'s,
    for the passes (angle, vx, vy, w), (angle, x, y) and the (vx, vy, w) to set;
    ``robot_rows`` the bodies' and the control bodies' rows; ``wheels`` (motor, target,
    last_command, holding). False, and the step unfinished, if a read pass did not give
    one row per body.
    """
    state, poses, velocities = rows
    body_rows, control_rows = robot_rows
    motor, target, last_command, holding = wheels
    each, set_max_force = functions[chipmunk.EACH_BODY], functions[chipmunk.SET_MAX_FORCE]
    if not _read(functions, space, tables[0], headers[0], state.size):
        return False
    changed = motors(motor, target, last_command, now, stale_after, limit_v, limit_w, holding)
    for i in changed:
        force = traction[1] if holding[i] else traction[0]
        chipmunk.with_double(set_max_force, joints[i, 0], force)
        chipmunk.with_double(set_max_force, joints[i, 1], force * half_width)
    for k in range(substeps):
        if k > 0 and not _read(functions, space, tables[0], headers[0], state.size):
            return False
        control_velocities(state, body_rows, control_rows, motor, velocities)
        headers[2][0] = 0
        chipmunk.each_body(each, space, functions[chipmunk.SET_ITERATOR], tables[2])
        chipmunk.with_double(functions[chipmunk.SPACE_STEP], space, substep)
    if not _read(functions, space, tables[1], headers[1], poses.size):
        return False
    take_poses(poses, body_rows, yaw, pos)
    return True


@compiled
def within(pos: np.ndarray, centre: np.ndarray, radius2: float) -> np.ndarray:
    """(N,) bool: each position within the circle, as ``((pos - centre) ** 2).sum(-1) <=
    radius2`` says."""
    n = pos.shape[0]
    inside = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        dx, dy = pos[i, 0] - centre[0], pos[i, 1] - centre[1]
        inside[i] = dx * dx + dy * dy <= radius2
    return inside


@compiled
def in_view(rng: np.ndarray, bearing: np.ndarray, reach: float, half_fov: float) -> np.ndarray:
    """Whether a fiducial finder sees what is at each range and bearing (any shape):
    ``(rng <= reach) & (bearing >= -half_fov) & (bearing <= half_fov)``."""
    flat_r, flat_b = rng.ravel(), bearing.ravel()
    seen = np.zeros(flat_r.shape[0], dtype=np.bool_)
    for k in range(flat_r.shape[0]):
        seen[k] = flat_r[k] <= reach and -half_fov <= flat_b[k] <= half_fov
    return seen.reshape(rng.shape)


# The columns of the counts of every robot's life that :func:`resources` keeps (the
# engine's ``life_counts``; the frames' pass reads the first three): the steps of its
# life, the steps it worked in it, its deaths, the steps it worked in all its lives.
LIFE_STEPS, WORK_STEPS, DEATHS, TOTAL_WORK_STEPS = 0, 1, 2, 3
LIFE_COLUMNS = 4


@compiled
def resources(
    pos: np.ndarray,
    actuator: np.ndarray,
    levels: np.ndarray,
    consumption: np.ndarray,
    station_xy: np.ndarray,
    station_r2: np.ndarray,
    gain: np.ndarray,
    task_xy: np.ndarray,
    task_r2: float,
    dt: float,
    refilling: np.ndarray,
    in_task: np.ndarray,
    working: np.ndarray,
    died: np.ndarray,
    dead: np.ndarray,
    lives: np.ndarray,
) -> int:
    """One step of :class:`simulator.resources.ResourceModel`: ``levels`` (N, R) in place,
    and into the given arrays refilling (N, R), in_task (N,), working (N,), died (N,), and
    the indices of those who died (``dead`` (N,), whose first entries they fill: their
    count is returned). The arrays come in, rather than out, because numba rebuilds the
    Python type of each array a kernel returns, a few hundred nanoseconds each.

    ``lives``: the engine's counts of each robot's life (LIFE_STEPS ...), (N,
    LIFE_COLUMNS), counted for the step: a step of life, and one of work if it worked; or (0, 4),
    counting nothing.

    A robot whose centre is within a station's radius gains that station's ``gain`` row
    per second; every robot consumes ``consumption`` per second; levels stay in [0, 1]; a
    level at 0 is a death. ``refilling`` is a gain on a level that was below 1.
    """
    n, r = levels.shape
    gained = np.zeros(r)
    count = 0
    for i in range(n):
        x, y = pos[i, 0], pos[i, 1]
        gained[:] = 0.0
        for s in range(station_xy.shape[0]):
            dx, dy = x - station_xy[s, 0], y - station_xy[s, 1]
            if dx * dx + dy * dy <= station_r2[s]:
                for k in range(r):
                    gained[k] += gain[s, k]
        gone = False
        for k in range(r):
            before = levels[i, k]
            refilling[i, k] = gained[k] > 0 and before < 1.0
            level = before + (gained[k] - consumption[i, k]) * dt
            level = min(max(level, 0.0), 1.0)
            levels[i, k] = level
            gone = gone or level <= 0.0
        died[i] = gone
        if gone:
            dead[count] = i
            count += 1
        dx, dy = x - task_xy[0], y - task_xy[1]
        in_task[i] = dx * dx + dy * dy <= task_r2
        working[i] = in_task[i] and actuator[i]
        if lives.shape[0] > 0:
            lives[i, LIFE_STEPS] += 1
            if working[i]:
                lives[i, WORK_STEPS] += 1
                lives[i, TOTAL_WORK_STEPS] += 1
    return count


_warm = False


def warm_up() -> None:
    """Compile the kernels (or load them from numba's cache) now, once per process."""
    global _warm
    if _warm:
        return
    motor = np.zeros((1, 2))
    motors(motor, np.ones((1, 2)), np.zeros(1), 0.0, 2.0, 0.1, 0.2, np.zeros(1, dtype=np.bool_))
    rows = np.zeros(1, dtype=np.intp)
    control_velocities(np.zeros((2, 4)), rows, rows + 1, motor, np.zeros((2, 3)))
    take_poses(np.zeros((2, 3)), rows, np.zeros(1), np.zeros((1, 2)))
    motors_and_controls(
        np.zeros((2, 4)),
        rows,
        rows + 1,
        np.zeros((2, 3)),
        motor,
        np.ones((1, 2)),
        np.zeros(1),
        0.0,
        2.0,
        0.1,
        0.2,
        np.zeros(1, dtype=np.bool_),
    )
    _warm_step_bodies()
    within(np.zeros((1, 2)), np.zeros(2), 1.0)
    in_view(np.zeros((1, 2)), np.zeros((1, 2)), 1.0, 1.0)  # markers (N, M)
    resources(
        np.zeros((1, 2)),
        np.zeros(1, dtype=np.bool_),
        np.full((1, 2), 0.5),
        np.full((1, 2), 0.01),
        np.zeros((1, 2)),
        np.ones(1),
        np.ones((1, 2)),
        np.zeros(2),
        1.0,
        0.1,
        np.zeros((1, 2), dtype=np.bool_),
        *(np.zeros(1, dtype=np.bool_) for _ in range(3)),
        np.zeros(1, dtype=np.int64),
        np.zeros((1, LIFE_COLUMNS), dtype=np.int64),
    )
    _warm = True


def _warm_step_bodies() -> None:
    """:func:`step_bodies` on an empty space, with the argument types the engine gives."""
    import pymunk
    import pymunk.batch

    fields = pymunk.batch.BodyFields
    native = chipmunk.native_space(
        pymunk.Space(),
        0,
        [(fields.ANGLE | fields.VELOCITY | fields.ANGULAR_VELOCITY, 4), (fields.ANGLE, 3)],
        (fields.VELOCITY | fields.ANGULAR_VELOCITY, np.zeros((0, 3))),
    )
    if native is None:
        return  # the engine steps through pymunk's API
    none = np.zeros(0, dtype=np.intp)
    step_bodies(
        native.functions,
        native.space,
        native.tables,
        native.rows,
        native.headers,
        (none, none),
        np.zeros((0, 2), dtype=np.int64),
        np.ones(2),
        0.5,
        (np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros(0, dtype=np.bool_)),
        0.0,
        2.0,
        0.1,
        0.2,
        2,
        0.05,
        np.zeros(0),
        np.zeros((0, 2)),
    )

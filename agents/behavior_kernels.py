"""The potential-field behaviours, compiled: :func:`behave` reads a frame's view as it
is (the layout of :mod:`agents.frame_kernels`) and gives the running action's (v, w) and
task actuator with no Python per sonar or detection.

The arithmetic is :func:`agents.behaviors.steer`'s, term for term and in the same order,
with the C library's cos, sin, atan2 and sqrt; ``_least`` and ``_most`` are Python's
``min`` and ``max`` of two floats (the first unless the second is strictly beyond it), so
that a seeded run gives the same numbers as it did when the behaviours were Python.
"""

from __future__ import annotations

import math
from functools import partial

import numpy as np

from agents import frame_kernels as fk
from swarm import frame_layout
from swarm.jit import compiled

# Kernels that read the frame's layout: its constants are compiled in, so their cache
# goes when swarm/frame_layout.py changes (numba sees only this file).
_layout_kernel = partial(compiled, depends_on=(frame_layout,))

# The gains (fields of swarm.config.BehaviorConfig) in the order of the kernels' array.
GAINS = (
    "attract_gain",
    "repel_gain",
    "repel_distance",
    "robot_repel_distance",
    "turn_gain",
    "max_v",
    "max_w",
    "brake_accel",
    "settle_range",
    "station_stop_range",
    "backup_speed",
    "front_clearance",
)
(
    ATTRACT_GAIN,
    REPEL_GAIN,
    REPEL_DISTANCE,
    ROBOT_REPEL_DISTANCE,
    TURN_GAIN,
    MAX_V,
    MAX_W,
    BRAKE_ACCEL,
    SETTLE_RANGE,
    STATION_STOP_RANGE,
    BACKUP_SPEED,
    FRONT_CLEARANCE,
) = range(len(GAINS))

WORK = 2  # the actions' codes: refuel_R 0 and refuel_B 1 seek the station of their code


@compiled
def _least(a: float, b: float) -> float:
    return b if b < a else a


@compiled
def _most(a: float, b: float) -> float:
    return b if b > a else a


@compiled
def nearest(detections: np.ndarray, kind: float) -> int:
    """The row of the nearest detection of ``kind`` (the first of equals), or -1."""
    best = -1
    for i in range(detections.shape[0]):
        if detections[i, 0] == kind and (best < 0 or detections[i, 1] < detections[best, 1]):
            best = i
    return best


@_layout_kernel
def steer(
    goal: int,
    detections: np.ndarray,
    ranges: np.ndarray,
    sonar_cos: np.ndarray,
    sonar_sin: np.ndarray,
    gains: np.ndarray,
    stop_range: float,
) -> tuple[float, float]:
    """(v, w) towards detection row ``goal`` (-1: none), as agents.behaviors.steer."""
    max_v, max_w = gains[MAX_V], gains[MAX_W]
    fx = 0.0
    fy = 0.0
    goal_range = math.inf
    if goal >= 0:
        goal_range = detections[goal, 1]
        bearing = detections[goal, 2]
        fx += gains[ATTRACT_GAIN] * math.cos(bearing)
        fy += gains[ATTRACT_GAIN] * math.sin(bearing)
    fade = _least(1.0, _most(0.0, (goal_range - 0.5) / 1.0))
    d0 = gains[REPEL_DISTANCE]
    sonars = min(len(ranges), len(sonar_cos))
    for k in range(sonars):
        r = ranges[k]
        if r < d0:
            push = gains[REPEL_GAIN] * (1.0 / _most(r, 0.05) - 1.0 / d0) * fade
            fx -= push * sonar_cos[k]
            fy -= push * sonar_sin[k]
    d1 = gains[ROBOT_REPEL_DISTANCE]
    for i in range(detections.shape[0]):
        r = detections[i, 1]
        if detections[i, 0] == fk.ROBOT and r < d1:
            push = gains[REPEL_GAIN] * (1.0 / _most(r, 0.1) - 1.0 / d1)
            fx -= push * math.cos(detections[i, 2])
            fy -= push * math.sin(detections[i, 2])
    if fx == 0.0 and fy == 0.0:
        return 0.0, 0.0
    heading = math.atan2(fy, fx)
    w = _most(-max_w, _least(max_w, gains[TURN_GAIN] * heading))
    if abs(heading) > math.pi / 2:
        blocked = False
        for k in range(sonars):
            if sonar_cos[k] > 0.5 and ranges[k] < gains[FRONT_CLEARANCE]:
                blocked = True
                break
        return (-gains[BACKUP_SPEED] if blocked else 0.0), w
    v = max_v * math.cos(heading)
    if goal >= 0:
        v = _least(v, math.sqrt(2.0 * gains[BRAKE_ACCEL] * _most(0.0, goal_range - stop_range)))
    return v, w


@_layout_kernel
def behave(
    frame: np.ndarray, action: int, sonar_cos: np.ndarray, sonar_sin: np.ndarray, gains: np.ndarray
) -> tuple[float, float, bool]:
    """The running action's (v, w, task actuator) for a frame's view (``frame.data``):
    a refuel goes to the nearest station of its resource and stands on it while it fills
    up; work goes to the task marker and stands once in the area and close enough."""
    sonars = int(frame[fk.SONARS])
    start = fk.HEAD + sonars
    end = start + fk.DETECTION_WIDTH * int(frame[fk.DETECTIONS])
    ranges = frame[fk.HEAD : start]
    detections = frame[start:end].reshape((-1, fk.DETECTION_WIDTH))
    if action != WORK:
        if frame[fk.REFILLING + action] != 0.0:
            return 0.0, 0.0, False  # on the station: stand and fill up
        goal = nearest(detections, float(action))
        stop = gains[STATION_STOP_RANGE]
        v, w = steer(goal, detections, ranges, sonar_cos, sonar_sin, gains, stop)
        return v, w, False
    goal = nearest(detections, float(fk.TASK))
    settle = gains[SETTLE_RANGE]
    if frame[fk.IN_AREA] != 0.0 and (goal < 0 or detections[goal, 1] <= settle):
        return 0.0, 0.0, True
    v, w = steer(goal, detections, ranges, sonar_cos, sonar_sin, gains, settle)
    return v, w, True

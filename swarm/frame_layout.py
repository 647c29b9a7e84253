"""A sense frame as one float64 array: the layout that an agent's compiled behaviours read.

:mod:`agents.frame_kernels` reads a frame's bytes into this layout; in process, the
simulator's encoder writes it as well, beside the bytes, and the sample carries it
(:mod:`swarm.carried`), so an agent takes its frame without reading the bytes.
:func:`frame_array` is the layout of a decoded frame, the reference both are held to.
"""

from __future__ import annotations

import numpy as np

from swarm.config import RESOURCE_TYPES
from swarm.messages import SenseFrame

# The scalars, then the sonar ranges, then the detections, each as (kind code, range,
# bearing). Booleans are 0.0 or 1.0; the two resources go in RESOURCE_TYPES order.
TICK, TIME, X, Y, YAW, V, W = 0, 1, 2, 3, 4, 5, 6
LEVELS, REFILLING, IN_AREA, WORKING, POINTS, LIFETIME, DEATHS = 7, 9, 11, 12, 13, 14, 15
SONARS, DETECTIONS = 16, 17  # the counts
HEAD = 18  # where the sonar ranges start
DETECTION_WIDTH = 3

# Detection kinds as codes: a marker of any other kind is OTHER, which no behaviour seeks.
STATION_R, STATION_B, TASK, ROBOT, OTHER = 0, 1, 2, 3, 4
KIND_NAMES = ("station_R", "station_B", "task", "robot")

EXACT = 1 << 53  # integers beyond this do not survive float64

if len(RESOURCE_TYPES) != 2:  # the layout has two levels and two flags
    raise ImportError("swarm.frame_layout lays out frames of exactly two resource types")


def kind_code(kind: str) -> float:
    """A detection kind's code in the layout."""
    return float(KIND_NAMES.index(kind)) if kind in KIND_NAMES else float(OTHER)


def frame_width(sonars: int, detections: int) -> int:
    """The length of the layout of a frame with this many ranges and detections."""
    return HEAD + sonars + DETECTION_WIDTH * detections


def frame_array(frame: SenseFrame) -> np.ndarray:
    """The layout of a decoded frame (a tick or a death count beyond 2**53 as 0.0: the
    reader of such a frame keeps the integers apart)."""
    ranges = frame.sonar.ranges
    detections = frame.fiducials.detections
    data = np.empty(frame_width(len(ranges), len(detections)))
    odom, power, task = frame.odom, frame.power, frame.task
    data[:HEAD] = (
        float(frame.tick) if abs(frame.tick) < EXACT else 0.0,
        frame.time,
        odom.x,
        odom.y,
        odom.yaw,
        odom.v,
        odom.w,
        *power.levels,
        *power.refilling,
        task.in_area,
        task.working,
        task.points,
        frame.lifetime,
        float(frame.deaths) if abs(frame.deaths) < EXACT else 0.0,
        len(ranges),
        len(detections),
    )
    data[HEAD : HEAD + len(ranges)] = ranges
    rows = data[HEAD + len(ranges) :].reshape(-1, DETECTION_WIDTH)
    for row, d in zip(rows, detections):
        row[:] = (kind_code(d.kind), d.range, d.bearing)
    return data

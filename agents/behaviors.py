"""Potential-field behaviours: go to a marker, avoiding walls and robots seen by sonar.

Everything is in the robot frame (x forward, y left), from the robot's own sensors: the
goal as a fiducial (range, bearing), obstacles as sonar echoes at the sonars' poses, and
other robots as fiducial detections. Pure functions, no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from agents import behavior_kernels as kernels
from swarm.config import BehaviorConfig
from swarm.frame_layout import DETECTION_WIDTH, kind_code
from swarm.messages import Fiducial, SonarGeometry


@dataclass(frozen=True)
class Sonars:
    """Where each sonar looks from, in the body frame, taken from the geometry query."""

    x: tuple[float, ...]
    y: tuple[float, ...]
    cos: tuple[float, ...]
    sin: tuple[float, ...]
    max_range: float

    @classmethod
    def from_geometry(cls, geometry: SonarGeometry) -> Sonars:
        return cls(
            tuple(p.x for p in geometry.poses),
            tuple(p.y for p in geometry.poses),
            tuple(math.cos(p.yaw) for p in geometry.poses),
            tuple(math.sin(p.yaw) for p in geometry.poses),
            geometry.max_range,
        )


def nearest(detections: Sequence[Fiducial], kind: str) -> Fiducial | None:
    best = None
    for d in detections:
        if d.kind == kind and (best is None or d.range < best.range):
            best = d
    return best


def steer_gains(cfg: BehaviorConfig) -> np.ndarray:
    """The gains in the order of :mod:`agents.behavior_kernels`."""
    return np.array([getattr(cfg, name) for name in kernels.GAINS], dtype=np.float64)


def steer(
    goal: Fiducial | None,
    ranges: Sequence[float],
    sonars: Sonars,
    detections: Sequence[Fiducial],
    cfg: BehaviorConfig,
    stop_range: float = 0.0,
) -> tuple[float, float]:
    """(v, w) down the potential field: attraction to ``goal``, repulsion from echoes and
    robots. Repulsion fades near the goal, since the goal markers stand on walls.

    The speed is planned to stop ``stop_range`` from the goal with ``cfg.brake_accel``.
    A Pioneer needs about 0.27 m of room to turn on the spot: when the way lies behind it
    and something is close in front, it backs up while it turns.

    The agents call the compiled :func:`agents.behavior_kernels.behave` with a frame's
    view; this is the same kernel for decoded messages.
    """
    rows = [(-1.0, goal.range, goal.bearing)] if goal is not None else []  # -1: seeks it
    rows += [(kind_code(d.kind), d.range, d.bearing) for d in detections]
    table = np.array(rows, dtype=np.float64).reshape(-1, DETECTION_WIDTH)
    v, w = kernels.steer(
        0 if goal is not None else -1,
        table,
        np.array(ranges, dtype=np.float64),
        np.array(sonars.cos),
        np.array(sonars.sin),
        steer_gains(cfg),
        stop_range,
    )
    return v, w

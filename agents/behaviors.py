"""Potential-field behaviours: go to a marker, avoiding walls and robots seen by sonar.

Everything is in the robot frame (x forward, y left), from the robot's own sensors: the
goal as a fiducial (range, bearing), obstacles as sonar echoes at the sonars' poses, and
other robots as fiducial detections. Pure functions, no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from swarm.config import BehaviorConfig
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
    """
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

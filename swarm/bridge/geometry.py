"""Where a real Pioneer 2DX's sonars sit, its odom frame in the arena, and sonar echoes
turned into the ranges of :class:`~swarm.messages.SonarScan`."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

from swarm.config import RobotModel
from swarm.messages import SonarGeometry, SonarPose
from swarm.pioneer import sonar_poses

# ARIA's p2dx parameter file: sonar number, x and y on the body (mm), heading (deg). The
# front ring counts from the left (90 deg) to the right, the rear ring from the left back.
ARIA_P2DX_SONARS: tuple[tuple[float, float, float], ...] = (
    (69, 136, 90),
    (114, 119, 50),
    (148, 78, 30),
    (166, 27, 10),
    (166, -27, -10),
    (148, -78, -30),
    (114, -119, -50),
    (69, -136, -90),
    (-157, 136, 90),
    (-203, 119, 130),
    (-237, 78, 150),
    (-255, 27, 170),
    (-255, -27, -170),
    (-237, -78, -150),
    (-203, -119, -130),
    (-157, -136, -90),
)


SONAR_TOLERANCE = math.radians(2.0)  # an echo this far off a sonar's axis is not its own


class Pose2D(NamedTuple):
    x: float
    y: float
    yaw: float


def wrap(angle: float) -> float:
    """An angle in [-pi, pi)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


def aria_poses() -> list[Pose2D]:
    """ARIA's sonar table in metres and radians, in the robot's sonar numbering."""
    return [Pose2D(x / 1000, y / 1000, math.radians(a)) for x, y, a in ARIA_P2DX_SONARS]


def real_sonar_poses(model: RobotModel) -> list[Pose2D]:
    """The configured sonars (order and headings of ``model``), each placed where a real
    Pioneer 2DX has the sonar of that heading (ARIA's table); a heading ARIA lacks keeps
    the simulator's pose."""
    aria = aria_poses()
    out = []
    for x, y, yaw in sonar_poses(model):
        same = [
            p for p in aria if abs(wrap(p.yaw - yaw)) < math.radians(0.5) and (p.x >= 0) == (x >= 0)
        ]
        out.append(same[0] if same else Pose2D(x, y, yaw))
    return out


def sonar_geometry(model: RobotModel) -> SonarGeometry:
    """What the bridge answers to the agent's geometry query."""
    poses = tuple(SonarPose(p.x, p.y, p.yaw) for p in real_sonar_poses(model))
    return SonarGeometry(
        poses, model.sonar_min, model.sonar_max, math.radians(model.sonar_cone_deg)
    )


def odom_to_world(origin: Pose2D, x: float, y: float, yaw: float) -> Pose2D:
    """A pose of the driver's odom frame in the arena's world frame; ``origin`` is the
    world pose of the odom frame (where the robot stood when its driver started)."""
    c, s = math.cos(origin.yaw), math.sin(origin.yaw)
    return Pose2D(origin.x + c * x - s * y, origin.y + s * x + c * y, wrap(origin.yaw + yaw))


def points_from_ranges(ranges: Sequence[float]) -> list[tuple[float, float]]:
    """p2os' ranges (robot sonar order) as the echo points RosAria would report."""
    return [
        (p.x + r * math.cos(p.yaw), p.y + r * math.sin(p.yaw)) for p, r in zip(aria_poses(), ranges)
    ]


def ranges_from_points(
    points: Sequence[tuple[float, float]],
    poses: Sequence[Pose2D],
    min_range: float,
    max_range: float,
    tolerance: float,
) -> tuple[tuple[float, ...], int]:
    """Each configured sonar's range from echo points in the robot frame.

    A point belongs to the sonar on whose axis it lies (heading from the sonar to the
    point within ``tolerance`` rad of the sonar's); its range is its distance from that
    sonar, clipped to [min_range, max_range]. A sonar with no point reads max_range (no
    echo). Points that belong to no configured sonar (a rear ring the agent does not
    use) are left out; their count is returned with the ranges.
    """
    ranges = [max_range] * len(poses)
    unused = 0
    for px, py in points:
        best, best_err, best_d = -1, tolerance, 0.0
        for k, pose in enumerate(poses):
            dx, dy = px - pose.x, py - pose.y
            d = math.hypot(dx, dy)
            err = 0.0 if d < 1e-6 else abs(wrap(math.atan2(dy, dx) - pose.yaw))
            if err <= best_err:
                best, best_err, best_d = k, err, d
        if best < 0:
            unused += 1
            continue
        ranges[best] = min(ranges[best], min(max(best_d, min_range), max_range))
    return tuple(ranges), unused

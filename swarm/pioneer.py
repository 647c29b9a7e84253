"""The Pioneer 2DX body as both sides know it: where its sonars sit.

Shared because the simulator ray-casts from these poses and the ROS export publishes them
as static transforms; a real robot's bridge answers the geometry query with its own.
"""

from __future__ import annotations

import math

from swarm.config import RobotModel


def sonar_poses(model: RobotModel) -> list[tuple[float, float, float]]:
    """Each sonar's pose (x, y, yaw) on the body: on the edge of the body box, facing out.

    The front ring (and the optional rear ring) sit where the ray from the body centre at
    the sonar's angle meets the box, which is close to Stage's pioneer2dx layout.
    """
    angles = list(model.sonar_angles_deg)
    if model.sonar_rear:
        angles += [180.0 - a for a in reversed(model.sonar_angles_deg)]
    half_l, half_w = model.length / 2, model.width / 2
    poses = []
    for deg in angles:
        a = math.radians(deg)
        c, s = math.cos(a), math.sin(a)
        scale = min(
            half_l / abs(c) if abs(c) > 1e-9 else math.inf,
            half_w / abs(s) if abs(s) > 1e-9 else math.inf,
        )
        poses.append((c * scale, s * scale, math.atan2(s, c)))
    return poses

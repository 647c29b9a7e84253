"""The Pioneer 2DX motor controller: speed limits, acceleration limits and the watchdog."""

from __future__ import annotations

import math

import numpy as np

from swarm.config import RobotModel


def clip_command(model: RobotModel, v: float, w: float) -> tuple[float, float]:
    """A velocity command limited to the robot's 0.5 m/s and 90 deg/s."""
    return (
        min(max(v, -model.max_v), model.max_v),
        min(max(w, -model.max_w), model.max_w),
    )


def motor_step(
    model: RobotModel,
    current: np.ndarray,
    target: np.ndarray,
    last_command: np.ndarray,
    now: float,
    dt: float,
) -> np.ndarray:
    """The wheel speeds (v, w) of every robot after one step.

    ``current`` and ``target`` are (N, 2) arrays of (v, w); ``last_command`` the simulated
    time of each robot's last command. A robot whose last command is older than the
    watchdog period is braked to a stop, as the Pioneer's firmware does.
    """
    stale = (now - last_command) > model.watchdog_s + 1e-9
    goal = np.where(stale[:, None], 0.0, target)
    limits = np.array([model.accel_v * dt, model.accel_w * dt])
    return current + np.clip(goal - current, -limits, limits)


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

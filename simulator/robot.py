"""The Pioneer 2DX motor controller: speed limits, acceleration limits and the watchdog."""

from __future__ import annotations

import numpy as np

from simulator import step_kernels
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
    motor = np.array(current, dtype=float)
    step_kernels.motors(
        motor,
        np.ascontiguousarray(target, dtype=float),
        np.ascontiguousarray(last_command, dtype=float),
        now,
        model.watchdog_s + 1e-9,
        model.accel_v * dt,
        model.accel_w * dt,
        np.zeros(len(motor), dtype=bool),
    )
    return motor

"""The driver's latest readings, validated: every bad sample is a counted, logged drop.

No I/O: the bridge hands each payload from the driver's keys to :class:`DriverInputs`
with the time it arrived (monotonic s), and asks it for the readings when a tick is due.
"""

from __future__ import annotations

import logging
import math

from swarm.bridge import cdr
from swarm.bridge.geometry import (
    SONAR_TOLERANCE,
    Pose2D,
    odom_to_world,
    points_from_ranges,
    ranges_from_points,
)
from swarm.bridge.topics import RosKeys
from swarm.config import RobotModel
from swarm.drops import DropCounter
from swarm.messages import Odometry, SonarScan

BATTERY_LOW = 0.2  # state of charge under which the bridge warns, once


class DriverInputs:
    """Latest odometry (in the world frame), sonar ranges and battery of one driver."""

    def __init__(
        self,
        keys: RosKeys,
        model: RobotModel,
        poses: list[Pose2D],
        origin: Pose2D,
        drops: DropCounter,
        log: logging.Logger,
    ) -> None:
        self.keys = keys
        self.model = model
        self.poses = poses
        self.origin = origin
        self.drops = drops
        self.log = log
        self.pose: Pose2D | None = None
        self.velocity = (0.0, 0.0)
        self.pose_at = -math.inf
        self.ranges: tuple[float, ...] | None = None
        self.sonar_at = -math.inf
        self.battery: float | None = None  # state of charge in [0, 1] (RosAria), or volts (p2os)
        self._warned_low = False

    def on_sample(self, key: str, raw: bytes, now: float) -> bool:
        """Take one payload from a driver key; False (and a counted drop) if it is bad."""
        k = self.keys
        try:
            if key == k.pose:
                self._pose(raw, now)
            elif key == k.sonar:
                self._sonar(raw, now)
            elif key == k.battery:
                self._battery(raw)
            else:
                self.drops.drop("unknown key", key, "not a driver key the bridge reads")
                return False
        except cdr.CdrError as exc:
            self.drops.drop("invalid", key, str(exc))
            return False
        return True

    def _pose(self, raw: bytes, now: float) -> None:
        odom = cdr.decode_odometry(raw)
        self.pose = odom_to_world(self.origin, odom.x, odom.y, odom.yaw)
        self.velocity = (odom.v, odom.w)
        self.pose_at = now

    def _sonar(self, raw: bytes, now: float) -> None:
        if self.keys.driver.sonar[1] == cdr.P2OS_SONAR:
            points = points_from_ranges(cdr.decode_sonar_array(raw))
        else:
            points = cdr.decode_point_cloud(raw)
        m = self.model
        self.ranges, _ = ranges_from_points(
            points, self.poses, m.sonar_min, m.sonar_max, SONAR_TOLERANCE
        )
        self.sonar_at = now

    def _battery(self, raw: bytes) -> None:
        if self.keys.driver.battery[1] == cdr.P2OS_BATTERY:
            self.battery = cdr.decode_p2os_battery(raw)
            return
        charge = cdr.decode_float32(raw)
        if not 0.0 <= charge <= 1.0:
            raise cdr.CdrError(f"state of charge {charge!r} outside [0, 1]")
        self.battery = charge
        if charge < BATTERY_LOW and not self._warned_low:
            self.log.warning("battery of the robot at %.0f %%: charge it soon", 100 * charge)
        self._warned_low = charge < BATTERY_LOW

    def fresh(self, now: float, stale_s: float) -> bool:
        """Both odometry and sonar arrived within ``stale_s``."""
        return now - self.pose_at <= stale_s and now - self.sonar_at <= stale_s

    def odometry(self, time: float) -> Odometry:
        assert self.pose is not None
        return Odometry(time, self.pose.x, self.pose.y, self.pose.yaw, *self.velocity)

    def sonar(self, time: float) -> SonarScan:
        assert self.ranges is not None
        return SonarScan(time, self.ranges)

"""What a real Pioneer cannot sense, emulated from the world configuration and its pose.

A real robot has no resource levels R and B, no filling stations and no task area: the
method's world is a convention laid over the lab floor. :class:`Emulator` keeps one
robot's share of it, by the same rules as the simulator (``docs/method.md``): each level
drains at the robot's own rate, refills inside a station's disc, the robot earns task
points inside the task area with its actuator on, and dies when a level reaches 0. It
also plays the fiducial finder, from the markers' configured positions and the other
robots' published poses. No I/O: the bridge feeds it poses and commands.
"""

from __future__ import annotations

import math
import random
from collections.abc import Iterable
from dataclasses import dataclass

from swarm.config import RESOURCE_TYPES, WorldConfig
from swarm.messages import (
    Fiducial,
    Fiducials,
    Odometry,
    Power,
    RobotEvent,
    RobotStatus,
    SenseFrame,
    SonarScan,
    TaskState,
)


@dataclass(frozen=True)
class Marker:
    """A marker of the world, numbered as the simulator numbers them."""

    kind: str
    id: int
    x: float
    y: float


def markers(world: WorldConfig) -> tuple[Marker, ...]:
    """The stations (ids 1..S, in configuration order) and the task area (id S + 1)."""
    found = [Marker(f"station_{s.resource}", i + 1, s.x, s.y) for i, s in enumerate(world.stations)]
    found.append(Marker("task", len(found) + 1, world.task_area.x, world.task_area.y))
    return tuple(found)


def draw_consumption(world: WorldConfig, robot: str, seed: int) -> tuple[float, ...]:
    """The robot's consumption rates (level per second, one per resource), drawn from the
    configured range by seed and robot name: the same robot drains alike run after run."""
    rng = random.Random(f"{seed}/{robot}")
    rc = world.resources
    return tuple(rng.uniform(rc.consumption_min, rc.consumption_max) for _ in RESOURCE_TYPES)


def _bearing(dx: float, dy: float, yaw: float) -> float:
    """Bearing in (-pi, pi] in the robot frame, as the simulator's fiducial finder."""
    b = math.atan2(dy, dx) - yaw
    return math.pi - (math.pi - b) % (2 * math.pi)


class Emulator:
    """One robot's levels, task points and lives; stepped once per tick."""

    def __init__(
        self, world: WorldConfig, robot: str, seed: int, consumption: tuple[float, ...] | None
    ) -> None:
        self.world = world
        self.robot = robot
        self.consumption = consumption or draw_consumption(world, robot, seed)
        if len(self.consumption) != len(RESOURCE_TYPES):
            raise ValueError(f"one consumption rate per resource {RESOURCE_TYPES}")
        self.markers = markers(world)
        self.levels = [world.resources.initial_level] * len(RESOURCE_TYPES)
        self.refilling = [False] * len(RESOURCE_TYPES)
        self.actuator = False
        self.life_steps = 0
        self.work_steps = 0
        self.total_work_steps = 0
        self.deaths = 0
        self._pps = world.task_area.points_per_s * world.dt

    @property
    def lifetime(self) -> float:
        return self.life_steps * self.world.dt

    @property
    def points(self) -> float:
        return self.work_steps * self._pps

    def in_task_area(self, x: float, y: float) -> bool:
        ta = self.world.task_area
        return (x - ta.x) ** 2 + (y - ta.y) ** 2 <= ta.radius**2

    def step(self, x: float, y: float, time: float) -> list[RobotEvent]:
        """Advance one step of ``world.dt`` at world position (x, y); return the death
        and restart events. A real robot cannot be carried to a spawn point: it restarts
        where it died, with full levels, zero lifetime and zero points."""
        dt = self.world.dt
        gain = [0.0] * len(RESOURCE_TYPES)
        for s in self.world.stations:
            if (x - s.x) ** 2 + (y - s.y) ** 2 <= s.radius**2:
                gain[RESOURCE_TYPES.index(s.resource)] += s.rate
        self.refilling = [g > 0 and lv < 1.0 for g, lv in zip(gain, self.levels)]
        self.levels = [
            min(max(lv + (g - c) * dt, 0.0), 1.0)
            for lv, g, c in zip(self.levels, gain, self.consumption)
        ]
        self.life_steps += 1
        if self.actuator and self.in_task_area(x, y):
            self.work_steps += 1
            self.total_work_steps += 1
        if min(self.levels) > 0.0:
            return []
        self.deaths += 1
        death = RobotEvent(time, "death", self.deaths, self.lifetime, self.points, x, y)
        self.levels = [self.world.resources.initial_level] * len(RESOURCE_TYPES)
        self.refilling = [False] * len(RESOURCE_TYPES)
        self.actuator = False
        self.life_steps = 0
        self.work_steps = 0
        return [death, RobotEvent(time, "restart", self.deaths, 0.0, 0.0, x, y)]

    def power(self, time: float) -> Power:
        return Power(time, RESOURCE_TYPES, tuple(self.levels), tuple(self.refilling))

    def task_state(self, time: float, x: float, y: float) -> TaskState:
        inside = self.in_task_area(x, y)
        return TaskState(time, inside, inside and self.actuator, self.points)

    def fiducials(
        self, time: float, x: float, y: float, yaw: float, others: Iterable[tuple[float, float]]
    ) -> Fiducials:
        """Markers and other robots within the finder's range and field of view."""
        model = self.world.robot
        half_fov = math.radians(model.fiducial_fov_deg) / 2 + 1e-9
        found = []
        targets = [(m.kind, m.id, m.x, m.y) for m in self.markers]
        targets += [("robot", -1, ox, oy) for ox, oy in others]
        for kind, ident, tx, ty in targets:
            r = math.hypot(tx - x, ty - y)
            b = _bearing(tx - x, ty - y, yaw)
            if r <= model.fiducial_range and -half_fov <= b <= half_fov:
                found.append(Fiducial(kind, ident, r, b))
        return Fiducials(time, tuple(found))

    def sense(
        self,
        tick: int,
        time: float,
        odom: Odometry,
        sonar: SonarScan,
        others: Iterable[tuple[float, float]],
    ) -> SenseFrame:
        """The frame of this tick: the robot's own odometry and sonar, the rest emulated."""
        return SenseFrame(
            tick,
            time,
            odom,
            sonar,
            self.fiducials(time, odom.x, odom.y, odom.yaw, others),
            self.power(time),
            self.task_state(time, odom.x, odom.y),
            self.lifetime,
            self.deaths,
        )

    def status(self, time: float, odom: Odometry, commanded: bool) -> RobotStatus:
        return RobotStatus(
            time,
            True,
            self.lifetime,
            self.points,
            self.deaths,
            self.total_work_steps * self._pps,
            odom.x,
            odom.y,
            odom.yaw,
            tuple(self.levels),
            commanded,
        )

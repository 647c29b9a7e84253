"""Resource consumption, refuelling at stations, task points and death, for all robots."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simulator import step_kernels
from swarm.config import RESOURCE_TYPES, WorldConfig
from swarm.jit import entry_point


@dataclass
class ResourceStep:
    """What one step did: who refilled what, who worked, who died."""

    refilling: np.ndarray  # (N, R) bool
    in_task: np.ndarray  # (N,) bool
    working: np.ndarray  # (N,) bool
    died: np.ndarray  # (N,) bool
    dead: np.ndarray  # (D,) the indices of those who died


_NO_LIVES = np.zeros((0, step_kernels.LIFE_COLUMNS), dtype=np.int64)  # nothing to count


class ResourceModel:
    """Levels of every robot, (N, R) in [0, 1], and the rules that change them."""

    def __init__(self, cfg: WorldConfig, consumption: np.ndarray) -> None:
        self.cfg = cfg
        self.consumption = np.ascontiguousarray(consumption, dtype=float)  # (N, R) per s
        n = len(consumption)
        self.levels = np.full((n, len(RESOURCE_TYPES)), cfg.resources.initial_level)
        self._dead_rows = np.empty(n, dtype=np.int64)  # the dead of the step written over
        st = cfg.stations
        self._station_xy = np.array([[s.x, s.y] for s in st], dtype=float)
        self._station_r2 = np.array([s.radius**2 for s in st])
        # (S, R): what a robot at station j gains of each resource per second
        self._gain = np.zeros((len(st), len(RESOURCE_TYPES)))
        for j, s in enumerate(st):
            self._gain[j, RESOURCE_TYPES.index(s.resource)] = s.rate
        ta = cfg.task_area
        self._task_xy = np.array([ta.x, ta.y])
        self._task_r2 = float(ta.radius**2)

    def __getstate__(self) -> dict:
        # The kept arguments hold the engine's arrays: they are found again after a restore.
        return {k: v for k, v in self.__dict__.items() if k != "_fast"}

    def at_station(self, pos: np.ndarray) -> np.ndarray:
        """(N, S) bool: robot centre within a station's radius."""
        d = pos[:, None, :] - self._station_xy[None, :, :]
        return (d**2).sum(-1) <= self._station_r2[None, :]

    def task_area(self) -> tuple[np.ndarray, float]:
        """The task area's centre (2,) and squared radius."""
        return self._task_xy, float(self._task_r2)

    def in_task_area(self, pos: np.ndarray) -> np.ndarray:
        """(N,) bool: robot centre within the task area."""
        pos = np.ascontiguousarray(pos, dtype=float).reshape(-1, 2)
        return step_kernels.within(pos, self._task_xy, float(self._task_r2))

    def step(
        self,
        pos: np.ndarray,
        actuator: np.ndarray,
        dt: float,
        into: ResourceStep | None = None,
        lives: np.ndarray | None = None,
    ) -> ResourceStep:
        """Consume, refill, and report deaths (a level reached 0) for one step: a new
        :class:`ResourceStep`, or ``into`` written over (the engine's, every step: its
        arrays are then valid until the next step). ``lives``: the engine's counts of the
        robots' lives, which the step counts in the same pass (step_kernels.resources).

        The engine steps with the same arrays every time: their checks are made once,
        and the pass's arguments kept for the next step with the same ones (``_fast``)."""
        fast = self.__dict__.get("_fast")
        if fast is not None:
            key = fast[0]  # the same objects (identity: arrays do not compare as values)
            same = key[0] is pos and key[1] is actuator and key[2] is into and key[5] == dt
            if same and key[3] is self.levels and key[4] is lives:
                assert into is not None
                into.dead = self._dead_rows[: fast[2](*fast[1])]
                return into
        if self.levels.dtype != np.float64 or not self.levels.flags.c_contiguous:
            self.levels = np.ascontiguousarray(self.levels, dtype=float)
        n, r = self.levels.shape
        reuse = into is not None and into.refilling.shape == (n, r) and into.in_task.shape == (n,)
        if reuse:
            assert into is not None
            step = into
            dead_rows = getattr(self, "_dead_rows", None)  # not in older checkpoints
            if dead_rows is None or len(dead_rows) != n:
                dead_rows = self._dead_rows = np.empty(n, dtype=np.int64)
        else:
            step = ResourceStep(
                np.empty((n, r), dtype=bool),
                np.empty(n, dtype=bool),
                np.empty(n, dtype=bool),
                np.empty(n, dtype=bool),
                np.empty(0, dtype=np.int64),
            )
            dead_rows = np.empty(n, dtype=np.int64)
        args = (
            np.ascontiguousarray(pos, dtype=float),
            np.ascontiguousarray(actuator, dtype=bool),
            self.levels,
            self.consumption,
            self._station_xy.reshape(-1, 2),  # (0,) in checkpoints of worlds without stations
            self._station_r2,
            self._gain,
            self._task_xy,
            self._task_r2,
            float(dt),
            step.refilling,
            step.in_task,
            step.working,
            step.died,
            dead_rows,
            _NO_LIVES if lives is None else lives,
        )
        step.dead = dead_rows[: step_kernels.resources(*args)]
        if reuse and args[0] is pos and args[1] is actuator and dead_rows is self._dead_rows:
            # ...and the compiled function of their types, called directly (swarm.jit)
            run = entry_point(step_kernels.resources, args)
            self._fast = ((pos, actuator, into, self.levels, lives, dt), args, run)
        return step

    def restart(self, index: int) -> None:
        self.levels[index] = self.cfg.resources.initial_level

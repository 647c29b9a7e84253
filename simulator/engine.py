"""One step of the whole world, with no I/O: physics, motors, sensors, resources, deaths.

Robots are pymunk boxes driven like pymunk's tank example: a kinematic control body per
robot carries the wheel velocities, and a pivot and a gear joint with bounded force pull
the body along. The bounded force is the wheels' traction: sliding friction while the
wheels turn, static friction (larger) while the motors hold the robot still. So a robot
standing on a station holds its ground against a robot pushing it: stations block, as in
the paper.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np
import pymunk
import pymunk.batch

from simulator import chipmunk, command_batches, frames, kernels, step_kernels
from simulator.command_batches import CommandBatchReader
from simulator.resources import ResourceModel, ResourceStep
from simulator.sensors import (
    box_segments,
    neighbour_pairs,
    pair_range_bearing,
    range_bearing,
    sonar_ranges,
)
from simulator.step_kernels import DEATHS, LIFE_COLUMNS, LIFE_STEPS, TOTAL_WORK_STEPS, WORK_STEPS
from simulator.world import Arena
from swarm.carried import LaidOutCommands
from swarm.config import RESOURCE_TYPES, WorldConfig
from swarm.jit import entry_point
from swarm.messages import (
    Fiducial,
    Fiducials,
    Odometry,
    Power,
    RobotEvent,
    RobotStatus,
    SenseFrame,
    SonarGeometry,
    SonarPose,
    SonarScan,
    TaskState,
)
from swarm.pioneer import sonar_poses

log = logging.getLogger("simulator.engine")

GRAVITY = 9.81
TRACTION_MU = 0.5  # wheel-floor sliding friction coefficient
HOLD_MU = 0.8  # static friction of a robot whose motors hold it still
SUBSTEPS = 2
RAYS_PER_CONE = 1  # Stage's sonar default: one ray along the cone's axis
SENSE_INPUTS = 11  # of Engine._sensing, for kernels.sense; the task area follows
WALL_CLEARANCE = 0.35
CORNER_RADIUS = 0.08  # a spawn point keeps this far from the walls
_FIELDS = pymunk.batch.BodyFields
# The field sets of the batch calls, combined once (an enum "|" costs a call per step).
_ANGLE_AND_VELOCITIES = _FIELDS.ANGLE | _FIELDS.VELOCITY | _FIELDS.ANGULAR_VELOCITY
_VELOCITIES = _FIELDS.VELOCITY | _FIELDS.ANGULAR_VELOCITY
_POSE = _FIELDS.ANGLE | _FIELDS.POSITION
# Up to this many robots every ray is tested against every body at once: cheaper than
# finding the neighbours first. Both give the same readings.
DENSE_MAX = 16


def load_kernels() -> None:
    """Compile the engine's kernels (or load them from numba's cache) once per process,
    so that no tick pays for it."""
    kernels.warm_up()
    step_kernels.warm_up()
    frames.warm_up()
    command_batches.warm_up()


def _wrap(angle: float) -> float:
    """An angle in [-pi, pi)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


class Life:
    """Book-keeping of one robot across its lives, in whole steps so that sums are exact.

    Its counts are a row of the engine's ``life_counts`` (LIFE_STEPS ...), which the
    resource step's compiled pass counts and the frames' pass reads, for all robots at
    once; this object reads and writes that row."""

    def __init__(self, dt: float, points_per_step: float, counts: np.ndarray) -> None:
        self.dt = dt
        self.points_per_step = points_per_step
        self.counts = counts
        self.lives: list[float] = []  # lengths of the lives that ended, s

    def __getstate__(self) -> dict[str, Any]:
        # The row is the engine's: a pickle would copy it (Engine.from_state links it).
        return {k: v for k, v in self.__dict__.items() if k != "counts"}

    @property
    def life_steps(self) -> int:
        return int(self.counts[LIFE_STEPS])

    @life_steps.setter
    def life_steps(self, steps: int) -> None:
        self.counts[LIFE_STEPS] = steps

    @property
    def work_steps(self) -> int:
        return int(self.counts[WORK_STEPS])

    @work_steps.setter
    def work_steps(self, steps: int) -> None:
        self.counts[WORK_STEPS] = steps

    @property
    def total_work_steps(self) -> int:
        return int(self.counts[TOTAL_WORK_STEPS])

    @total_work_steps.setter
    def total_work_steps(self, steps: int) -> None:
        self.counts[TOTAL_WORK_STEPS] = steps

    @property
    def deaths(self) -> int:
        return int(self.counts[DEATHS])

    @deaths.setter
    def deaths(self, deaths: int) -> None:
        self.counts[DEATHS] = deaths

    @property
    def lifetime(self) -> float:
        return self.life_steps * self.dt

    @property
    def points(self) -> float:
        return self.work_steps * self.points_per_step

    @property
    def total_points(self) -> float:
        return self.total_work_steps * self.points_per_step


class Engine:
    """The simulated world. ``step()`` advances one fixed step of ``cfg.dt``."""

    def __init__(self, cfg: WorldConfig, seed: int) -> None:
        self.cfg = cfg
        self.model = cfg.robot
        self.names: tuple[str, ...] = cfg.names()
        self.index = {name: i for i, name in enumerate(self.names)}
        self.rng = np.random.default_rng(seed)
        self.arena = Arena.from_config(cfg)
        self.tick = 0
        n = len(self.names)
        rc = cfg.resources
        consumption = self.rng.uniform(rc.consumption_min, rc.consumption_max, (n, 2))
        self.resources = ResourceModel(cfg, consumption)
        self.sonar_pose = np.array(sonar_poses(self.model), dtype=float).reshape(-1, 3)
        self.motor = np.zeros((n, 2))
        self.target = np.zeros((n, 2))
        self.last_command = np.full(n, -math.inf)
        self.actuator = np.zeros(n, dtype=bool)
        pps = cfg.task_area.points_per_s * cfg.dt
        self.life_counts = np.zeros((n, LIFE_COLUMNS), dtype=np.int64)
        self.lives = [Life(cfg.dt, pps, self.life_counts[i]) for i in range(n)]
        self.last_step = ResourceStep(
            np.zeros((n, len(RESOURCE_TYPES)), bool),
            np.zeros(n, bool),
            np.zeros(n, bool),
            np.zeros(n, bool),
            np.zeros(0, np.int64),
        )
        self._build_space()
        m = self.model
        # Robots farther apart than this cannot see each other by sonar or fiducial.
        sonar_reach = float(np.hypot(self.sonar_pose[:, 0], self.sonar_pose[:, 1]).max(initial=0))
        self.sonar_reach = m.sonar_max + sonar_reach + math.hypot(m.length, m.width) / 2
        self._all_pairs = tuple(np.nonzero(~np.eye(n, dtype=bool)))  # (i, j) sorted, i != j
        self._wall_owner = np.full(len(self.arena.walls), -1)
        self._dense_owner = np.concatenate([self._wall_owner, np.repeat(np.arange(n), 4)])
        self.pos = np.zeros((n, 2))
        self.yaw = np.zeros(n)
        self.crowded_spawns = 0  # placements (at the start, then restarts) with no free pose
        for i in range(n):
            self._place(i, self._free_spawn(exclude=i, placed=i))
        if self.crowded_spawns:
            log.warning(
                "the arena is crowded: %d of %d robots found no place %.2f m (spawn_margin) "
                "clear of the others; a larger world keeps them apart%s",
                self.crowded_spawns,
                n,
                cfg.spawn_margin,
                f" (--world paper-x{n}: the paper's density)"
                if cfg.name == "paper" and n > 3
                else "",
            )
        self._read_poses()
        # (tick, sense arrays, their lists or None): the current readings, made once
        self._observation: tuple[int, dict[str, Any], dict[str, list] | None] | None = None
        self._frame_layout = self._make_frame_layout()
        self._frame_buffer = frames.FrameBuffer(n)
        self._sense: frames.SenseCall | None = None
        self._stepping: tuple | None = None  # made by _step_call
        self._sensing = (RAYS_PER_CONE, self._make_sensing())
        self._command_reader = CommandBatchReader(self.names)
        self._batch_layout = frames.BatchLayout(self.names)
        load_kernels()

    @property
    def time(self) -> float:
        return self.tick * self.cfg.dt

    # ---- checkpoints ----------------------------------------------------------------------

    def state(self) -> dict[str, Any]:
        """Everything the world is, as picklable data (pymunk spaces pickle)."""
        state = dict(self.__dict__)
        state.pop("_batch")  # native buffers, made again on restore
        state.pop("_batch_out")
        state.pop("_native")  # addresses in this process, found again on restore
        state.pop("_joint_handles")
        state.pop("_frame_layout")
        state.pop("_frame_buffer")
        state.pop("_sensing")
        state.pop("_sense", None)  # compiled functions' addresses
        state.pop("_stepping", None)
        state.pop("_command_reader")
        state.pop("_batch_layout")
        state["_observation"] = None
        return state

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> Engine:
        engine = cls.__new__(cls)
        engine.__dict__.update(state)
        engine._link_lives()
        engine._map_bodies()
        # checkpoints written before the compiled step kept it as a list
        engine.holding = np.asarray(engine.holding, dtype=bool)
        engine._frame_layout = engine._make_frame_layout()
        engine._frame_buffer = frames.FrameBuffer(len(engine.names))
        engine._sensing = (RAYS_PER_CONE, engine._make_sensing())
        engine._sense = engine._stepping = None
        engine._command_reader = CommandBatchReader(engine.names)
        engine._batch_layout = frames.BatchLayout(engine.names)
        load_kernels()
        return engine

    def _link_lives(self) -> None:
        """Each restored Life reads and writes its row of ``life_counts`` again; a
        checkpoint written before the counts were an array kept them in each Life."""
        if "life_counts" not in self.__dict__:
            self.life_counts = np.array(
                [
                    [
                        life.__dict__.pop("life_steps"),
                        life.__dict__.pop("work_steps"),
                        life.__dict__.pop("deaths"),
                        life.__dict__.pop("total_work_steps"),
                    ]
                    for life in self.lives
                ],
                dtype=np.int64,
            ).reshape(-1, LIFE_COLUMNS)
        for life, row in zip(self.lives, self.life_counts):
            life.counts = row

    # ---- construction -------------------------------------------------------------------

    def _make_frame_layout(self) -> frames.FrameLayout:
        return frames.FrameLayout([(m.kind, m.id) for m in self.arena.markers])

    def _sensors(self) -> tuple:
        """:meth:`_make_sensing`'s, made again if RAYS_PER_CONE changed (tests patch it)."""
        if self._sensing[0] != RAYS_PER_CONE:
            self._sensing = (RAYS_PER_CONE, self._make_sensing())
        return self._sensing[1]

    def _make_sensing(self) -> tuple:
        """The sensors' fixed inputs, in :func:`simulator.kernels.sense`'s order after the
        poses, then the task area's centre and squared radius."""
        m = self.model
        spread = np.zeros(0)
        if RAYS_PER_CONE > 1:
            cone = math.radians(m.sonar_cone_deg)
            spread = np.linspace(-cone / 2, cone / 2, RAYS_PER_CONE)
        return (
            np.ascontiguousarray(self.sonar_pose, dtype=float),
            spread,
            np.ascontiguousarray(self.arena.walls, dtype=float),
            np.ascontiguousarray(self.arena.marker_xy, dtype=float),
            float(m.length),
            float(m.width),
            float(m.sonar_min),
            float(m.sonar_max),
            float(self.sonar_reach),
            float(m.fiducial_range),
            math.radians(m.fiducial_fov_deg) / 2 + 1e-9,
            *self.resources.task_area(),
        )

    def _build_space(self) -> None:
        space = pymunk.Space()
        space.gravity = (0.0, 0.0)
        space.iterations = 20
        for (ax, ay), (bx, by) in self.arena.walls:
            wall = pymunk.Segment(space.static_body, (ax, ay), (bx, by), 0.0)
            wall.friction = 0.3
            wall.elasticity = 0.0
            space.add(wall)
        m = self.model
        traction = TRACTION_MU * m.mass * GRAVITY
        self._traction = (traction, HOLD_MU * m.mass * GRAVITY)
        self.joints: list[tuple[pymunk.PivotJoint, pymunk.GearJoint]] = []
        holding: list[bool] = []
        self.bodies: list[pymunk.Body] = []
        self.controls: list[pymunk.Body] = []
        for i in range(len(self.names)):
            body = pymunk.Body(m.mass, pymunk.moment_for_box(m.mass, (m.length, m.width)))
            # A rounded box: the Pioneer's body is rounded at the corners, which is what
            # lets it turn on the spot close to a wall (its swing radius is 0.267 m).
            r = CORNER_RADIUS
            shape = pymunk.Poly.create_box(body, (m.length - 2 * r, m.width - 2 * r), r)
            shape.friction = 0.3
            shape.elasticity = 0.0
            shape.filter = pymunk.ShapeFilter(group=i + 1)
            control = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            pivot = pymunk.PivotJoint(control, body, (0, 0), (0, 0))
            pivot.max_bias = 0.0
            pivot.max_force = traction
            gear = pymunk.GearJoint(control, body, 0.0, 1.0)
            gear.max_bias = 0.0
            gear.max_force = traction * m.width / 2
            space.add(body, shape, control, pivot, gear)
            self.joints.append((pivot, gear))
            holding.append(False)
            self.bodies.append(body)
            self.controls.append(control)
        self.holding = np.array(holding, dtype=bool)  # static friction on (see step)
        self.space = space
        self._map_bodies()

    def _map_bodies(self) -> None:
        """Where each robot's body and control body sit in the space's native order, for
        the batch API (one call for all bodies instead of a Python call per body)."""
        ids = pymunk.batch.Buffer()
        pymunk.batch.get_space_bodies(self.space, _FIELDS.BODY_ID, ids)
        row = {int(b): k for k, b in enumerate(np.frombuffer(ids.int_buf(), dtype=np.int64))}
        self._body_rows = np.array([row[b.id] for b in self.bodies], dtype=np.intp)
        self._control_rows = np.array([row[c.id] for c in self.controls], dtype=np.intp)
        # Made once and reused: each pymunk.batch.Buffer that is dropped leaks about 160
        # bytes (pymunk 7), which was +28% of the simulator's memory over a 4-hour soak.
        self._batch = pymunk.batch.Buffer()
        self._batch_out = pymunk.batch.Buffer()
        # The bodies' velocities to set, written in place each substep: the out buffer
        # reads this array's memory (bound once here, never resized).
        self._velocities = np.zeros((len(row), 3))
        self._batch_out.set_float_buf(self._velocities)
        # The same passes, made by the compiled step itself (simulator.chipmunk).
        self._native = chipmunk.native_space(
            self.space,
            len(row),
            [(_ANGLE_AND_VELOCITIES, 4), (_POSE, 3)],
            (_VELOCITIES, self._velocities),
        )
        self._traction_forces = np.array(self._traction)  # (sliding, static), for the kernel
        self._joint_handles = np.array(
            [[chipmunk.address_of(j._constraint) for j in pair] for pair in self.joints],
            dtype=np.int64,
        ).reshape(-1, 2)

    def _free_spawn(self, exclude: int, placed: int | None = None) -> tuple[float, float, float]:
        """A random free pose: clear of walls, stations, the task area and other robots."""
        cfg = self.cfg
        count = placed if placed is not None else len(self.names)
        others = self.pos[[j for j in range(count) if j != exclude]]  # (K, 2), a copy
        candidates = cfg.spawn_points
        best, best_gap = None, -1.0
        for _ in range(2000):
            if candidates:
                x, y = candidates[int(self.rng.integers(len(candidates)))]
            else:
                x = float(self.rng.uniform(WALL_CLEARANCE, cfg.width - WALL_CLEARANCE))
                y = float(self.rng.uniform(WALL_CLEARANCE, cfg.height - WALL_CLEARANCE))
            yaw = float(self.rng.uniform(-math.pi, math.pi))
            p = np.array([[x, y]])
            if not candidates and (
                self.resources.at_station(p).any() or self.resources.in_task_area(p).any()
            ):
                continue
            # Every robot's distance in one call: a crowded arena may take all 2000 tries,
            # and a call per robot made a restart among 300 robots take a second.
            # fmin: a robot at a NaN position (a broken body) is left out, not every try.
            d = others - p[0]
            gap = float(np.fmin.reduce(np.hypot(d[:, 0], d[:, 1]))) if len(d) else 1e9
            if gap >= cfg.spawn_margin:
                return x, y, yaw
            if gap > best_gap:
                best, best_gap = (x, y, yaw), gap
        self.crowded_spawns += 1
        if best is None:  # every try in a station or the task area, or the others all NaN
            log.warning("no free pose for robot %d: it restarts at the last pose tried", exclude)
            return x, y, yaw
        return best

    def _place(self, i: int, pose: tuple[float, float, float]) -> None:
        x, y, yaw = pose
        body, control = self.bodies[i], self.controls[i]
        body.position = (x, y)
        body.angle = yaw
        body.velocity = (0.0, 0.0)
        body.angular_velocity = 0.0
        control.velocity = (0.0, 0.0)
        control.angular_velocity = 0.0
        self.space.reindex_shapes_for_body(body)
        self.motor[i] = 0.0
        self.pos[i] = (x, y)
        self.yaw[i] = yaw

    def _space_state(self, fields: pymunk.batch.BodyFields, width: int) -> np.ndarray:
        """Every body's ``fields``, one row each: a view, valid until the next call."""
        buf = self._batch
        buf.clear()
        pymunk.batch.get_space_bodies(self.space, fields, buf)
        return np.frombuffer(buf.float_buf(), dtype=np.float64).reshape(-1, width)

    def _drive_controls(self) -> None:
        """Each control body moves at the robot's wheel speeds along the body's heading;
        every other body keeps its velocity (the batch setter writes all of them)."""
        state = self._space_state(_ANGLE_AND_VELOCITIES, 4)
        step_kernels.control_velocities(
            state, self._body_rows, self._control_rows, self.motor, self._velocities
        )
        pymunk.batch.set_space_bodies(self.space, _VELOCITIES, self._batch_out)

    def _read_poses(self) -> None:
        step_kernels.take_poses(self._space_state(_POSE, 3), self._body_rows, self.yaw, self.pos)

    def place(self, poses: list[tuple[float, float, float]]) -> None:
        """Put robots 0..len(poses)-1 at these (x, y, yaw), at rest: for scenarios and tests."""
        for i, pose in enumerate(poses):
            self._place(i, pose)
        self._read_poses()
        self._observation = None

    # ---- inputs ---------------------------------------------------------------------------

    def command(self, index: int, v: float, w: float) -> None:
        """A velocity command, taken at the current simulated time."""
        m = self.model  # simulator.robot.clip_command, inline: it runs for every command
        target = self.target
        target[index, 0] = min(max(v, -m.max_v), m.max_v)  # two scalar stores: a third of
        target[index, 1] = min(max(w, -m.max_w), m.max_w)  # a row's store, per command
        self.last_command[index] = self.time

    def commands(self, indices: np.ndarray, v: np.ndarray, w: np.ndarray) -> None:
        """Velocity commands for several robots at once, as :meth:`command` gives each."""
        m = self.model
        self.target[indices, 0] = np.minimum(np.maximum(v, -m.max_v), m.max_v)
        self.target[indices, 1] = np.minimum(np.maximum(w, -m.max_w), m.max_w)
        self.last_command[indices] = self.time

    def command_batch(self, payload: bytes) -> tuple[int, list[int]] | None:
        """A host's encoded command batch applied in one compiled pass, as
        :meth:`set_actuator` and :meth:`command` apply its entries in its order: (the tick
        it answers, its robots' rows); None if the pass does not read it
        (:mod:`simulator.command_batches`), and then nothing is applied."""
        return self._applied(self._command_reader.apply, payload)

    def laid_out_commands(self, commands: LaidOutCommands) -> tuple[int, list[int]] | None:
        """:meth:`command_batch` of a batch carried in process with its numbers in arrays
        (swarm.carried.LaidOutCommands); None if it names a robot not in this world, and
        then nothing is applied."""
        return self._applied(self._command_reader.apply_laid_out, commands)

    def _applied(self, apply: Any, batch: Any) -> tuple[int, list[int]] | None:
        m = self.model
        read = apply(
            batch, self.target, self.last_command, self.actuator, self.time, (m.max_v, m.max_w)
        )
        if read is None:
            return None
        tick, rows, set_actuators = read
        if set_actuators:
            self._observation = None
        return tick, rows

    def set_actuator(self, index: int, on: bool) -> None:
        self.actuator[index] = bool(on)
        self._observation = None

    # ---- the step -------------------------------------------------------------------------

    def step(self) -> list[tuple[int, RobotEvent]]:
        """Advance one step; return the death and restart events it caused."""
        if self._native is not None:
            self._step_bodies_natively()
        else:
            self._step_bodies()
        # Written over: the last step's arrays are read until this step, never after.
        # The lives' counts of the step are the resource step's (life_counts).
        step = self.resources.step(
            self.pos, self.actuator, self.cfg.dt, into=self.last_step, lives=self.life_counts
        )
        self.last_step = step
        self.tick += 1
        events: list[tuple[int, RobotEvent]] = []
        for i in step.dead.tolist():
            events.extend(self._die_and_restart(i))
        self._observation = None
        return events

    def _step_bodies_natively(self) -> None:
        """:meth:`_step_bodies` in one compiled call, with the same numbers."""
        head, tail, run = self._step_call()
        if not run(*head, float(self.time), *tail):
            raise RuntimeError("a batch pass over the space did not give one row per body")

    def _step_call(self) -> tuple[tuple, tuple, Any]:
        """step_kernels.step_bodies' arguments before and after the time, and the
        compiled function of their types, called directly (swarm.jit.entry_point): made
        again whenever one of the objects they are made of is another. The model's
        numbers, dt and SUBSTEPS are read when they are made: constants of a world."""
        native, made = self._native, self._stepping
        assert native is not None
        if made is not None:
            o = made[0]
            if (
                o[0] is native
                and o[1] is self._body_rows
                and o[2] is self._control_rows
                and o[3] is self._joint_handles
                and o[4] is self._traction_forces
                and o[5] is self.motor
                and o[6] is self.target
                and o[7] is self.last_command
                and o[8] is self.holding
                and o[9] is self.yaw
                and o[10] is self.pos
            ):
                return made[1]
        objects = (
            native,
            self._body_rows,
            self._control_rows,
            self._joint_handles,
            self._traction_forces,
            self.motor,
            self.target,
            self.last_command,
            self.holding,
            self.yaw,
            self.pos,
        )  # in the order checked above
        m, dt = self.model, self.cfg.dt
        head = (native.functions, native.space, native.tables, native.rows, native.headers)
        head += (
            (self._body_rows, self._control_rows),
            self._joint_handles,
            self._traction_forces,
            m.width / 2,
            (self.motor, self.target, self.last_command, self.holding),
        )
        tail = (m.watchdog_s + 1e-9, m.accel_v * dt, m.accel_w * dt, SUBSTEPS, dt / SUBSTEPS)
        tail += (self.yaw, self.pos)
        run = entry_point(step_kernels.step_bodies, (*head, float(self.time), *tail))
        self._stepping = (objects, (head, tail, run))
        return head, tail, run

    def _step_bodies(self) -> None:
        """The motors, the traction and the substeps of the bodies, through pymunk's API."""
        dt = self.cfg.dt
        m = self.model
        # The motors, then the first substep's control velocities, in one call.
        changed = step_kernels.motors_and_controls(
            self._space_state(_ANGLE_AND_VELOCITIES, 4),
            self._body_rows,
            self._control_rows,
            self._velocities,
            self.motor,
            self.target,
            self.last_command,
            self.time,
            m.watchdog_s + 1e-9,
            m.accel_v * dt,
            m.accel_w * dt,
            self.holding,
        )
        for i in changed.tolist():
            self._set_traction(i, bool(self.holding[i]))
        sub = dt / SUBSTEPS
        pymunk.batch.set_space_bodies(self.space, _VELOCITIES, self._batch_out)
        self.space.step(sub)
        for _ in range(SUBSTEPS - 1):
            self._drive_controls()
            self.space.step(sub)
        self._read_poses()

    def _set_traction(self, i: int, hold: bool) -> None:
        """Static friction for a robot that stands still, sliding friction otherwise."""
        force = self._traction[1 if hold else 0]
        pivot, gear = self.joints[i]
        pivot.max_force = force
        gear.max_force = force * (self.model.width / 2)

    def _die_and_restart(self, i: int) -> list[tuple[int, RobotEvent]]:
        life = self.lives[i]
        t = self.time
        x, y = float(self.pos[i, 0]), float(self.pos[i, 1])
        life.deaths += 1
        life.lives.append(life.lifetime)
        death = RobotEvent(t, "death", life.deaths, life.lifetime, life.points, x, y)
        life.life_steps = 0
        life.work_steps = 0
        self.resources.restart(i)
        self.actuator[i] = False
        self.target[i] = 0.0
        pose = self._free_spawn(exclude=i)
        self._place(i, pose)
        restart = RobotEvent(t, "restart", life.deaths, 0.0, 0.0, pose[0], pose[1])
        return [(i, death), (i, restart)]

    # ---- outputs --------------------------------------------------------------------------

    def _sensed(self) -> dict[str, Any]:
        """:meth:`sense_arrays` of the current state, with ``markers_seen`` (N, M): each
        marker in the field of view or not (cached per tick)."""
        if self._observation is not None and self._observation[0] == self.tick:
            return self._observation[1]
        arrays = self.sense_arrays()
        arrays["markers_seen"] = self._in_view(arrays["range"], arrays["bearing"])
        self._observation = (self.tick, arrays, None)
        return arrays

    def observe(self) -> dict[str, list]:
        """Every robot's readings for the current state, as plain lists (cached per tick).

        Computed for all robots at once (:meth:`sense_arrays`), then turned into
        Python lists in one go: building each robot's messages from lists is much cheaper
        than indexing arrays.
        """
        arrays = self._sensed()
        assert self._observation is not None
        if self._observation[2] is not None:
            return self._observation[2]
        seen_rb = arrays["robots_seen"]
        found = np.column_stack([seen_rb[1], seen_rb[2]]).tolist()
        bounds = np.searchsorted(seen_rb[0], np.arange(len(self.names) + 1)).tolist()
        obs = {
            "markers_seen": arrays["markers_seen"].tolist(),
            "sonar": arrays["sonar"].tolist(),
            "range": arrays["range"].tolist(),
            "bearing": arrays["bearing"].tolist(),
            "robots": [found[bounds[k] : bounds[k + 1]] for k in range(len(self.names))],
            "pose": arrays["pose"].tolist(),
            "motor": self.motor.tolist(),
            "levels": self.resources.levels.tolist(),
            "refilling": self.last_step.refilling.tolist(),
            "in_task": arrays["in_task"].tolist(),
            "actuator": self.actuator.tolist(),
        }
        self._observation = (self.tick, arrays, obs)
        return obs

    def sense_arrays(self) -> dict[str, Any]:
        """Every robot's sensor readings as numpy arrays, with no per-robot Python: sonar
        (N, K), marker range and bearing (N, M), the robots each one sees (i, range,
        bearing, sorted by i then by the robot seen), pose (N, 3) and in_task (N,).

        One compiled pass (:func:`simulator.kernels.sense`); :meth:`sense_arrays_numpy`
        is the reference it is tested against.
        """
        sonar, rng, bearing, seen_i, seen_r, seen_b, pose = kernels.sense(
            np.ascontiguousarray(self.pos, dtype=float),
            np.ascontiguousarray(self.yaw, dtype=float),
            *self._sensors()[:SENSE_INPUTS],
        )
        return {
            "sonar": sonar,
            "range": rng,
            "bearing": bearing,
            "robots_seen": (seen_i, seen_r, seen_b),
            "pose": pose,
            "in_task": self.resources.in_task_area(self.pos),
        }

    def sense_arrays_numpy(self) -> dict[str, Any]:
        """:meth:`sense_arrays` with numpy (:mod:`simulator.sensors`): the reference. Up to
        DENSE_MAX robots every ray meets every body; beyond, a k-d tree finds the pairs."""
        m = self.model
        n = len(self.names)
        segs = box_segments(self.pos, self.yaw, m.length, m.width)
        walls = self.arena.walls
        sonar_args = (self.pos, self.yaw, self.sonar_pose, math.radians(m.sonar_cone_deg))
        if n <= DENSE_MAX:
            pairs = self._all_pairs
            pair_rb = pair_range_bearing(self.pos, self.yaw, *pairs)
            sonar = sonar_ranges(
                *sonar_args,
                RAYS_PER_CONE,
                np.concatenate([walls, segs]),
                self._dense_owner,
                m.sonar_min,
                m.sonar_max,
            )
        else:
            pairs = neighbour_pairs(self.pos, max(self.sonar_reach, m.fiducial_range))
            pair_rb = pair_range_bearing(self.pos, self.yaw, *pairs)
            close = pairs
            if m.fiducial_range > self.sonar_reach:
                keep = pair_rb[0] <= self.sonar_reach
                close = (pairs[0][keep], pairs[1][keep])
            sonar = sonar_ranges(
                *sonar_args,
                RAYS_PER_CONE,
                walls,
                self._wall_owner,
                m.sonar_min,
                m.sonar_max,
                segs.reshape(n, 4, 2, 2),
                close,
            )
        rng, bearing = range_bearing(self.pos, self.yaw, self.arena.marker_xy)
        yaw = (self.yaw + math.pi) % (2 * math.pi) - math.pi
        return {
            "sonar": sonar,
            "range": rng,
            "bearing": bearing,
            "robots_seen": self._robot_detections(pairs[0], *pair_rb),
            "pose": np.column_stack([self.pos, yaw]),
            "in_task": self.resources.in_task_area(self.pos),
        }

    def odometry(self, i: int) -> Odometry:
        obs = self.observe()
        x, y, yaw = obs["pose"][i]
        v, w = obs["motor"][i]
        return Odometry(self.time, x, y, yaw, v, w)

    def sonar(self, i: int) -> SonarScan:
        return SonarScan(self.time, tuple(self.observe()["sonar"][i]))

    def fiducials(self, i: int) -> Fiducials:
        found = [Fiducial(*d) for d in self._detections(self.observe(), i)]
        return Fiducials(self.time, tuple(found))

    def _detections(self, obs: dict[str, list], i: int) -> list[tuple[str, int, float, float]]:
        """Robot i's fiducial detections (kind, id, range, bearing): markers, then robots."""
        found = [
            (marker.kind, marker.id, r, b)
            for marker, r, b, seen in zip(
                self.arena.markers, obs["range"][i], obs["bearing"][i], obs["markers_seen"][i]
            )
            if seen
        ]
        found += [("robot", -1, r, b) for r, b in obs["robots"][i]]
        return found

    def _robot_detections(
        self, i: np.ndarray, rng: np.ndarray, bearing: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(i, range, bearing) of each robot seen by robot i's fiducial finder, in robot
        order, from the pairs (i, j) sorted by i then j."""
        seen = self._in_view(rng, bearing)
        return i[seen], rng[seen], bearing[seen]

    def _in_view(self, rng: np.ndarray, bearing: np.ndarray) -> np.ndarray:
        """Whether the fiducial finder sees what is at this range and bearing."""
        half_fov = math.radians(self.model.fiducial_fov_deg) / 2 + 1e-9
        return step_kernels.in_view(
            np.ascontiguousarray(rng, dtype=float),
            np.ascontiguousarray(bearing, dtype=float),
            float(self.model.fiducial_range),
            half_fov,
        )

    def power(self, i: int) -> Power:
        obs = self.observe()
        return Power(self.time, RESOURCE_TYPES, tuple(obs["levels"][i]), tuple(obs["refilling"][i]))

    def task_state(self, i: int) -> TaskState:
        obs = self.observe()
        in_area = obs["in_task"][i]
        return TaskState(self.time, in_area, in_area and obs["actuator"][i], self.lives[i].points)

    def sense(self, i: int) -> SenseFrame:
        life = self.lives[i]
        return SenseFrame(
            self.tick,
            self.time,
            self.odometry(i),
            self.sonar(i),
            self.fiducials(i),
            self.power(i),
            self.task_state(i),
            life.lifetime,
            life.deaths,
        )

    def encoded_frames(self) -> list[bytes]:
        """Every robot's encoded :meth:`sense` frame: the sensors read and the frames
        written in one compiled call (:func:`simulator.frames.sense_and_encode_frames`),
        which is what :meth:`sense_arrays` reads, frame for frame."""
        return self.frames_and_layouts(False)[0]

    def frames_and_layouts(
        self, layouts: bool, split: bool = True
    ) -> tuple[list[bytes], list[np.ndarray]]:
        """:meth:`encoded_frames`, and with ``layouts`` each frame in the layout of
        :mod:`swarm.frame_layout` as well (what an agent reads the bytes into). Without
        ``split``, none: :meth:`last_frames` and :meth:`last_sense_batch` give them."""
        return frames.sense_and_encode_frames(
            self._sense_call(), self.tick, self.time, self._frame_buffer, layouts, split
        )

    def _sense_call(self) -> frames.SenseCall:
        """The frames' compiled call, made again whenever one of the arrays it reads is
        another object (a checkpoint's, a resource step that could not reuse its own)."""
        sensing, levels, refilling = (
            self._sensors(),
            self.resources.levels,
            self.last_step.refilling,
        )
        call = self._sense
        if call is not None:
            o = call.objects
            if (
                o[0] is sensing
                and o[1] is self.pos
                and o[2] is self.yaw
                and o[3] is self.motor
                and o[4] is levels
                and o[5] is refilling
                and o[6] is self.actuator
                and o[7] is self.life_counts
            ):
                return call
        cfg = self.cfg
        readings = (self.motor, levels, refilling, self.actuator)
        call = self._sense = frames.SenseCall(
            self._frame_layout,
            sensing,
            self.pos,
            self.yaw,
            readings,
            self.life_counts,
            (cfg.dt, cfg.task_area.points_per_s * cfg.dt),  # Life's lifetime and points
        )
        return call

    def sense_batch_bound(self) -> int:
        """At most how many bytes a sense batch of this world takes: every robot seeing
        every marker and every other robot (a robot's own frame is less)."""
        frames_bytes = self._frame_layout.frames_bound(len(self.names), len(self.sonar_pose))
        return self._batch_layout.batch_bound(frames_bytes)

    def last_frames(self) -> list[bytes]:
        """The frames that :meth:`frames_and_layouts` encoded last."""
        return self._frame_buffer.frames()

    def last_layouts(self) -> tuple[np.ndarray, np.ndarray]:
        """The layouts that :meth:`frames_and_layouts` wrote last with ``layouts``: every
        robot's in one array, and each one's bounds in it (:meth:`FrameBuffer.layouts`)."""
        return self._frame_buffer.layouts()

    def last_sense_batch(self) -> bytes:
        """The frames that :meth:`frames_and_layouts` encoded last, in one encoded
        :class:`~swarm.messages.SenseBatch` (written in one compiled pass)."""
        return self._frame_buffer.batch(self._batch_layout)

    def status(self, i: int) -> RobotStatus:
        return self.statuses()[i]

    def statuses(self) -> tuple[RobotStatus, ...]:
        """Every robot's :meth:`status`, the same numbers, each array read in one call."""
        time, watchdog = self.time, self.model.watchdog_s + 1e-9
        levels, pos, yaw = self.resources.levels.tolist(), self.pos.tolist(), self.yaw.tolist()
        rows = zip(
            self.lives, self.life_counts.tolist(), levels, pos, yaw, self.last_command.tolist()
        )
        return tuple(
            [
                RobotStatus(
                    time,
                    True,
                    count[LIFE_STEPS] * life.dt,
                    count[WORK_STEPS] * life.points_per_step,
                    count[DEATHS],
                    count[TOTAL_WORK_STEPS] * life.points_per_step,
                    xy[0],
                    xy[1],
                    _wrap(angle),
                    tuple(level),
                    time - last <= watchdog,
                )
                for life, count, level, xy, angle, last in rows
            ]
        )

    def sonar_geometry(self) -> SonarGeometry:
        m = self.model
        poses = tuple(SonarPose(float(x), float(y), float(a)) for x, y, a in self.sonar_pose)
        return SonarGeometry(poses, m.sonar_min, m.sonar_max, math.radians(m.sonar_cone_deg))

"""Configuration of a world, its robots and the learners, with the defaults of METHOD.md.

Every number of the method is a field here. A TOML file may give any subset of the
sections below; what it leaves out keeps its default. Unknown keys, wrong types and
values out of range raise :class:`ConfigError` with the offending path, so a typo never
silently falls back to a default.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, get_args, get_origin, get_type_hints

RESOURCE_TYPES: tuple[str, ...] = ("R", "B")


class ConfigError(ValueError):
    """A configuration file or value is unusable; the message names the field."""


@dataclass(frozen=True)
class Station:
    """A filling station: a marker on the wall and a disc around it where robots refuel."""

    resource: str
    x: float
    y: float
    radius: float = 0.5
    rate: float = 0.10  # level per simulated second


@dataclass(frozen=True)
class TaskArea:
    x: float = 0.0
    y: float = 3.0
    radius: float = 0.75
    points_per_s: float = 1.0


def _paper_stations() -> tuple[Station, ...]:
    return (
        Station("R", 0.0, 6.0),
        Station("R", 0.0, 0.0),
        Station("B", 8.0, 3.0),
    )


@dataclass(frozen=True)
class RobotModel:
    """A Pioneer 2DX as Stage's pioneer2dx model and ARIA's defaults describe it."""

    length: float = 0.44
    width: float = 0.38
    mass: float = 23.0
    max_v: float = 0.5  # m/s
    max_w: float = math.radians(90.0)  # rad/s
    accel_v: float = 0.3  # m/s^2, ARIA TransAccel/TransDecel default
    accel_w: float = math.radians(100.0)  # rad/s^2, ARIA RotAccel/RotDecel default
    watchdog_s: float = 0.5  # motors stop after this long without a command
    sonar_angles_deg: tuple[float, ...] = (-90.0, -50.0, -30.0, -10.0, 10.0, 30.0, 50.0, 90.0)
    sonar_rear: bool = False  # Stage's optional rear ring of 8 more
    sonar_min: float = 0.0
    sonar_max: float = 5.0
    sonar_cone_deg: float = 15.0
    fiducial_range: float = 8.0
    fiducial_fov_deg: float = 360.0


@dataclass(frozen=True)
class Resources:
    consumption_min: float = 0.010  # level per simulated second
    consumption_max: float = 0.020
    initial_level: float = 1.0


@dataclass(frozen=True)
class WorldConfig:
    """The arena, its stations, the task area and the robots in it."""

    name: str = "paper"
    width: float = 8.0
    height: float = 6.0
    dt: float = 0.1  # fixed simulation step, s
    robots: int = 3
    robot_names: tuple[str, ...] = ()
    stations: tuple[Station, ...] = field(default_factory=_paper_stations)
    task_area: TaskArea = field(default_factory=TaskArea)
    robot: RobotModel = field(default_factory=RobotModel)
    resources: Resources = field(default_factory=Resources)
    spawn_margin: float = 0.6  # free space around a spawn point, m
    spawn_points: tuple[tuple[float, float], ...] = ()  # empty: anywhere free

    def names(self) -> tuple[str, ...]:
        if self.robot_names:
            return self.robot_names
        return tuple(f"r{i}" for i in range(self.robots))


@dataclass(frozen=True)
class LearningConfig:
    """The individual learning level (ILL) of METHOD.md."""

    full_level: float = 0.95
    action_timeout_s: float = 60.0
    gamma: float = 0.1
    epsilon0: float = 0.3
    epsilon_decay: float = 0.999
    reward_work: float = 0.01  # per time step working in the task area
    reward_below: float = 0.01  # per time step with a level below its threshold
    reward_refuel: float = 5.0  # when a refuel completed during the action
    threshold_min: float = 0.1  # initial thresholds are drawn uniformly from this range
    threshold_max: float = 0.9


@dataclass(frozen=True)
class ExchangeConfig:
    """The knowledge exchange level (KEL); used by hybrid mode."""

    period_s: float = 30.0
    radius: float = 1.5
    beta: float = 0.2
    sigma2_scale: float = 0.2
    sigma2_decay: float = 100.0
    timeout_s: float = 1.0


@dataclass(frozen=True)
class BehaviorConfig:
    """Gains of the potential-field behaviours."""

    attract_gain: float = 1.0
    repel_gain: float = 0.25
    repel_distance: float = 0.7  # sonar echoes closer than this repel
    robot_repel_distance: float = 1.0
    turn_gain: float = 2.0
    max_v: float = 0.5  # what the agent asks for at most; the robot clips to its limits
    max_w: float = math.radians(90.0)
    brake_accel: float = 0.25  # plan to stop at the goal with this deceleration, m/s^2
    settle_range: float = 0.45  # in the task area, stop this close to its marker
    station_stop_range: float = 0.3  # aim to stop this close to a station's marker
    backup_speed: float = 0.15  # reverse when the way is behind and the front is blocked
    front_clearance: float = 0.3  # a front sonar closer than this blocks turning on the spot


@dataclass(frozen=True)
class SwarmConfig:
    world: WorldConfig = field(default_factory=WorldConfig)
    learning: LearningConfig = field(default_factory=LearningConfig)
    exchange: ExchangeConfig = field(default_factory=ExchangeConfig)
    behavior: BehaviorConfig = field(default_factory=BehaviorConfig)

    def validate(self) -> SwarmConfig:
        _validate(self)
        return self


def _validate(cfg: SwarmConfig) -> None:
    w = cfg.world
    checks: list[tuple[bool, str]] = [
        (w.width > 1 and w.height > 1, "world.width and world.height must exceed 1 m"),
        (0 < w.dt <= 1.0, "world.dt must be in (0, 1] s"),
        (w.dt > 0 and abs(round(1 / w.dt) * w.dt - 1.0) < 1e-9, "world.dt must divide one second"),
        (w.robots >= 0, "world.robots must be >= 0"),
        (len(set(w.names())) == len(w.names()), "world.robot_names must be unique"),
        (w.robot.max_v > 0 and w.robot.max_w > 0, "robot speed limits must be positive"),
        (w.robot.accel_v > 0 and w.robot.accel_w > 0, "robot acceleration limits must be > 0"),
        (w.robot.watchdog_s > 0, "robot.watchdog_s must be > 0"),
        (
            w.robot.length > 0 and w.robot.width > 0 and w.robot.mass > 0,
            "robot.length, robot.width and robot.mass must be > 0",
        ),
        (0 <= w.robot.sonar_min < w.robot.sonar_max, "robot.sonar_min < robot.sonar_max"),
        (0 < w.robot.sonar_cone_deg < 180, "robot.sonar_cone_deg must be in (0, 180)"),
        (w.robot.fiducial_range > 0, "robot.fiducial_range must be > 0"),
        (0 < w.robot.fiducial_fov_deg <= 360, "robot.fiducial_fov_deg must be in (0, 360]"),
        (w.spawn_margin >= 0, "world.spawn_margin must be >= 0"),
        (
            0 <= w.task_area.x <= w.width and 0 <= w.task_area.y <= w.height,
            "world.task_area must be in the arena",
        ),
        (w.task_area.radius > 0, "world.task_area.radius must be > 0"),
        (w.task_area.points_per_s >= 0, "world.task_area.points_per_s must be >= 0"),
        (len(w.robot.sonar_angles_deg) > 0, "robot.sonar_angles_deg must not be empty"),
        (
            0 <= w.resources.consumption_min <= w.resources.consumption_max,
            "resources: 0 <= consumption_min <= consumption_max",
        ),
        (0 < w.resources.initial_level <= 1, "resources.initial_level must be in (0, 1]"),
        (0 < cfg.learning.full_level <= 1, "learning.full_level must be in (0, 1]"),
        (0 <= cfg.learning.gamma < 1, "learning.gamma must be in [0, 1)"),
        (0 <= cfg.learning.epsilon0 <= 1, "learning.epsilon0 must be in [0, 1]"),
        (0 < cfg.learning.epsilon_decay <= 1, "learning.epsilon_decay must be in (0, 1]"),
        (cfg.learning.action_timeout_s > 0, "learning.action_timeout_s must be > 0"),
        (
            0 <= cfg.learning.threshold_min <= cfg.learning.threshold_max <= 1,
            "learning: 0 <= threshold_min <= threshold_max <= 1",
        ),
        (cfg.exchange.period_s > 0, "exchange.period_s must be > 0"),
        (cfg.exchange.radius >= 0, "exchange.radius must be >= 0"),
        (0 < cfg.exchange.beta <= 1, "exchange.beta must be in (0, 1]"),
        (cfg.exchange.sigma2_scale >= 0, "exchange.sigma2_scale must be >= 0"),
        (cfg.exchange.sigma2_decay > 0, "exchange.sigma2_decay must be > 0"),
        (cfg.exchange.timeout_s > 0, "exchange.timeout_s must be > 0"),
    ]
    for ok, message in checks:
        if not ok:
            raise ConfigError(message)
    for name in w.names():
        if not name.isidentifier() or "/" in name:
            raise ConfigError(f"robot name {name!r} must be a plain identifier")
    kinds = {s.resource for s in w.stations}
    for s in w.stations:
        if s.resource not in RESOURCE_TYPES:
            raise ConfigError(f"station resource {s.resource!r} is not one of {RESOURCE_TYPES}")
        if not (0 <= s.x <= w.width and 0 <= s.y <= w.height) or s.radius <= 0:
            raise ConfigError(f"station at ({s.x}, {s.y}) is outside the arena or has no radius")
        if s.rate <= 0:
            raise ConfigError(f"station at ({s.x}, {s.y}): its rate must be > 0 (level per s)")
    for kind in RESOURCE_TYPES:
        if kind not in kinds:
            raise ConfigError(f"the world has no station for resource {kind}")
    for x, y in w.spawn_points:
        if not (0 < x < w.width and 0 < y < w.height):
            raise ConfigError(f"spawn point ({x}, {y}) is outside the arena")


# ---- TOML loading ---------------------------------------------------------------------


def _coerce(value: Any, kind: Any, path: str) -> Any:
    """Turn a TOML value into the annotated type, or raise ConfigError naming ``path``."""
    origin = get_origin(kind)
    if dataclasses.is_dataclass(kind):
        if not isinstance(value, dict):
            raise ConfigError(f"{path}: expected a table")
        return _build(kind, value, path)
    if origin is tuple:
        args = get_args(kind)
        if not isinstance(value, list):
            raise ConfigError(f"{path}: expected an array")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{path}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{path}: expected {len(args)} values")
        return tuple(_coerce(v, a, f"{path}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{path}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{path}: must be finite")
        return float(value)
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{path}: expected an integer, got {value!r}")
        return value
    if kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{path}: expected true or false, got {value!r}")
        return value
    if kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{path}: expected a string, got {value!r}")
        return value
    raise ConfigError(f"{path}: unsupported type {kind!r}")  # pragma: no cover


def _build(cls: Any, table: dict[str, Any], path: str) -> Any:
    hints = get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(table) - names)
    if unknown:
        where = f"{path}." if path else ""
        raise ConfigError(f"unknown key {where}{unknown[0]} (known: {', '.join(sorted(names))})")
    kwargs = {}
    for key, value in table.items():
        kwargs[key] = _coerce(value, hints[key], f"{path}.{key}" if path else key)
    try:
        return cls(**kwargs)
    except TypeError as exc:  # a required field is missing
        raise ConfigError(f"{path or 'config'}: {exc}") from None


def parse_config(table: dict[str, Any]) -> SwarmConfig:
    """Build and validate a :class:`SwarmConfig` from a parsed TOML table."""
    return _build(SwarmConfig, table, "").validate()


def builtin_worlds() -> list[str]:
    folder = resources.files("swarm") / "worlds"
    return sorted(
        p.name.removesuffix(".toml") for p in folder.iterdir() if p.name.endswith(".toml")
    )


_SCALED = re.compile(r"([a-z][a-z0-9_]*)-x([1-9][0-9]*)")


def load_config(world: str | Path = "paper", robots: int | None = None) -> SwarmConfig:
    """Load a built-in world by name (``paper``), a built-in world scaled for N robots
    (``paper-xN``: see :func:`scaled`), or a TOML file by path. A built-in world's name
    is never a file's, but a file named like a scaled world (``paper-x5`` in the working
    folder) is that file.

    Raises:
        ConfigError: the file is missing, is not TOML, or a value is wrong.
    """
    text: str
    source = str(world)
    scaled_for = _SCALED.fullmatch(source)
    if scaled_for and scaled_for[1] in builtin_worlds() and not Path(source).is_file():
        cfg = scaled(load_config(scaled_for[1]), int(scaled_for[2]))
        return with_robots(cfg, robots) if robots is not None else cfg
    if source in builtin_worlds():
        text = (resources.files("swarm") / "worlds" / f"{source}.toml").read_text()
    else:
        path = Path(source)
        if not path.is_file():
            known = ", ".join([*builtin_worlds(), "paper-xN"])
            raise ConfigError(f"no world file {source!r} (built-in worlds: {known})")
        text = path.read_text()
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML: {exc}") from None
    cfg = parse_config(table)
    if robots is not None:
        cfg = with_robots(cfg, robots)
    return cfg


def scaled(cfg: SwarmConfig, robots: int) -> SwarmConfig:
    """The world with ``robots`` robots in its arena scaled so that the density of robots
    stays its own: the arena, the stations' and the task area's places grow by
    sqrt(robots / its robots); their sizes, the robots and everything else stay. A world
    for as many robots as its own, or fewer, is the world itself with fewer robots."""
    world = cfg.world
    if robots < 1:
        raise ConfigError(f"{world.name}-x{robots}: a scaled world needs at least one robot")
    if world.robot_names or world.robots < 1:
        raise ConfigError(f"{world.name} names its robots, or has none: it cannot be scaled")
    s = math.sqrt(robots / world.robots) if robots > world.robots else 1.0
    bigger = dataclasses.replace(
        world,
        name=f"{world.name}-x{robots}",
        width=world.width * s,
        height=world.height * s,
        robots=robots,
        stations=tuple(dataclasses.replace(st, x=st.x * s, y=st.y * s) for st in world.stations),
        task_area=dataclasses.replace(
            world.task_area, x=world.task_area.x * s, y=world.task_area.y * s
        ),
        spawn_points=tuple((x * s, y * s) for x, y in world.spawn_points),
    )
    return dataclasses.replace(cfg, world=bigger).validate()


def with_robots(cfg: SwarmConfig, robots: int) -> SwarmConfig:
    """The same configuration with ``robots`` robots (names r0..rN-1 unless named)."""
    world = cfg.world
    names = world.robot_names
    if names and robots != len(names):
        names = tuple(names[:robots]) + tuple(f"r{i}" for i in range(len(names), robots))
    world = dataclasses.replace(world, robots=robots, robot_names=names)
    return dataclasses.replace(cfg, world=world).validate()


def config_to_dict(cfg: Any) -> Any:
    """A plain dict of a configuration (for headers, summaries and recordings)."""
    return dataclasses.asdict(cfg)

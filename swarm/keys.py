"""Every Zenoh key expression of the project, built from a world id and robot names.

A world id prefixes everything (``swarm/<world>/...``), so several worlds share one Zenoh
network without crosstalk. Under it each robot has the key space a Pioneer 2DX driver
would offer. ``docs/protocol.md`` documents each key; ``tests/test_protocol_doc.py``
keeps the two in step through :data:`KEYS`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

ROOT = "swarm"


@dataclass(frozen=True)
class KeyDoc:
    """One documented key: its template, who writes it, its message and its rate."""

    template: str
    direction: str
    message: str
    rate: str


# The documented key templates. {w} is the world id, {robot} a robot name.
KEYS: tuple[KeyDoc, ...] = (
    KeyDoc("swarm/{w}/clock", "sim -> any", "Clock", "every step, when subscribed"),
    KeyDoc("swarm/{w}/world/state", "sim -> any", "WorldState", "on start and end"),
    KeyDoc("swarm/{w}/sim/health", "sim -> any", "SimHealth", "1 Hz simulated"),
    KeyDoc(
        "swarm/{w}/robot/{robot}/odom", "sim -> agent", "Odometry", "every step, when subscribed"
    ),
    KeyDoc(
        "swarm/{w}/robot/{robot}/sonar", "sim -> agent", "SonarScan", "every step, when subscribed"
    ),
    KeyDoc(
        "swarm/{w}/robot/{robot}/sonar/geometry",
        "agent -> sim (query)",
        "SonarGeometry",
        "on request",
    ),
    KeyDoc(
        "swarm/{w}/robot/{robot}/fiducials",
        "sim -> agent",
        "Fiducials",
        "every step, when subscribed",
    ),
    KeyDoc("swarm/{w}/robot/{robot}/power", "sim -> agent", "Power", "every step, when subscribed"),
    KeyDoc(
        "swarm/{w}/robot/{robot}/task/state",
        "sim -> agent",
        "TaskState",
        "every step, when subscribed",
    ),
    KeyDoc(
        "swarm/{w}/robot/{robot}/status",
        "sim -> any",
        "RobotStatus",
        "1 Hz simulated, and at the end, when subscribed",
    ),
    KeyDoc("swarm/{w}/robot/{robot}/event", "sim -> any", "RobotEvent", "on death and restart"),
    KeyDoc("swarm/{w}/robot/{robot}/sense", "sim -> agent", "SenseFrame", "every step"),
    KeyDoc("swarm/{w}/robot/{robot}/cmd/vel", "agent -> sim", "VelocityCommand", "every step"),
    KeyDoc("swarm/{w}/robot/{robot}/cmd/task", "agent -> sim", "TaskCommand", "on change"),
    KeyDoc(
        "swarm/{w}/batch/sense",
        "sim -> agent host",
        "SenseBatch",
        "every step, when subscribed",
    ),
    KeyDoc(
        "swarm/{w}/batch/status",
        "sim -> any",
        "StatusBatch",
        "1 Hz simulated, and at the end, when subscribed",
    ),
    KeyDoc(
        "swarm/{w}/batch/cmd/{host}",
        "agent host -> sim",
        "CommandBatch",
        "every step",
    ),
    KeyDoc(
        "swarm/{w}/agent/{robot}/telemetry",
        "agent -> any",
        "Telemetry",
        "1 Hz simulated, at each decision",
    ),
    KeyDoc(
        "swarm/{w}/agent/{robot}/telemetry/exchange",
        "agent -> any",
        "ExchangeEvent",
        "at each fusion",
    ),
    KeyDoc(
        "swarm/{w}/exchange/cell/{i}/{j}",
        "agent -> agent (query)",
        "ExchangeQuery",
        "every exchange period, to the 3 x 3 cells around the asker",
    ),
    KeyDoc("swarm/{w}/exchange/all", "agent -> agent (query)", "ExchangeQuery", "on death"),
    KeyDoc("swarm/{w}/alive/sim", "sim (liveliness)", "-", "token while the simulator runs"),
    KeyDoc(
        "swarm/{w}/alive/robot/{robot}", "sim (liveliness)", "-", "token while the robot exists"
    ),
    KeyDoc(
        "swarm/{w}/alive/agent/{robot}", "agent (liveliness)", "-", "token while the agent runs"
    ),
    KeyDoc(
        "swarm/{w}/alive/observer/{name}",
        "observer (liveliness)",
        "-",
        "token of a monitor or recorder the simulator waits for before it starts",
    ),
)


def check_name(kind: str, name: str) -> str:
    """Reject names that would break a key expression (``/``, wildcards, empty)."""
    if not name or any(c in name for c in "/*$?#@ ") or name.startswith("."):
        raise ValueError(f"{kind} {name!r} cannot be part of a key expression")
    return name


@dataclass(frozen=True)
class WorldKeys:
    """The keys of one world."""

    world: str

    def __post_init__(self) -> None:
        check_name("world id", self.world)
        object.__setattr__(self, "_prefix", f"{ROOT}/{self.world}")  # every key starts so

    @property
    def prefix(self) -> str:
        return self._prefix  # type: ignore[attr-defined]

    @property
    def clock(self) -> str:
        return f"{self.prefix}/clock"

    @property
    def world_state(self) -> str:
        return f"{self.prefix}/world/state"

    @property
    def sim_health(self) -> str:
        return f"{self.prefix}/sim/health"

    @property
    def everything(self) -> str:
        return f"{self.prefix}/**"

    @property
    def alive_sim(self) -> str:
        return f"{self.prefix}/alive/sim"

    @property
    def alive_agents(self) -> str:
        return f"{self.prefix}/alive/agent/*"

    @property
    def alive_robots(self) -> str:
        return f"{self.prefix}/alive/robot/*"

    @property
    def all_commands(self) -> str:
        return f"{self.prefix}/robot/*/cmd/*"

    @property
    def sense_batch(self) -> str:
        return f"{self.prefix}/batch/sense"

    @property
    def status_batch(self) -> str:
        return f"{self.prefix}/batch/status"

    def cmd_batch(self, host: str) -> str:
        """A host's command batch; ``host`` names the host, not a robot of it."""
        return f"{self.prefix}/batch/cmd/{check_name('host name', host)}"

    @property
    def all_cmd_batches(self) -> str:
        return f"{self.prefix}/batch/cmd/*"

    @property
    def all_status(self) -> str:
        return f"{self.prefix}/robot/*/status"

    @property
    def all_events(self) -> str:
        return f"{self.prefix}/robot/*/event"

    @property
    def all_telemetry(self) -> str:
        return f"{self.prefix}/agent/*/telemetry"

    @property
    def all_exchange_events(self) -> str:
        return f"{self.prefix}/agent/*/telemetry/exchange"

    def exchange_cell(self, i: int, j: int) -> str:
        """The exchange queryable of grid cell (i, j): a place, not an identity."""
        return f"{self.prefix}/exchange/cell/{int(i)}/{int(j)}"

    @property
    def exchange_all(self) -> str:
        return f"{self.prefix}/exchange/all"

    def robot(self, name: str) -> RobotKeys:
        return RobotKeys(self, check_name("robot name", name))

    def alive_agent(self, name: str) -> str:
        return f"{self.prefix}/alive/agent/{name}"

    def alive_robot(self, name: str) -> str:
        return f"{self.prefix}/alive/robot/{name}"

    @property
    def alive_observers(self) -> str:
        return f"{self.prefix}/alive/observer/*"

    def alive_observer(self, name: str) -> str:
        return f"{self.prefix}/alive/observer/{check_name('observer name', name)}"

    def robot_of(self, key: str) -> str | None:
        """The robot name in a ``.../robot/NAME/...``, ``.../agent/NAME/...`` or
        ``.../alive/agent/NAME`` key of this world, else None."""
        return _robot_of(self.prefix, key)


@lru_cache(maxsize=4096)  # every sample's key is looked up; a world has few of them
def _robot_of(prefix: str, key: str) -> str | None:
    head = prefix + "/"
    if not key.startswith(head):
        return None
    parts = key[len(head) :].split("/")
    if len(parts) >= 2 and parts[0] in ("robot", "agent"):
        return parts[1]
    if len(parts) == 3 and parts[0] == "alive" and parts[1] in ("agent", "robot"):
        return parts[2]
    return None


@dataclass(frozen=True)
class RobotKeys:
    """The key space of one robot, as a Pioneer 2DX driver on Zenoh offers it."""

    world: WorldKeys
    name: str

    @property
    def base(self) -> str:
        return f"{self.world.prefix}/robot/{self.name}"

    @property
    def odom(self) -> str:
        return f"{self.base}/odom"

    @property
    def sonar(self) -> str:
        return f"{self.base}/sonar"

    @property
    def sonar_geometry(self) -> str:
        return f"{self.base}/sonar/geometry"

    @property
    def fiducials(self) -> str:
        return f"{self.base}/fiducials"

    @property
    def power(self) -> str:
        return f"{self.base}/power"

    @property
    def task_state(self) -> str:
        return f"{self.base}/task/state"

    @property
    def status(self) -> str:
        return f"{self.base}/status"

    @property
    def event(self) -> str:
        return f"{self.base}/event"

    @property
    def sense(self) -> str:
        return f"{self.base}/sense"

    @property
    def cmd_vel(self) -> str:
        return f"{self.base}/cmd/vel"

    @property
    def cmd_task(self) -> str:
        return f"{self.base}/cmd/task"

    @property
    def telemetry(self) -> str:
        return f"{self.world.prefix}/agent/{self.name}/telemetry"

    @property
    def exchange_events(self) -> str:
        return f"{self.telemetry}/exchange"

    @property
    def alive_agent(self) -> str:
        return self.world.alive_agent(self.name)

    @property
    def alive_robot(self) -> str:
        return self.world.alive_robot(self.name)

"""The agent's decision core: sense frame in, commands and telemetry out. No I/O.

Like a Gymnasium policy it can run alone (tests, notebooks): feed it
:class:`~swarm.messages.SenseFrame` objects and it answers each with an
:class:`AgentOutput`. The host in :mod:`agents.host` wires it to a transport and feeds it
views of the frames' bytes (:meth:`AgentCore.on_view`, :mod:`agents.frames`), which cost
a fraction of decoded messages; the knowledge exchange (hybrid mode) plugs in through
:class:`ThresholdExchange`.

What every tick reads and writes is kept in one float64 array, the agent's hot state
(:mod:`agents.tick_kernel`), which one compiled call updates; a batched host keeps its
agents' hot states as the rows of one table and answers them all in one call.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from agents.behavior_kernels import WORK, behave
from agents.behaviors import Sonars, steer_gains
from agents.frames import FrameView, read_frame, view_of
from agents.knowledge import ExpertState
from agents.learning import ACTIONS, MODES, QLearner, RewardCounter, state_index
from agents.tick_kernel import (
    ACTION,
    ACTION_START,
    ACTION_STATE,
    ACTUATOR,
    BELOW,
    DEATHS,
    FINISHED,
    HOT_SIZE,
    LAST_TICK,
    NO_ACTION,
    REFUELLED,
    THRESHOLDS,
    TURNAROUND,
    UNDECIDED,
    UNKNOWN,
    WORKED,
    agent_tick,
)
from swarm.config import RESOURCE_TYPES, BehaviorConfig, SwarmConfig
from swarm.frame_layout import EXACT
from swarm.messages import (
    Fiducial,
    Fiducials,
    Odometry,
    Power,
    SenseFrame,
    SonarScan,
    TaskCommand,
    TaskState,
    Telemetry,
    VelocityCommand,
)

if ACTIONS != ("refuel_R", "refuel_B", "work"):  # the kernels' codes: a refuel's is its resource
    raise ImportError(f"agents.core knows the actions refuel_R, refuel_B, work, not {ACTIONS}")


class ThresholdExchange(Protocol):
    """What changes an agent's thresholds: nothing (random, rl) or the exchange (hybrid).

    ``on_frame`` runs at the tick boundary, before the frame is used (offers received
    during the last tick are applied there); ``on_death`` when the frame shows a death;
    ``share`` once the frame has been answered (the agent's state as of this tick is
    final: peers may be answered from it); ``ask`` after every agent of the host has
    shared its state of the tick (this agent may ask its peers).
    """

    def on_frame(self, core: AgentCore, frame: FrameView) -> None: ...

    def on_death(self, core: AgentCore, frame: FrameView) -> None: ...

    def share(self, core: AgentCore, frame: FrameView) -> None: ...

    def ask(self, core: AgentCore, frame: FrameView) -> None: ...

    def on_new_world(self, core: AgentCore) -> None:
        """The simulator came back: forget the state of ticks that may happen again."""
        ...


class FixedThresholds:
    """random and rl modes: thresholds stay as drawn."""

    def on_frame(self, core: AgentCore, frame: FrameView) -> None:
        return None

    def on_death(self, core: AgentCore, frame: FrameView) -> None:
        return None

    def share(self, core: AgentCore, frame: FrameView) -> None:
        return None

    def ask(self, core: AgentCore, frame: FrameView) -> None:
        return None

    def on_new_world(self, core: AgentCore) -> None:
        return None


@dataclass(slots=True)
class AgentOutput:
    velocity: VelocityCommand
    task: TaskCommand | None  # only when the actuator changes
    telemetry: Telemetry | None  # once per simulated second and at each decision


_kernels_loaded = False


def load_kernels() -> None:
    """Compile the agents' kernels (or load them from numba's cache) once per process,
    with the argument types of a tick, so that no tick pays for it."""
    global _kernels_loaded
    if _kernels_loaded:
        return
    frame = SenseFrame(
        0,
        0.0,
        Odometry(0.0, 1.0, 1.0, 0.0, 0.0, 0.0),
        SonarScan(0.0, (5.0, 0.2)),
        Fiducials(0.0, (Fiducial("task", 4, 1.0, 0.5), Fiducial("robot", -1, 0.5, -0.5))),
        Power(0.0, RESOURCE_TYPES, (1.0, 0.5), (False, True)),
        TaskState(0.0, True, False, 0.0),
        0.0,
        0,
    )
    view = read_frame(frame.encode())
    gains = steer_gains(BehaviorConfig())
    two = np.array([1.0, 0.0])
    for action in range(len(ACTIONS)):
        behave(view.data, action, two, two, gains)
    hot = np.zeros(HOT_SIZE)
    hot[ACTION] = WORK
    agent_tick(view.data, hot, two, two, gains, 1.0, 1.0)
    _kernels_loaded = True


def agent_rng(seed: int, robot: str, stream: str) -> random.Random:
    """An independent, reproducible random stream of one agent (str seeds hash stably)."""
    return random.Random(f"{seed}:{robot}:{stream}")


def initial_thresholds(cfg: SwarmConfig, seed: int, robot: str) -> list[float]:
    """The same draw in every mode for the same seed and robot, so modes compare fairly."""
    rng = agent_rng(seed, robot, "thresholds")
    lo, hi = cfg.learning.threshold_min, cfg.learning.threshold_max
    return [rng.uniform(lo, hi) for _ in range(2)]


class AgentCore:
    def __init__(
        self,
        cfg: SwarmConfig,
        mode: str,
        seed: int,
        robot: str,
        sonars: Sonars,
        exchange: ThresholdExchange | None = None,
        ticks_per_second: int = 10,
        hot: np.ndarray | None = None,
    ) -> None:
        """``hot``: where to keep the hot state (agents.tick_kernel's layout), a row of a
        host's table that agents.tick_kernel.hosted_tick reads for all its agents at once;
        by default an array of the agent's own."""
        if mode not in MODES:
            raise ValueError(f"unknown mode {mode!r}: one of {', '.join(MODES)}")
        load_kernels()
        self.cfg = cfg
        self.mode = mode
        self.sonars = sonars
        self._sonar_cos = np.array(sonars.cos, dtype=np.float64)
        self._sonar_sin = np.array(sonars.sin, dtype=np.float64)
        self._gains = steer_gains(cfg.behavior)
        self.exchange = exchange or FixedThresholds()
        self.exchanging = not isinstance(self.exchange, FixedThresholds)  # else no calls
        self._full = cfg.learning.full_level
        self._timeout = cfg.learning.action_timeout_s - 1e-9
        self.ticks_per_second = ticks_per_second
        # The state that every tick reads and writes, in agent_tick's layout.
        if hot is None:
            hot = np.zeros(HOT_SIZE)
        if hot.shape != (HOT_SIZE,) or hot.dtype != np.float64:
            raise ValueError(f"an agent's hot state is {HOT_SIZE} float64, not {hot.shape}")
        hot[:] = 0.0
        self.hot = hot
        self.thresholds = initial_thresholds(cfg, seed, robot)
        self.learner = QLearner(cfg.learning, agent_rng(seed, robot, "actions"))
        self.expert = ExpertState(cfg.exchange.beta)
        self._action: int | None = None
        self.action = None
        self.deaths = 0
        self.actuator = False
        self.last_reward = 0.0
        self.exchanges = 0  # fusions that changed this agent's thresholds
        self.last_frame = None

    # ---- the hot state -------------------------------------------------------------------

    @property
    def thresholds(self) -> list[float]:
        """The resources' thresholds (a new list: assign one to change them)."""
        return self.hot[THRESHOLDS : THRESHOLDS + 2].tolist()

    def threshold_pair(self) -> tuple[float, float]:
        """The thresholds as a tuple (what a snapshot of the exchange keeps)."""
        low, high = self.hot[THRESHOLDS : THRESHOLDS + 2].tolist()
        return low, high

    @thresholds.setter
    def thresholds(self, values: list[float]) -> None:
        if len(values) != 2:
            raise ValueError(f"an agent has two thresholds, not {len(values)}")
        self.hot[THRESHOLDS : THRESHOLDS + 2] = values

    @property
    def action(self) -> int | None:
        """The running action's code, None before the first decision."""
        return self._action

    @action.setter
    def action(self, action: int | None) -> None:
        self._action = action
        self.hot[ACTION] = NO_ACTION if action is None else action

    @property
    def action_state(self) -> int:
        """The state the running action started in."""
        return int(self.hot[ACTION_STATE])

    @property
    def action_start(self) -> float:
        """The simulated time the running action started at."""
        return float(self.hot[ACTION_START])

    @property
    def counter(self) -> RewardCounter:
        """The counts behind the running action's reward (a copy: changing it changes
        nothing)."""
        hot = self.hot
        return RewardCounter(int(hot[WORKED]), int(hot[BELOW]), bool(hot[REFUELLED]))

    @property
    def actuator(self) -> bool | None:
        """The task actuator as last commanded; None: unknown, say it at the next frame."""
        on = self.hot[ACTUATOR]
        return None if on == UNKNOWN else on != 0.0

    @actuator.setter
    def actuator(self, on: bool | None) -> None:
        self.hot[ACTUATOR] = UNKNOWN if on is None else float(on)

    @property
    def deaths(self) -> int:
        """The robot's deaths as of the last frame."""
        return self._deaths

    @deaths.setter
    def deaths(self, deaths: int) -> None:
        self._deaths = deaths
        self.hot[DEATHS] = deaths if abs(deaths) < EXACT else math.nan

    @property
    def last_frame(self) -> FrameView | None:
        """The last frame answered, None before the first (and after a new world). A
        batched host makes it only when it is read apart from a tick: read it through
        ``AgentHost.cores``, which does."""
        return self._last_frame

    @last_frame.setter
    def last_frame(self, frame: FrameView | None) -> None:
        self._last_frame = frame
        tick = math.nan if frame is None or abs(frame.tick) >= EXACT else frame.tick
        self.hot[LAST_TICK] = tick

    def _forget_turnarounds(self) -> None:
        """Per resource: it has been below its threshold since its last completed refuel;
        a death or a new world forgets it."""
        self.hot[TURNAROUND : TURNAROUND + 2] = 0.0

    def new_world(self) -> None:
        """The simulator came back, resumed from its checkpoint or afresh: keep everything
        learnt, forget the world (the running action, the tick, the actuator's state)."""
        self.last_frame = None
        self.action = None
        self.hot[WORKED : REFUELLED + 1] = 0.0
        self._forget_turnarounds()
        self.actuator = None
        self.exchange.on_new_world(self)

    # ---- decisions -----------------------------------------------------------------------

    def _choose(self, state: int) -> int:
        if self.mode == "random":
            return self.learner.rng.randrange(len(ACTIONS))
        return self.learner.choose(state)

    def on_sense(self, frame: SenseFrame) -> AgentOutput:
        """Answer a decoded frame (tests, notebooks): as :meth:`on_view` answers its view."""
        return self.on_view(view_of(frame))

    def on_view(self, frame: FrameView) -> AgentOutput:
        if self.last_frame is None:
            self.deaths = frame.deaths  # an agent joining an old robot: its deaths are history
        died = frame.deaths > self.deaths
        if died:
            self.deaths = frame.deaths
            self._forget_turnarounds()
            self.expert.value = 0.0  # a newcomer again: e counts since the last restart
            self.exchange.on_death(self, frame)
        if self.exchanging:
            self.exchange.on_frame(self, frame)
        # The state, the step counted for the running action's reward, whether the action
        # has finished (METHOD.md's reading of "the action has finished"), and if it goes
        # on its commands: agent_tick.
        status, state, v, w, actuator = agent_tick(
            frame.data,
            self.hot,
            self._sonar_cos,
            self._sonar_sin,
            self._gains,
            self._full,
            self._timeout,
        )
        return self.conclude(frame, status, state, v, w, actuator, died)

    def conclude(
        self,
        frame: FrameView,
        status: int,
        state: int,
        v: float,
        w: float,
        actuator: bool,
        died: bool = False,
    ) -> AgentOutput:
        """The rest of a tick after agent_tick's answer: the decision if one is due,
        the bookkeeping, the commands and the telemetry (:meth:`on_view`; a host that ran
        agent_tick for all its agents at once calls this for those that decide)."""
        decision = status in (UNDECIDED, FINISHED) or died
        if decision:
            if status != UNDECIDED:
                reward = self.counter.reward(self.cfg.learning)
                if self.mode != "random":
                    self.learner.update(self.action_state, self._action, reward, state)
                self.last_reward = reward
            self.action = self._choose(state)
            self._start(frame, state)
            v, w, actuator = self._behave(frame)
        self.last_frame = frame
        tick = frame.tick
        second = tick % self.ticks_per_second == 0
        if second:
            self._at_second(frame)
        task = None
        if actuator != self.actuator:
            self.actuator = actuator
            task = TaskCommand(tick, actuator)
        telemetry = self.telemetry(frame, decision) if decision or second else None
        return AgentOutput(VelocityCommand(tick, v, w), task, telemetry)

    def report(self, frame: FrameView) -> Telemetry:
        """What :meth:`conclude` adds to a whole second's frame when the action runs on
        (a batched host's, whose kernel answered the rest): the expert state's update,
        and the telemetry."""
        self._at_second(frame)
        return self.telemetry(frame, False)

    def _at_second(self, frame: FrameView) -> None:
        self.expert.update(frame.lifetime, frame.points)

    def _start(self, frame: FrameView, state: int) -> None:
        hot = self.hot
        hot[ACTION_STATE] = state
        hot[ACTION_START] = frame.time
        hot[WORKED : REFUELLED + 1] = 0.0

    # ---- behaviour -----------------------------------------------------------------------

    def _behave(self, frame: FrameView) -> tuple[float, float, bool]:
        """The running action's potential-field behaviour: (v, w, task actuator)."""
        action = self.action if self.action is not None else WORK
        return behave(frame.data, action, self._sonar_cos, self._sonar_sin, self._gains)

    # ---- telemetry -----------------------------------------------------------------------

    def telemetry(
        self,
        frame: FrameView,
        decision: bool,
        final: bool = False,
        at: tuple[int, float] | None = None,
    ) -> Telemetry:
        """The learning state; ``at`` (tick, time) stamps a sample taken after ``frame``."""
        state = state_index(frame.levels, self.thresholds, self.cfg.learning.full_level)
        tick, time = at if at is not None else (frame.tick, frame.time)
        return Telemetry(
            tick,
            time,
            self.mode,
            state,
            ACTIONS[self.action] if self.action is not None else "",
            decision,
            self.last_reward if decision else 0.0,
            tuple(self.thresholds),
            self.expert.value,
            self.learner.epsilon if self.mode != "random" else 1.0,
            self.learner.updates,
            self.learner.flat(),
            self.exchanges,
            final,
            0,
        )

"""The agent's decision core: sense frame in, commands and telemetry out. No I/O.

Like a Gymnasium policy it can run alone (tests, notebooks): feed it
:class:`~swarm.messages.SenseFrame` objects and it answers each with an
:class:`AgentOutput`. The host in :mod:`agents.host` wires it to a transport and feeds it
views of the frames' bytes (:meth:`AgentCore.on_view`, :mod:`agents.frames`), which cost
a fraction of decoded messages; the knowledge exchange (hybrid mode) plugs in through
:class:`ThresholdExchange`.
"""

from __future__ import annotations

import random
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from agents.behavior_kernels import WORK, behave
from agents.behaviors import Sonars, steer_gains
from agents.frames import FrameView, read_frame, view_of
from agents.knowledge import ExpertState
from agents.learning import ACTIONS, MODES, QLearner, RewardCounter, state_index
from swarm.config import RESOURCE_TYPES, BehaviorConfig, SwarmConfig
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
    ) -> None:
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
        self.thresholds = initial_thresholds(cfg, seed, robot)
        self.learner = QLearner(cfg.learning, agent_rng(seed, robot, "actions"))
        self.expert = ExpertState(cfg.exchange.beta)
        self.action: int | None = None
        self.action_state = 0
        self.action_start = 0.0
        self.counter = RewardCounter()
        self.deaths = 0
        self.actuator: bool | None = False  # None: unknown, say it at the next frame
        self.last_reward = 0.0
        self.exchanges = 0  # fusions that changed this agent's thresholds
        self.last_frame: FrameView | None = None
        # Per resource: it has been below its threshold since its last completed refuel.
        self.needs_turnaround = [False, False]

    def new_world(self) -> None:
        """The simulator came back, resumed from its checkpoint or afresh: keep everything
        learnt, forget the world (the running action, the tick, the actuator's state)."""
        self.last_frame = None
        self.action = None
        self.counter = RewardCounter()
        self.needs_turnaround = [False, False]
        self.actuator = None
        self.exchange.on_new_world(self)

    # ---- decisions -----------------------------------------------------------------------

    def _choose(self, state: int) -> int:
        if self.mode == "random":
            return self.learner.rng.randrange(len(ACTIONS))
        return self.learner.choose(state)

    def _finished(self, frame: FrameView, state: int) -> bool:
        """The action has finished: the state changed, its refuel reached full_level, or it
        timed out (METHOD.md's reading of "the action has finished")."""
        if state != self.action_state:
            return True
        if frame.time - self.action_start >= self._timeout:
            return True
        action = self.action
        if action is not None and action != WORK:  # a refuel: of resource ``action``
            return frame.levels[action] >= self._full
        return False

    def _track_step(self, frame: FrameView) -> None:
        """Count this step for the reward of the running action.

        A refuel counts as completed (c_t) when it "turned a resource around": the level had
        fallen below its threshold and a refill brought it back to full_level. Topping up a
        level that never ran low earns nothing, or an agent could farm c_t by stepping on
        and off a station.
        """
        below = False
        full = self._full
        turnaround = self.needs_turnaround
        for k in (0, 1):
            x = frame.levels[k]
            if x < self.thresholds[k]:
                below = True
                turnaround[k] = True
            elif x >= full and turnaround[k] and frame.refilling[k]:
                turnaround[k] = False
                self.counter.refuel_completed = True
        self.counter.add_step(frame.working, below)

    def on_sense(self, frame: SenseFrame) -> AgentOutput:
        """Answer a decoded frame (tests, notebooks): as :meth:`on_view` answers its view."""
        return self.on_view(view_of(frame))

    def on_view(self, frame: FrameView) -> AgentOutput:
        if self.last_frame is None:
            self.deaths = frame.deaths  # an agent joining an old robot: its deaths are history
        died = frame.deaths > self.deaths
        if died:
            self.deaths = frame.deaths
            self.needs_turnaround = [False, False]
            self.expert.value = 0.0  # a newcomer again: e counts since the last restart
            self.exchange.on_death(self, frame)
        if self.exchanging:
            self.exchange.on_frame(self, frame)
        state = state_index(frame.levels, self.thresholds, self._full)
        decision = False
        if self.action is None:
            self.action = self._choose(state)
            self._start(frame, state)
            decision = True
        else:
            self._track_step(frame)
            if died or self._finished(frame, state):
                reward = self.counter.reward(self.cfg.learning)
                if self.mode != "random":
                    self.learner.update(self.action_state, self.action, reward, state)
                self.last_reward = reward
                self.action = self._choose(state)
                self._start(frame, state)
                decision = True
        self.last_frame = frame
        tick = frame.tick
        second = tick % self.ticks_per_second == 0
        if second:
            self.expert.update(frame.lifetime, frame.points)
        v, w, actuator = self._behave(frame)
        task = None
        if actuator != self.actuator:
            self.actuator = actuator
            task = TaskCommand(tick, actuator)
        telemetry = self.telemetry(frame, decision) if decision or second else None
        return AgentOutput(VelocityCommand(tick, v, w), task, telemetry)

    def _start(self, frame: FrameView, state: int) -> None:
        self.action_state = state
        self.action_start = frame.time
        self.counter = RewardCounter()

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

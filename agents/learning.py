"""The individual learning level (ILL): states, rewards, Q-learning. Pure, no I/O."""

from __future__ import annotations

import random
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import chain

from swarm.config import LearningConfig

MODES = ("random", "rl", "hybrid")  # here, not in agents.core: the CLI checks a mode without numba
ACTIONS: tuple[str, ...] = ("refuel_R", "refuel_B", "work")
N_LEVEL_STATES = 3
N_STATES = N_LEVEL_STATES * N_LEVEL_STATES


def discretise(level: float, threshold: float, full_level: float) -> int:
    """0 "go and refuel now" below the threshold, 2 "refuel may stop" at or above
    full_level, 1 "OK" otherwise. full_level wins when a threshold exceeds it."""
    if level >= full_level:
        return 2
    if level < threshold:
        return 0
    return 1


def state_index(levels: Sequence[float], thresholds: Sequence[float], full_level: float) -> int:
    """The robot's state (s_R, s_B) as one index s_R * 3 + s_B in 0..8."""
    r, b = levels[0], levels[1]  # discretise(), inline: every agent calls this every tick
    s_r = 2 if r >= full_level else (0 if r < thresholds[0] else 1)
    s_b = 2 if b >= full_level else (0 if b < thresholds[1] else 1)
    return s_r * N_LEVEL_STATES + s_b


def epsilon(cfg: LearningConfig, updates: int) -> float:
    """Exploration probability 0.3 * 0.999^u (METHOD.md's reading of the paper)."""
    return cfg.epsilon0 * cfg.epsilon_decay**updates


@dataclass
class RewardCounter:
    """The counts behind the reward of one action: r = 0.01 (c_w - c_b) + 5 c_t."""

    working_steps: int = 0
    below_steps: int = 0
    refuel_completed: bool = False

    def add_step(self, working: bool, below_threshold: bool) -> None:
        self.working_steps += working
        self.below_steps += below_threshold

    def reward(self, cfg: LearningConfig) -> float:
        r = cfg.reward_work * self.working_steps - cfg.reward_below * self.below_steps
        return r + (cfg.reward_refuel if self.refuel_completed else 0.0)


class QLearner:
    """One-step Q-learning with alpha = 1/n(s, a) and epsilon-greedy choice."""

    def __init__(self, cfg: LearningConfig, rng: random.Random) -> None:
        self.cfg = cfg
        self.rng = rng
        self.q = [[0.0] * len(ACTIONS) for _ in range(N_STATES)]
        self.visits = [[0] * len(ACTIONS) for _ in range(N_STATES)]
        self.updates = 0

    @property
    def epsilon(self) -> float:
        return epsilon(self.cfg, self.updates)

    def greedy(self, state: int) -> int:
        """The best action; ties go to a random one of the best."""
        row = self.q[state]
        best = max(row)
        choices = [a for a, value in enumerate(row) if value == best]
        return choices[0] if len(choices) == 1 else self.rng.choice(choices)

    def choose(self, state: int) -> int:
        if self.rng.random() < self.epsilon:
            return self.rng.randrange(len(ACTIONS))
        return self.greedy(state)

    def update(self, state: int, action: int, reward: float, next_state: int) -> None:
        self.visits[state][action] += 1
        alpha = 1.0 / self.visits[state][action]
        target = reward + self.cfg.gamma * max(self.q[next_state])
        self.q[state][action] += alpha * (target - self.q[state][action])
        self.updates += 1

    def flat(self) -> tuple[float, ...]:
        return tuple(chain.from_iterable(self.q))

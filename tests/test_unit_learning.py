"""Unit tests of the individual learning level: states, rewards, Q-learning, decisions."""

from __future__ import annotations

import random
from collections import Counter

import pytest

from agents.behaviors import Sonars
from agents.core import AgentCore, initial_thresholds
from agents.learning import (
    ACTIONS,
    N_STATES,
    QLearner,
    RewardCounter,
    discretise,
    epsilon,
    state_index,
)
from simulator.engine import Engine
from swarm.config import LearningConfig, load_config
from swarm.messages import (
    Fiducials,
    Odometry,
    Power,
    SenseFrame,
    SonarScan,
    TaskState,
)

CFG = load_config("paper")
LC = CFG.learning
SONARS = Sonars.from_geometry(Engine(load_config("paper").world, 1).sonar_geometry())
THRESHOLDS = [0.5, 0.5]
OK = (0.8, 0.8)  # both levels "OK" with thresholds 0.5: state 1 * 3 + 1 = 4


def frame(
    tick: int,
    levels=OK,
    refilling=(False, False),
    working: bool = False,
    deaths: int = 0,
) -> SenseFrame:
    t = tick / 10
    return SenseFrame(
        tick,
        t,
        Odometry(t, 4.0, 3.0, 0.0, 0.0, 0.0),
        SonarScan(t, (5.0,) * 8),
        Fiducials(t, ()),
        Power(t, ("R", "B"), tuple(levels), tuple(refilling)),
        TaskState(t, working, working, 0.0),
        t,
        deaths,
    )


def core(mode: str = "rl", seed: int = 1, robot: str = "r0") -> AgentCore:
    agent = AgentCore(CFG, mode, seed, robot, SONARS)
    agent.thresholds = list(THRESHOLDS)
    return agent


# ---- states ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("level", "threshold", "expected"),
    [
        (0.0, 0.3, 0),
        (0.2999, 0.3, 0),
        (0.3, 0.3, 1),
        (0.5, 0.3, 1),
        (0.9499, 0.3, 1),
        (0.95, 0.3, 2),
        (1.0, 0.3, 2),
        (0.96, 0.97, 2),  # full_level wins over a threshold above it
        (0.9, 0.97, 0),
        (0.0, 0.0, 1),
    ],
)
def test_discretise(level, threshold, expected):
    assert discretise(level, threshold, 0.95) == expected


def test_state_index_is_row_major():
    t = (0.5, 0.4)
    assert state_index((0.1, 0.1), t, 0.95) == 0
    assert state_index((0.1, 0.45), t, 0.95) == 1
    assert state_index((0.1, 0.96), t, 0.95) == 2
    assert state_index((0.6, 0.1), t, 0.95) == 3
    assert state_index((0.6, 0.6), t, 0.95) == 4
    assert state_index((0.96, 0.1), t, 0.95) == 6
    assert state_index((0.97, 0.99), t, 0.95) == 8
    seen = {state_index((r, b), t, 0.95) for r in (0.1, 0.6, 0.96) for b in (0.1, 0.6, 0.96)}
    assert seen == set(range(N_STATES))


def test_state_index_is_each_levels_discretisation():
    """state_index inlines discretise (every agent calls it every tick): the same at and
    around every edge, a threshold above full_level included."""
    edges = (0.0, 0.3, 0.5, 0.95, 0.97, 1.0)
    values = sorted({x + d for x in edges for d in (-1e-12, 0.0, 1e-12)})
    for th in ((0.3, 0.5), (0.97, 0.3), (0.95, 0.95)):
        for r in values:
            for b in values:
                expected = discretise(r, th[0], 0.95) * 3 + discretise(b, th[1], 0.95)
                assert state_index((r, b), th, 0.95) == expected


# ---- rewards and epsilon -----------------------------------------------------------------------


def test_reward_counter():
    counter = RewardCounter()
    assert counter.reward(LC) == 0.0
    for _ in range(7):
        counter.add_step(working=True, below_threshold=False)
    for _ in range(3):
        counter.add_step(working=False, below_threshold=True)
    counter.add_step(working=True, below_threshold=True)
    assert (counter.working_steps, counter.below_steps) == (8, 4)
    assert counter.reward(LC) == pytest.approx(0.01 * (8 - 4))
    counter.refuel_completed = True
    assert counter.reward(LC) == pytest.approx(0.01 * (8 - 4) + 5.0)


def test_reward_negative_when_below_threshold():
    counter = RewardCounter()
    for _ in range(25):
        counter.add_step(False, True)
    assert counter.reward(LC) == pytest.approx(-0.25)


@pytest.mark.parametrize("u", [0, 1, 10, 500, 3000])
def test_epsilon_decay(u):
    assert epsilon(LC, u) == pytest.approx(0.3 * 0.999**u)
    learner = QLearner(LC, random.Random(0))
    learner.updates = u
    assert learner.epsilon == pytest.approx(0.3 * 0.999**u)


def test_epsilon_falls_with_updates():
    learner = QLearner(LC, random.Random(0))
    assert learner.epsilon == pytest.approx(0.3)
    learner.update(0, 0, 1.0, 1)
    learner.update(0, 0, 1.0, 1)
    assert learner.updates == 2
    assert learner.epsilon == pytest.approx(0.3 * 0.999**2)


# ---- Q-learning ------------------------------------------------------------------------------


def test_q_update_alpha_one_over_n_by_hand():
    learner = QLearner(LC, random.Random(0))
    assert learner.flat() == (0.0,) * 27
    # first visit of (0, 1): alpha = 1, target = 2 + 0.1 * max Q(3) = 2
    learner.update(0, 1, 2.0, 3)
    assert learner.q[0][1] == pytest.approx(2.0)
    # make Q(3) non-zero: Q(3, 0) = 1 + 0.1 * max Q(5) = 1
    learner.update(3, 0, 1.0, 5)
    assert learner.q[3][0] == pytest.approx(1.0)
    # second visit of (0, 1): alpha = 1/2, target = 4 + 0.1 * 1 = 4.1
    learner.update(0, 1, 4.0, 3)
    assert learner.q[0][1] == pytest.approx(2.0 + 0.5 * (4.1 - 2.0), rel=1e-12)
    assert learner.q[0][1] == pytest.approx(3.05, rel=1e-12)
    # third visit: alpha = 1/3, target = -1 + 0.1 * 1 = -0.9
    learner.update(0, 1, -1.0, 3)
    assert learner.q[0][1] == pytest.approx(3.05 + (-0.9 - 3.05) / 3, rel=1e-12)
    assert learner.visits[0][1] == 3
    assert learner.visits[3][0] == 1
    assert learner.updates == 4
    flat = learner.flat()
    assert flat[1] == learner.q[0][1] and flat[9] == learner.q[3][0]
    assert sum(1 for v in flat if v != 0.0) == 2


def test_q_update_uses_max_of_next_state():
    learner = QLearner(LC, random.Random(0))
    learner.q[7] = [0.5, -2.0, 3.0]
    learner.update(4, 2, 1.0, 7)
    assert learner.q[4][2] == pytest.approx(1.0 + 0.1 * 3.0)


def test_q_update_self_loop():
    learner = QLearner(LC, random.Random(0))
    learner.update(2, 0, 1.0, 2)  # Q = 1
    learner.update(2, 0, 1.0, 2)  # Q = 1 + 1/2 * (1 + 0.1 * 1 - 1) = 1.05
    assert learner.q[2][0] == pytest.approx(1.05)


def test_greedy_picks_best_and_breaks_ties_randomly():
    learner = QLearner(LC, random.Random(3))
    learner.q[0] = [0.0, 1.0, 0.5]
    assert {learner.greedy(0) for _ in range(50)} == {1}
    learner.q[1] = [2.0, 0.0, 2.0]
    picks = Counter(learner.greedy(1) for _ in range(2000))
    assert set(picks) == {0, 2}
    assert 800 < picks[0] < 1200


@pytest.mark.parametrize("updates", [0, 1000])
def test_choose_is_epsilon_greedy(updates):
    learner = QLearner(LC, random.Random(12345))
    learner.q[5] = [0.0, 1.0, -1.0]
    learner.updates = updates
    eps = 0.3 * 0.999**updates
    n = 30_000
    picks = Counter(learner.choose(5) for _ in range(n))
    assert picks[1] / n == pytest.approx(1 - eps + eps / 3, abs=0.015)
    assert picks[0] / n == pytest.approx(eps / 3, abs=0.015)
    assert picks[2] / n == pytest.approx(eps / 3, abs=0.015)


def test_choose_never_explores_with_epsilon_zero():
    cfg = LearningConfig(epsilon0=0.0)
    learner = QLearner(cfg, random.Random(1))
    learner.q[0] = [0.0, 0.0, 0.1]
    assert {learner.choose(0) for _ in range(500)} == {2}


def test_choose_is_reproducible_with_seed():
    a = QLearner(LC, random.Random(99))
    b = QLearner(LC, random.Random(99))
    assert [a.choose(4) for _ in range(200)] == [b.choose(4) for _ in range(200)]


# ---- thresholds ------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 42, 2024])
@pytest.mark.parametrize("robot", ["r0", "r1", "r7"])
def test_initial_thresholds_same_in_every_mode(seed, robot):
    expected = initial_thresholds(CFG, seed, robot)
    assert len(expected) == 2
    assert all(0.1 <= t <= 0.9 for t in expected)
    for mode in ("random", "rl", "hybrid"):
        agent = AgentCore(CFG, mode, seed, robot, SONARS)
        assert agent.thresholds == expected


def test_initial_thresholds_differ_between_robots_and_seeds():
    draws = {tuple(initial_thresholds(CFG, s, r)) for s in range(5) for r in ("r0", "r1")}
    assert len(draws) == 10
    assert initial_thresholds(CFG, 3, "r1") == initial_thresholds(CFG, 3, "r1")


def test_initial_thresholds_cover_range():
    values = [t for s in range(200) for t in initial_thresholds(CFG, s, "r0")]
    assert min(values) >= 0.1 and max(values) <= 0.9
    assert min(values) < 0.2 and max(values) > 0.8


def test_unknown_mode_rejected():
    with pytest.raises(ValueError, match="unknown mode"):
        AgentCore(CFG, "greedy", 0, "r0", SONARS)


# ---- AgentCore decisions --------------------------------------------------------------------


def test_first_frame_is_a_decision_without_update():
    agent = core()
    out = agent.on_sense(frame(0))
    assert agent.action is not None
    assert agent.action_state == 4
    assert agent.learner.updates == 0
    assert out.telemetry is not None and out.telemetry.decision
    assert out.telemetry.action == ACTIONS[agent.action]


def test_action_finishes_on_state_change():
    agent = core()
    agent.on_sense(frame(0))
    for tick in range(1, 30):
        out = agent.on_sense(frame(tick))
        assert agent.learner.updates == 0
        assert out.telemetry is None or not out.telemetry.decision
    action = agent.action
    out = agent.on_sense(frame(30, levels=(0.4, 0.8)))  # R falls below its threshold
    assert agent.learner.updates == 1
    assert out.telemetry is not None and out.telemetry.decision
    # one step below the threshold during the action: r = -0.01, into Q(4, action)
    assert agent.last_reward == pytest.approx(-0.01)
    assert out.telemetry.reward == pytest.approx(-0.01)
    assert agent.learner.q[4][action] == pytest.approx(-0.01)
    assert agent.action_state == 1  # the new action starts in state (0, 1)
    assert agent.action_start == pytest.approx(3.0)


def test_reward_counts_working_and_below_steps():
    agent = core()
    agent.on_sense(frame(0))
    for tick in range(1, 10):
        agent.on_sense(frame(tick, working=True))
    action = agent.action
    agent.on_sense(frame(10, levels=(0.8, 0.3)))  # B below: state (1, 0) = 3
    # c_w = 9 working steps, c_b = 1 step below: r = 0.01 * (9 - 1)
    assert agent.last_reward == pytest.approx(0.08)
    assert agent.learner.q[4][action] == pytest.approx(0.08)


def test_action_finishes_on_timeout():
    agent = core()
    agent.on_sense(frame(0))
    # in state (1, 1) no action can reach its goal: only the 60 s timeout ends it
    for tick in range(1, 600):
        agent.on_sense(frame(tick))
        assert agent.learner.updates == 0, f"decision at tick {tick}"
    out = agent.on_sense(frame(600))
    assert agent.learner.updates == 1
    assert out.telemetry.decision
    assert agent.action_start == pytest.approx(60.0)
    for tick in range(601, 1200):
        agent.on_sense(frame(tick))
    assert agent.learner.updates == 1
    agent.on_sense(frame(1200))
    assert agent.learner.updates == 2


def test_action_finishes_on_death():
    agent = core()
    agent.on_sense(frame(0))
    agent.on_sense(frame(1))
    state_before = agent.action_state
    # The same levels as before: only the death can end the action.
    out = agent.on_sense(frame(2, deaths=1))
    assert agent.action_state == state_before
    assert agent.learner.updates == 1
    assert out.telemetry.decision
    assert agent.deaths == 1


def _drive_refuel(agent: AgentCore, levels_seq) -> list[tuple[int, int, float]]:
    """Feed R levels (refilling) and return (state, action, Q after) of each update."""
    updates = []
    agent.on_sense(frame(0))
    for k, (r, refilling) in enumerate(levels_seq, start=1):
        state, action, n = agent.action_state, agent.action, agent.learner.updates
        q_before = agent.learner.q[state][action]
        visits = agent.learner.visits[state][action]
        agent.on_sense(frame(k, levels=(r, 0.8), refilling=(refilling, False)))
        if agent.learner.updates > n:
            updates.append((state, action, q_before, visits, agent.last_reward))
    return updates


def test_refuel_turnaround_earns_refuel_reward():
    agent = core()
    seq = [(0.45, False), (0.48, True), (0.7, True), (0.9, True), (0.96, True)]
    updates = _drive_refuel(agent, seq)
    # decisions: 0.45 (state 4 -> 1), 0.7 (1 -> 4), 0.96 (4 -> 7)
    assert len(updates) == 3
    rewards = [u[4] for u in updates]
    # each of the first two actions saw one step below the threshold (0.45, then 0.48)
    assert rewards[0] == pytest.approx(-0.01)
    assert rewards[1] == pytest.approx(-0.01)
    # the refuel brought R from below its threshold to 0.96 while refilling: +5
    assert rewards[2] == pytest.approx(5.0)
    state, action, q_before, visits, reward = updates[2]
    assert state == 4
    expected = q_before + (reward + 0.1 * max(agent.learner.q[7]) - q_before) / (visits + 1)
    assert agent.learner.q[state][action] == pytest.approx(expected)
    assert agent.learner.q[state][action] > 2.0


def test_top_up_without_turnaround_earns_nothing():
    agent = core()
    seq = [(0.7, True), (0.8, True), (0.9, True), (0.96, True)]
    updates = _drive_refuel(agent, seq)
    assert len(updates) == 1  # state 4 -> 7 at 0.96
    assert updates[0][4] == pytest.approx(0.0)
    assert max(agent.learner.flat()) == pytest.approx(0.0)


def test_turnaround_is_forgotten_on_death():
    agent = core()
    agent.on_sense(frame(0))
    agent.on_sense(frame(1, levels=(0.4, 0.8)))  # R ran low
    agent.on_sense(frame(2, levels=(1.0, 1.0), deaths=1))  # died and restarted full
    agent.on_sense(frame(3, levels=(0.9, 1.0)))  # state (1, 2)
    n = agent.learner.updates
    agent.on_sense(frame(4, levels=(0.96, 1.0), refilling=(True, False)))  # state (2, 2)
    assert agent.learner.updates == n + 1
    assert agent.last_reward == pytest.approx(0.0)


def test_random_mode_never_updates_q():
    agent = core("random")
    agent.on_sense(frame(0))
    decisions = 0
    tick = 0
    for k in range(40):
        levels = (0.3, 0.8) if k % 2 == 0 else OK  # the state changes every 6 frames
        for _ in range(6):
            tick += 1
            out = agent.on_sense(frame(tick, levels=levels))
            decisions += bool(out.telemetry and out.telemetry.decision)
    assert decisions == 40
    assert agent.learner.updates == 0
    assert agent.learner.flat() == (0.0,) * 27
    assert all(v == 0 for row in agent.learner.visits for v in row)
    assert out.telemetry.epsilon == 1.0
    # the actions are random, not stuck on one
    assert len({agent._choose(4) for _ in range(100)}) == 3


def test_rl_and_random_with_same_seed_share_thresholds_but_not_updates():
    rl = AgentCore(CFG, "rl", 5, "r2", SONARS)
    rnd = AgentCore(CFG, "random", 5, "r2", SONARS)
    assert rl.thresholds == rnd.thresholds
    for agent in (rl, rnd):
        agent.thresholds = list(THRESHOLDS)
        agent.on_sense(frame(0))
        agent.on_sense(frame(1, levels=(0.3, 0.8)))
    assert rl.learner.updates == 1
    assert rnd.learner.updates == 0

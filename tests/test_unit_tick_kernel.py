"""agents.tick_kernel against a plain Python reading of an agent's tick (the one that
agents.core ran before the kernel): the state, the step's counts, whether the action has
finished, and the running action's commands."""

from __future__ import annotations

import random

import numpy as np
import pytest

from agents import tick_kernel as tk
from agents.behavior_kernels import WORK, behave
from agents.behaviors import Sonars, steer_gains
from agents.frames import view_of
from agents.learning import state_index
from simulator.engine import Engine
from swarm.config import load_config
from swarm.frame_layout import LEVELS, TIME
from swarm.messages import Fiducial, Fiducials, Odometry, Power, SenseFrame, SonarScan, TaskState

CFG = load_config("paper")
FULL = CFG.learning.full_level
TIMEOUT = CFG.learning.action_timeout_s - 1e-9
SONARS = Sonars.from_geometry(Engine(CFG.world, 1).sonar_geometry())
COS, SIN = np.array(SONARS.cos), np.array(SONARS.sin)
GAINS = steer_gains(CFG.behavior)


def python_tick(levels, refilling, working, time, hot):
    """The reference: (status, state, the hot state after), on a copy of ``hot``."""
    hot = hot.copy()
    thresholds = hot[tk.THRESHOLDS : tk.THRESHOLDS + 2].tolist()
    state = state_index(levels, thresholds, FULL)
    action = int(hot[tk.ACTION])
    if action < 0:
        return tk.UNDECIDED, state, hot
    below = False
    for k in (0, 1):
        if levels[k] < thresholds[k]:
            below = True
            hot[tk.TURNAROUND + k] = 1.0
        elif levels[k] >= FULL and hot[tk.TURNAROUND + k] and refilling[k]:
            hot[tk.TURNAROUND + k] = 0.0
            hot[tk.REFUELLED] = 1.0
    hot[tk.WORKED] += working
    hot[tk.BELOW] += below
    finished = (
        state != hot[tk.ACTION_STATE]
        or time - hot[tk.ACTION_START] >= TIMEOUT
        or (action != WORK and levels[action] >= FULL)
    )
    return (tk.FINISHED if finished else tk.RUNNING), state, hot


def random_case(rng: random.Random) -> tuple[SenseFrame, np.ndarray]:
    def level() -> float:  # often at the edges that the comparisons turn on
        return rng.choice([0.3, 0.5, FULL, 1.0, rng.random()])

    levels = (level(), level())
    refilling = (rng.random() < 0.5, rng.random() < 0.5)
    working = rng.random() < 0.5
    time = rng.choice([60.0, 120.0, rng.uniform(0, 200)])
    detections = tuple(
        Fiducial(rng.choice(["station_R", "station_B", "task", "robot"]), i, 0.5 + i, 0.3 * i)
        for i in range(rng.randrange(4))
    )
    frame = SenseFrame(
        rng.randrange(10_000),
        time,
        Odometry(time, 4.0, 3.0, 0.1, 0.0, 0.0),
        SonarScan(time, tuple(rng.uniform(0.1, 5.0) for _ in SONARS.cos)),
        Fiducials(time, detections),
        Power(time, ("R", "B"), levels, refilling),
        TaskState(time, rng.random() < 0.5, working, 0.0),
        time,
        0,
    )
    hot = np.zeros(tk.HOT_SIZE)
    hot[tk.THRESHOLDS : tk.THRESHOLDS + 2] = (rng.choice([0.5, rng.random()]), rng.random())
    hot[tk.TURNAROUND : tk.TURNAROUND + 2] = (rng.random() < 0.5, rng.random() < 0.5)
    hot[tk.WORKED], hot[tk.BELOW] = rng.randrange(100), rng.randrange(100)
    hot[tk.REFUELLED] = rng.random() < 0.3
    hot[tk.ACTION] = rng.choice([tk.NO_ACTION, 0.0, 1.0, 2.0])
    hot[tk.ACTION_STATE] = rng.randrange(9)
    hot[tk.ACTION_START] = rng.choice([0.0, time - 60.0, rng.uniform(0, time)])
    return frame, hot


@pytest.mark.parametrize("seed", range(4))
def test_agent_tick_is_the_python_reading(seed):
    rng = random.Random(seed)
    seen = set()
    for _ in range(500):
        frame, hot = random_case(rng)
        view = view_of(frame)
        expected_status, expected_state, expected_hot = python_tick(
            view.levels, view.refilling, view.working, view.time, hot
        )
        status, state, v, w, actuator = tk.agent_tick(
            view.data, hot, COS, SIN, GAINS, FULL, TIMEOUT
        )
        assert (status, state) == (expected_status, expected_state)
        assert hot.tolist() == expected_hot.tolist()
        if status == tk.RUNNING:
            assert (v, w, actuator) == behave(view.data, int(hot[tk.ACTION]), COS, SIN, GAINS)
        else:
            assert (v, w, actuator) == (0.0, 0.0, False)
        seen.add(status)
    assert seen == {tk.RUNNING, tk.UNDECIDED, tk.FINISHED}


def test_a_refuel_finishes_when_its_level_is_full():
    frame, hot = random_case(random.Random(0))
    data = view_of(frame).data
    data[LEVELS], data[LEVELS + 1] = FULL, 0.8  # R full, B not
    hot[tk.THRESHOLDS : tk.THRESHOLDS + 2] = (0.3, 0.3)
    hot[tk.ACTION_STATE] = state_index((FULL, 0.8), [0.3, 0.3], FULL)  # the same state
    hot[tk.ACTION_START] = data[TIME]  # and no timeout: only a full level can end it
    statuses = []
    for action in (0, 1, WORK):
        hot[tk.ACTION] = action
        statuses.append(tk.agent_tick(data, hot.copy(), COS, SIN, GAINS, FULL, TIMEOUT)[0])
    assert statuses == [tk.FINISHED, tk.RUNNING, tk.RUNNING]

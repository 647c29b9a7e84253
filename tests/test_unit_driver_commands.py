"""simulator.driver: a command batch sets the same targets as the robots' own commands,
whether it is applied one by one (a few robots) or with numpy (many), and a bad entry
is a counted drop."""

from __future__ import annotations

import numpy as np
import pytest

from simulator.driver import SMALL_BATCH, SimDriver, SimOptions
from swarm.config import load_config
from swarm.inbox import Inbound
from swarm.keys import WorldKeys
from swarm.messages import CommandBatch, TaskCommand, VelocityCommand

KEYS = WorldKeys("cmds")


def driver(robots: int) -> SimDriver:
    return SimDriver(load_config("paper", robots=robots), SimOptions("cmds"))


def commands(robots: int) -> tuple[list[float], list[float], list[int]]:
    rng = np.random.default_rng(robots)
    v = rng.uniform(-2.0, 2.0, robots).tolist()  # beyond the limits too: both clip
    w = rng.uniform(-4.0, 4.0, robots).tolist()
    return v, w, rng.integers(-1, 2, robots).tolist()


@pytest.mark.parametrize("robots", [3, SMALL_BATCH, SMALL_BATCH + 1, 30])
def test_a_batch_sets_what_the_single_commands_set(robots: int) -> None:
    batched, single = driver(robots), driver(robots)
    names = batched.engine.names
    v, w, task = commands(robots)
    tick = batched.engine.tick
    payload = CommandBatch(tick, names, tuple(v), tuple(w), tuple(task)).encode()
    answered = batched._handle(Inbound("batch", KEYS.cmd_batch("h"), payload, True))
    assert answered == names
    for name, vi, wi, ti in zip(names, v, w, task):
        rk = KEYS.robot(name)
        if ti >= 0:
            on = TaskCommand(tick, ti == 1).encode()
            single._handle(Inbound("cmd", rk.cmd_task, on, True))
        cmd = VelocityCommand(tick, vi, wi).encode()
        assert single._handle(Inbound("cmd", rk.cmd_vel, cmd, True)) == (name,)
    a, b = batched.engine, single.engine
    assert a.target.tobytes() == b.target.tobytes()
    assert a.last_command.tobytes() == b.last_command.tobytes()
    assert a.actuator.tobytes() == b.actuator.tobytes()
    assert np.abs(batched.engine.target[:, 0]).max() <= batched.engine.model.max_v


def test_an_unknown_robot_in_a_batch_is_dropped_and_the_others_apply() -> None:
    sim = driver(3)
    payload = CommandBatch(sim.engine.tick, ("r1", "ghost"), (0.2, 0.1), (0.1, 0.0), (1, -1))
    answered = sim._handle(Inbound("batch", KEYS.cmd_batch("h"), payload.encode(), True))
    assert answered == ("r1",)
    assert sim.drops.as_dict() == {"unknown robot": 1}
    assert tuple(sim.engine.target[1]) == (0.2, 0.1) and sim.engine.actuator[1]
    assert tuple(sim.engine.target[0]) == (0.0, 0.0)


def test_in_process_the_simulator_takes_the_command_a_sample_carries() -> None:
    sim = driver(3)
    tick = sim.engine.tick
    key = KEYS.robot("r2").cmd_vel
    carried = VelocityCommand(tick, 0.25, -0.5)
    # The bytes say otherwise: the carried command is what the simulator takes.
    other = VelocityCommand(tick, 0.1, 0.1).encode()
    assert sim._handle(Inbound("cmd", key, other, True, carried)) == ("r2",)
    assert tuple(sim.engine.target[2]) == (0.25, -0.5)
    # Anything else carried is no command: the bytes are read.
    assert sim._handle(Inbound("cmd", key, other, True, (tick, 0.3, 0.3))) == ("r2",)
    assert tuple(sim.engine.target[2]) == (0.1, 0.1)
    assert sim.drops.total == 0

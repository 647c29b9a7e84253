"""simulator.engine's lives: their counts are rows of one array that the resource step
counts and the frames read; a world checkpoint brings them back linked to that array,
and so does a checkpoint written when each Life kept its own counts."""

from __future__ import annotations

import numpy as np

from simulator.checkpoint import load_engine, save_engine
from simulator.engine import Engine, Life
from swarm.config import load_config

CFG = load_config("paper", robots=3).world


def stepped(ticks: int) -> Engine:
    engine = Engine(CFG, 4)
    everyone = np.arange(3)
    for _ in range(ticks):
        engine.commands(everyone, np.full(3, 0.3), np.full(3, 0.2))
        engine.actuator[:] = True  # whoever is in the task area works
        engine.step()
    return engine


def test_the_lives_are_counted_step_by_step():
    engine = stepped(0)
    working_steps = np.zeros(3, dtype=np.int64)
    for _ in range(200):
        engine.actuator[:] = True
        engine.step()
        working_steps += engine.last_step.working
    for i, life in enumerate(engine.lives):
        assert life.deaths == 0 and life.life_steps == 200  # 20 s: nobody died yet
        assert np.shares_memory(life.counts, engine.life_counts[i])
        assert life.total_work_steps == working_steps[i]
        assert type(life.lifetime) is float and type(life.deaths) is int
    status = engine.status(0)
    assert status.lifetime == engine.lives[0].life_steps * CFG.dt


def test_a_checkpoint_brings_the_lives_back_linked(tmp_path):
    engine = stepped(600)
    assert sum(life.deaths for life in engine.lives) >= 1  # a death reset some counts
    save_engine(engine, tmp_path / "world.ckpt", 4)
    restored = load_engine(tmp_path / "world.ckpt", CFG, 4)
    assert restored.life_counts.tolist() == engine.life_counts.tolist()
    for _ in range(50):
        engine.step()
        restored.step()
    for i, life in enumerate(restored.lives):
        assert np.shares_memory(life.counts, restored.life_counts)  # a row of it, not a copy
        assert life.life_steps == engine.lives[i].life_steps
        assert life.lives == engine.lives[i].lives
    assert restored.status(1) == engine.status(1)


def test_a_checkpoint_of_lives_that_kept_their_own_counts_is_read():
    engine = stepped(300)
    state = engine.state()
    expected = state.pop("life_counts").copy()
    old_lives = []
    for life in engine.lives:  # as the dataclass of before pickled them
        old = Life.__new__(Life)
        old.__dict__.update(
            dt=life.dt,
            points_per_step=life.points_per_step,
            life_steps=life.life_steps,
            work_steps=life.work_steps,
            total_work_steps=life.total_work_steps,
            deaths=life.deaths,
            lives=list(life.lives),
        )
        old_lives.append(old)
    state["lives"] = old_lives
    restored = Engine.from_state(state)
    assert restored.life_counts.tolist() == expected.tolist()
    restored.step()
    assert [life.life_steps for life in restored.lives] == restored.life_counts[:, 0].tolist()


def test_every_status_is_read_from_the_lives_and_the_arrays():
    """Engine.statuses reads each array once; the numbers are each robot's own, as its
    Life and the engine's arrays give them, with the Python types of a message."""
    engine = stepped(600)
    engine.last_command[2] = engine.time - 5.0  # one robot left uncommanded
    # Nobody reached the task area: a distinct count in every cell.
    engine.life_counts[:] = np.arange(1, engine.life_counts.size + 1).reshape(3, -1) * 7
    for i, status in enumerate(engine.statuses()):
        life = engine.lives[i]
        assert (status.lifetime, status.task_points) == (life.lifetime, life.points)
        assert (status.deaths, status.total_task_points) == (life.deaths, life.total_points)
        assert (status.x, status.y) == (float(engine.pos[i, 0]), float(engine.pos[i, 1]))
        assert -np.pi <= status.yaw < np.pi
        assert np.isclose(np.cos(status.yaw), np.cos(engine.yaw[i]))
        assert status.levels == tuple(float(v) for v in engine.resources.levels[i])
        assert status.commanded is (i != 2)
        assert status.time == engine.time and status.alive is True
        fields = (status.lifetime, status.x, status.yaw, *status.levels)
        assert all(type(value) is float for value in fields) and type(status.deaths) is int
        assert status == engine.status(i)

"""Unit tests of consumption, refuelling, task points, death and restart, and blocking."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from simulator.engine import Engine
from simulator.resources import ResourceModel
from swarm.config import load_config
from swarm.messages import RobotEvent

PAPER = load_config("paper").world
DT = PAPER.dt
RATE = 0.10
STATION_R_LOW = (0.0, 0.0)
STATION_B = (8.0, 3.0)
TASK = (0.0, 3.0)


def model(consumption) -> ResourceModel:
    c = np.array(consumption, dtype=float)
    return ResourceModel(dataclasses.replace(PAPER, robots=len(c)), c)


def place(engine: Engine, poses) -> Engine:
    engine.place(list(poses))
    return engine


def hold_still(engine: Engine, steps: int, actuator: bool | None = None) -> list:
    events = []
    for _ in range(steps):
        for i in range(len(engine.names)):
            engine.command(i, 0.0, 0.0)
            if actuator is not None:
                engine.set_actuator(i, actuator)
        events.extend(engine.step())
    return events


# ---- ResourceModel directly -----------------------------------------------------------------


def test_levels_start_full():
    m = model([[0.01, 0.02], [0.015, 0.012]])
    assert m.levels.shape == (2, 2)
    assert np.all(m.levels == 1.0)


def test_consumption_per_step():
    c = [[0.010, 0.020], [0.015, 0.012]]
    m = model(c)
    pos = np.array([[4.0, 3.0], [5.0, 4.0]])  # nowhere special
    step = m.step(pos, np.array([False, False]), DT)
    assert m.levels == pytest.approx(1.0 - np.array(c) * DT)
    for _ in range(9):
        m.step(pos, np.array([False, False]), DT)
    assert m.levels == pytest.approx(1.0 - np.array(c) * 1.0)  # one simulated second
    assert not step.refilling.any()
    assert not step.died.any()
    assert not step.working.any()


def test_refuel_inside_station_radius():
    c = [[0.015, 0.012]]
    m = model(c)
    m.levels[:] = 0.5
    pos = np.array([[0.3, 0.3]])  # 0.42 m from the R station at (0, 0)
    step = m.step(pos, np.array([False]), DT)
    assert step.refilling.tolist() == [[True, False]]
    assert m.levels[0, 0] == pytest.approx(0.5 + (RATE - 0.015) * DT)
    assert m.levels[0, 1] == pytest.approx(0.5 - 0.012 * DT)
    for _ in range(9):
        m.step(pos, np.array([False]), DT)
    assert m.levels[0, 0] == pytest.approx(0.5 + (RATE - 0.015) * 1.0)


def test_refuel_at_b_station():
    m = model([[0.015, 0.012]])
    m.levels[:] = 0.5
    step = m.step(np.array([[7.7, 3.1]]), np.array([False]), DT)
    assert step.refilling.tolist() == [[False, True]]
    assert m.levels[0, 1] == pytest.approx(0.5 + (RATE - 0.012) * DT)
    assert m.levels[0, 0] == pytest.approx(0.5 - 0.015 * DT)


def test_refuel_is_capped_at_one():
    m = model([[0.015, 0.012]])
    m.levels[:] = 0.995
    pos = np.array([[0.3, 0.3]])
    step = m.step(pos, np.array([False]), DT)
    assert step.refilling[0, 0]
    assert m.levels[0, 0] == 1.0
    step = m.step(pos, np.array([False]), DT)
    assert m.levels[0, 0] == 1.0
    assert not step.refilling[0, 0]  # full: no longer refilling


@pytest.mark.parametrize("pos", [(0.36, 0.36), (0.6, 0.0), (0.0, 0.51), (4.0, 3.0), (7.4, 3.0)])
def test_no_refuel_outside_radius(pos):
    m = model([[0.015, 0.012]])
    m.levels[:] = 0.5
    step = m.step(np.array([pos]), np.array([False]), DT)
    assert not step.refilling.any()
    assert m.levels[0] == pytest.approx([0.5 - 0.015 * DT, 0.5 - 0.012 * DT])


def test_station_radius_boundary():
    m = model([[0.0, 0.0]])
    inside = m.at_station(np.array([[0.5, 0.0], [0.5001, 0.0], [8.0 - 0.49, 3.0]]))
    assert inside.tolist() == [
        [False, True, False],
        [False, False, False],
        [False, False, True],
    ]


def test_task_area_and_actuator():
    m = model([[0.01, 0.01]] * 4)
    pos = np.array([[0.5, 3.0], [0.5, 3.0], [0.6, 3.3], [0.76, 3.0]])
    actuator = np.array([True, False, True, True])
    step = m.step(pos, actuator, DT)
    assert step.in_task.tolist() == [True, True, True, False]
    assert step.working.tolist() == [True, False, True, False]


def test_death_when_a_level_reaches_zero():
    m = model([[0.015, 0.012], [0.015, 0.012]])
    m.levels[0] = [0.5, 0.001]
    m.levels[1] = [0.5, 0.5]
    step = m.step(np.array([[4.0, 3.0], [5.0, 3.0]]), np.array([False, False]), DT)
    assert step.died.tolist() == [True, False]
    assert m.levels[0, 1] == 0.0  # clipped, never negative
    m.restart(0)
    assert m.levels[0].tolist() == [1.0, 1.0]
    assert m.levels[1] == pytest.approx([0.5 - 0.0015, 0.5 - 0.0012])


def test_full_tank_lasts_one_over_consumption():
    m = model([[0.02, 0.01]])
    pos = np.array([[4.0, 3.0]])
    steps = 0
    while not m.step(pos, np.array([False]), DT).died[0]:
        steps += 1
        assert steps < 10_000
    # 1 / 0.02 = 50 s = 500 steps (give or take one for rounding)
    assert abs((steps + 1) - 500) <= 1


# ---- through the engine ------------------------------------------------------------------


def test_engine_consumption_is_drawn_in_configured_range():
    engine = Engine(dataclasses.replace(PAPER, robots=5), seed=3)
    c = engine.resources.consumption
    assert c.shape == (5, 2)
    assert np.all((c >= 0.010) & (c <= 0.020))
    assert len(np.unique(c)) == 10
    other = Engine(dataclasses.replace(PAPER, robots=5), seed=3)
    assert np.array_equal(other.resources.consumption, c)


def test_engine_consumption_and_power_message():
    engine = place(Engine(dataclasses.replace(PAPER, robots=1), 0), [(4.0, 3.0, 0.0)])
    c = engine.resources.consumption[0].copy()
    hold_still(engine, 10)
    power = engine.power(0)
    assert power.resources == ("R", "B")
    assert power.levels == pytest.approx(tuple(1.0 - c))
    assert power.refilling == (False, False)


def test_engine_refuel_sets_refilling_flag():
    engine = place(Engine(dataclasses.replace(PAPER, robots=1), 0), [(0.3, 0.3, 0.0)])
    engine.resources.levels[0] = [0.4, 0.8]
    c = engine.resources.consumption[0].copy()
    hold_still(engine, 20)
    power = engine.power(0)
    assert power.refilling == (True, False)
    assert power.levels[0] == pytest.approx(0.4 + (RATE - c[0]) * 2.0)
    assert power.levels[1] == pytest.approx(0.8 - c[1] * 2.0)


def test_engine_refuel_caps_and_stops_refilling():
    engine = place(Engine(dataclasses.replace(PAPER, robots=1), 0), [(7.7, 3.0, 0.0)])
    engine.resources.levels[0] = [0.9, 0.97]
    hold_still(engine, 10)
    assert engine.resources.levels[0, 1] == 1.0
    assert engine.power(0).refilling == (False, False)
    assert engine.power(0).levels[0] < 0.9


def test_engine_task_points_one_per_second():
    world = dataclasses.replace(PAPER, robots=2)
    engine = place(Engine(world, 0), [(0.45, 3.0, 0.0), (4.0, 3.0, 0.0)])
    hold_still(engine, 30, actuator=True)
    assert engine.lives[0].points == pytest.approx(3.0)
    assert engine.lives[1].points == 0.0  # outside the task area
    state = engine.task_state(0)
    assert state.in_area and state.working
    assert state.points == pytest.approx(3.0)
    assert not engine.task_state(1).in_area
    assert engine.status(0).total_task_points == pytest.approx(3.0)


def test_engine_no_task_points_with_actuator_off():
    engine = place(Engine(dataclasses.replace(PAPER, robots=1), 0), [(0.45, 3.0, 0.0)])
    hold_still(engine, 20, actuator=False)
    assert engine.lives[0].points == 0.0
    state = engine.task_state(0)
    assert state.in_area and not state.working
    engine.set_actuator(0, True)
    hold_still(engine, 15)
    assert engine.lives[0].points == pytest.approx(1.5)


def test_engine_death_and_restart():
    world = dataclasses.replace(PAPER, robots=3)
    engine = place(
        Engine(world, 7),
        [(0.45, 3.0, 0.0), (4.0, 3.0, 0.0), (5.0, 2.0, 1.0)],
    )
    hold_still(engine, 25, actuator=True)  # 2.5 s of life, 2.5 task points
    assert engine.lives[0].points == pytest.approx(2.5)
    engine.resources.levels[0] = [0.5, 0.0005]
    engine.command(0, 0.0, 0.0)
    events = engine.step()
    assert [(i, e.event) for i, e in events] == [(0, "death"), (0, "restart")]
    death, restart = events[0][1], events[1][1]
    assert isinstance(death, RobotEvent) and isinstance(restart, RobotEvent)
    assert death.deaths == 1 and restart.deaths == 1
    assert death.lifetime == pytest.approx(2.6)
    assert death.task_points == pytest.approx(2.6)
    assert (death.x, death.y) == pytest.approx((0.45, 3.0), abs=0.01)
    assert death.time == pytest.approx(engine.time)
    assert restart.lifetime == 0.0 and restart.task_points == 0.0
    life = engine.lives[0]
    assert life.deaths == 1
    assert life.lifetime == 0.0
    assert life.points == 0.0
    assert life.lives == [pytest.approx(2.6)]
    assert life.total_points == pytest.approx(2.6)  # kept across lives
    assert engine.resources.levels[0].tolist() == [1.0, 1.0]
    assert not engine.actuator[0]
    # restarted where the event says, at a free spawn point
    assert (restart.x, restart.y) == pytest.approx(tuple(engine.pos[0]))
    for j in (1, 2):
        assert np.hypot(*(engine.pos[0] - engine.pos[j])) >= world.spawn_margin
    assert not engine.resources.at_station(engine.pos[:1]).any()
    assert not engine.resources.in_task_area(engine.pos[:1]).any()
    status = engine.status(0)
    assert status.deaths == 1 and status.lifetime == 0.0 and status.task_points == 0.0
    assert engine.sense(0).deaths == 1
    # the other robots live on
    assert engine.lives[1].deaths == 0 and engine.lives[1].lifetime == pytest.approx(2.6)


def test_engine_restart_spawn_is_free_of_crowd():
    # many robots: every restart still keeps spawn_margin from all the others
    world = dataclasses.replace(PAPER, robots=8)
    engine = Engine(world, 11)
    for k in range(8):
        i = k % 8
        engine.resources.levels[i] = [0.0005, 0.5]
        events = engine.step()
        assert [(j, e.event) for j, e in events] == [(i, "death"), (i, "restart")]
        gaps = [np.hypot(*(engine.pos[i] - engine.pos[j])) for j in range(8) if j != i]
        assert min(gaps) >= world.spawn_margin
        x, y = engine.pos[i]
        assert 0.0 < x < world.width and 0.0 < y < world.height
    assert [life.deaths for life in engine.lives] == [1] * 8


def test_engine_dies_naturally_when_a_tank_runs_dry():
    engine = place(Engine(dataclasses.replace(PAPER, robots=1), 2), [(4.0, 3.0, 0.0)])
    c_max = float(engine.resources.consumption[0].max())
    events = hold_still(engine, int(math.ceil(1.0 / c_max / DT)) + 2)
    kinds = [e.event for _, e in events]
    assert kinds == ["death", "restart"]
    assert events[0][1].lifetime == pytest.approx(1.0 / c_max, abs=2 * DT)


# ---- blocking: a robot on a station holds its ground -------------------------------------------


def _push(blocker, pusher, station, steps: int = 100):
    world = dataclasses.replace(PAPER, robots=2)
    engine = place(Engine(world, 1), [blocker, pusher])
    st = np.array(station)
    pusher_min, blocker_max = math.inf, 0.0
    for _ in range(steps):
        engine.command(0, 0.0, 0.0)
        engine.command(1, 0.5, 0.0)
        engine.step()
        engine.resources.levels[:] = 1.0  # nobody dies during the test
        pusher_min = min(pusher_min, float(np.hypot(*(engine.pos[1] - st))))
        blocker_max = max(blocker_max, float(np.hypot(*(engine.pos[0] - st))))
    return engine, pusher_min, blocker_max


def test_station_blocks_head_on_push():
    _, pusher_min, blocker_max = _push(
        (7.72, 3.0, 0.0), (5.5, 3.0, 0.0), STATION_B
    )  # the pusher drives straight at the blocker, towards the wall
    assert blocker_max < 0.5
    assert pusher_min > 0.5


def test_station_blocks_corner_push():
    _, pusher_min, blocker_max = _push((0.3, 0.3, 0.0), (0.3, 2.0, -math.pi / 2), STATION_R_LOW)
    assert blocker_max < 0.5
    assert pusher_min > 0.5


def test_station_blocks_push_along_the_wall():
    # The B station sits in the middle of the right wall: a robot that drives along the
    # wall at full speed into one standing on the station must not shove it off.
    # Touching, the pusher's centre is 0.57 m from the station.
    engine, pusher_min, blocker_max = _push((7.75, 3.0, 0.0), (7.6, 1.2, math.pi / 2), STATION_B)
    assert blocker_max < 0.5, f"blocker pushed {blocker_max:.2f} m from the station"
    assert pusher_min > 0.5, f"pusher reached {pusher_min:.2f} m from the station"
    assert engine.power(0).levels[1] == 1.0


def test_a_step_with_the_same_arrays_gives_what_a_step_with_new_ones_gives():
    """The arguments kept for a step with the engine's own arrays (ResourceModel._fast)
    give the numbers of a step that checks everything again."""
    rng = np.random.default_rng(3)
    consumption = rng.uniform(0.01, 0.05, (4, 2))
    kept, fresh = model(consumption), model(consumption)
    pos = np.array([[1.0, 1.0], [6.3, 4.6], [0.6, 0.6], [3.0, 2.5]])
    actuator = np.array([True, False, True, True])
    lives = np.zeros((4, 4), dtype=np.int64)
    lives_fresh = lives.copy()
    into = kept.step(pos, actuator, 0.1, lives=lives)
    fresh.step(pos.copy(), actuator.copy(), 0.1, lives=lives_fresh)
    for k in range(400):
        pos[:] += rng.normal(0.0, 0.05, pos.shape)
        actuator[:] = rng.random(4) < 0.5
        if k == 200:
            kept.restart(2)
            fresh.restart(2)
        step = kept.step(pos, actuator, 0.1, into=into, lives=lives)
        alone = fresh.step(pos.copy(), actuator.copy(), 0.1, lives=lives_fresh)
        assert step is into
        for name in ("refilling", "in_task", "working", "died", "dead"):
            assert getattr(step, name).tolist() == getattr(alone, name).tolist(), (k, name)
        assert kept.levels.tolist() == fresh.levels.tolist()
    assert lives.tolist() == lives_fresh.tolist() and lives[:, 0].min() > 0
    assert kept._fast[0][0] is pos  # the kept arguments were used

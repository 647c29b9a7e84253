"""The engine's compiled step (simulator/chipmunk.py, step_kernels.step_bodies) moves the
bodies exactly as pymunk's API does, and refuses what it cannot do safely."""

from __future__ import annotations

import pickle

import numpy as np
import pymunk
import pytest

from simulator import chipmunk, step_kernels
from simulator.engine import _POSE, _VELOCITIES, Engine
from swarm.config import load_config


def _engines(robots: int) -> tuple[Engine, Engine]:
    world = load_config("paper", robots=robots).world
    return Engine(world, 7), Engine(world, 7)


def _bodies(engine: Engine) -> list[tuple]:
    """Every body's and joint's state that a step changes, as exact floats."""
    rows = [
        (*b.position, b.angle, *b.velocity, b.angular_velocity)
        for b in engine.bodies + engine.controls
    ]
    joints = [(p.max_force, g.max_force) for p, g in engine.joints]
    return rows + joints


def _drive(a: Engine, b: Engine, steps: int, seed: int) -> int:
    """Step ``a`` natively and ``b`` through pymunk with the same commands: bursts of
    commands and silences long enough for the watchdog, so that robots collide, stop,
    hold and start again. Returns how many traction changes happened."""
    rng = np.random.default_rng(seed)
    n = len(a.names)
    everyone = np.arange(n)
    changes = 0
    for k in range(steps):
        if k % 60 < 35:
            v, w = rng.uniform(-0.2, 0.6, n), rng.uniform(-1.5, 1.5, n)
            v[rng.random(n) < 0.2] = 0.0  # some robots told to stand still
            a.commands(everyone, v, w)
            b.commands(everyone, v, w)
        held = a.holding.copy()
        a._step_bodies_natively()
        b._step_bodies()
        changes += int((held != a.holding).sum())
        assert np.array_equal(a.pos, b.pos) and np.array_equal(a.yaw, b.yaw), k
        assert np.array_equal(a.motor, b.motor) and np.array_equal(a.holding, b.holding), k
        a.tick += 1
        b.tick += 1
    assert _bodies(a) == _bodies(b)
    return changes


@pytest.mark.parametrize("robots", [1, 3, 12])
def test_the_compiled_step_moves_every_body_as_pymunk_does(robots):
    a, b = _engines(robots)
    assert a._native is not None
    changes = _drive(a, b, 600, seed=robots)
    assert changes > 0  # the traction was set from the kernel too


def test_whole_engine_steps_give_the_same_world_either_way():
    a, b = _engines(3)
    b._native = None  # the engine's own fallback: pymunk's API
    rng = np.random.default_rng(3)
    for _ in range(400):
        v, w = rng.uniform(-0.2, 0.6, 3), rng.uniform(-1.5, 1.5, 3)
        a.commands(np.arange(3), v, w)
        b.commands(np.arange(3), v, w)
        assert a.step() == b.step()
    assert _bodies(a) == _bodies(b)
    assert np.array_equal(a.resources.levels, b.resources.levels)


def test_a_restored_engine_steps_natively_on_its_own_space():
    a, b = _engines(3)
    _drive(a, b, 100, seed=1)
    restored = Engine.from_state(pickle.loads(pickle.dumps(a.state())))
    assert restored._native is not None and restored._native.space != a._native.space
    _drive(restored, b, 200, seed=2)


def test_a_body_count_that_changed_stops_the_step_with_a_clear_error():
    a, _ = _engines(2)
    extra = pymunk.Body(1.0, 1.0)
    a.space.add(extra, pymunk.Circle(extra, 0.1))  # one more row than the passes expect
    with pytest.raises(RuntimeError, match="one row per body"):
        a.step()


def test_what_the_native_step_cannot_do_is_refused_or_left_to_pymunk():
    space = pymunk.Space(threaded=True)
    rows = np.zeros((1, 3))
    assert chipmunk.native_space(space, 1, [(_POSE, 3)], (_VELOCITIES, rows)) is None
    with pytest.raises(ValueError, match="row per body"):
        chipmunk.native_space(pymunk.Space(), 2, [(_POSE, 3)], (_VELOCITIES, rows))
    for bad in (rows.astype(np.float32), np.zeros((1, 6))[:, ::2]):
        with pytest.raises(ValueError, match="C-contiguous float64"):
            chipmunk.native_space(pymunk.Space(), 1, [(_POSE, 3)], (_VELOCITIES, bad))


def test_the_warm_up_compiles_the_step_the_engine_takes():
    """``load_kernels`` compiles ``step_bodies`` for the engine's very argument types, on
    an empty space: a world's first step compiles nothing more."""
    step_kernels.warm_up()
    before = list(step_kernels.step_bodies.signatures)
    assert len(before) == 1
    a, b = _engines(3)
    _drive(a, b, 5, seed=0)
    assert list(step_kernels.step_bodies.signatures) == before

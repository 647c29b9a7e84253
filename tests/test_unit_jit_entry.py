"""swarm.jit.entry_point, and the engine's kernels called through it: the same numbers
as through numba's dispatcher, and calls made again when an array they read is another."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from simulator.engine import Engine
from swarm.config import load_config
from swarm.jit import entry_point


@numba.njit
def _weighted(values, weights, scale):
    total = 0.0
    for i in range(values.shape[0]):
        total += values[i] * weights[i]
    return total * scale


def test_the_entry_point_is_the_compiled_function_of_those_types():
    values, weights = np.arange(5.0), np.linspace(0.0, 1.0, 5)
    run = entry_point(_weighted, (values, weights, 2.0))
    assert run is not _weighted and callable(run)
    assert run(values, weights, 2.0) == _weighted(values, weights, 2.0) == 15.0
    # the dispatcher's one signature, not a second compiled for other types
    assert len(_weighted.signatures) == 1


def test_without_a_compiled_function_the_kernel_itself_is_called():
    def plain(x: float) -> float:
        return x + 1

    with pytest.warns(RuntimeWarning, match="no compiled entry point"):
        assert entry_point(plain, (1.0,)) is plain


def _frames(engine: Engine) -> list[bytes]:
    return engine.frames_and_layouts(False)[0]


def test_the_engine_reads_an_array_that_was_replaced():
    """A resource level array or a pose array made anew (a checkpoint's, a test's) is what
    the next frames and steps read, not the one the kept arguments were made of."""
    world = load_config("paper", robots=3).world
    engine, twin = Engine(world, 2), Engine(world, 2)
    for e in (engine, twin):
        for _ in range(20):
            e.commands(np.arange(3), np.full(3, 0.3), np.full(3, 0.2))
            e.step()
        _frames(e)
    levels = engine.resources.levels.copy()
    levels[:, 0] = 0.5
    engine.resources.levels = levels
    twin.resources.levels[:, 0] = 0.5  # the same numbers in the array the twin had
    assert _frames(engine) == _frames(twin)
    engine.yaw = engine.yaw + 0.25
    twin.yaw[:] += 0.25
    for e in (engine, twin):
        e.step()
    assert _frames(engine) == _frames(twin)
    engine.pos = engine.pos.copy()  # alone: each array is looked at
    for e in (engine, twin):
        e.step()
    assert _frames(engine) == _frames(twin)
    assert engine.pos.tolist() == twin.pos.tolist() and engine.yaw.tolist() == twin.yaw.tolist()

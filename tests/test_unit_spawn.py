"""simulator.engine: a restart's free pose is the same as the per-robot search of sessions
1-8 gave (seeded results stay the same), in a sparse arena and in a crowded one, where
every one of the 2000 tries is taken."""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pytest

from simulator.engine import WALL_CLEARANCE, Engine
from swarm.config import load_config


def reference_spawn(e: Engine, exclude: int, placed: int | None) -> tuple[float, float, float]:
    """The search as it was: one distance call per robot."""
    cfg = e.cfg
    others = [j for j in range(len(e.names) if placed is None else placed) if j != exclude]
    candidates = cfg.spawn_points
    best, best_gap = None, -1.0
    for _ in range(2000):
        if candidates:
            x, y = candidates[int(e.rng.integers(len(candidates)))]
        else:
            x = float(e.rng.uniform(WALL_CLEARANCE, cfg.width - WALL_CLEARANCE))
            y = float(e.rng.uniform(WALL_CLEARANCE, cfg.height - WALL_CLEARANCE))
        yaw = float(e.rng.uniform(-math.pi, math.pi))
        p = np.array([[x, y]])
        if not candidates and (
            e.resources.at_station(p).any() or e.resources.in_task_area(p).any()
        ):
            continue
        gap = min((float(np.hypot(*(e.pos[j] - p[0]))) for j in others), default=1e9)
        if gap >= cfg.spawn_margin:
            return x, y, yaw
        if gap > best_gap:
            best, best_gap = (x, y, yaw), gap
    assert best is not None
    return best


@pytest.mark.parametrize(
    ("robots", "margin"),
    [(1, 0.6), (3, 0.6), (30, 0.6), (12, 6.0)],  # 6 m: no pose is free, all tries taken
)
def test_the_pose_is_the_per_robot_searchs(robots: int, margin: float) -> None:
    cfg = load_config("paper", robots=robots)
    world = dataclasses.replace(cfg.world, spawn_margin=margin)
    e = Engine(world, seed=robots)
    for i in range(min(robots, 4)):
        assert same_search(e, i)
        assert same_search(e, i, placed=i)  # as the engine places its robots at the start


def same_search(e: Engine, exclude: int, placed: int | None = None) -> bool:
    """The same pose from the same random stream, and the stream left in the same state."""
    before = e.rng
    reference_rng, new_rng = copy.deepcopy(before), copy.deepcopy(before)
    e.rng = reference_rng
    expected = reference_spawn(e, exclude, placed)
    e.rng = new_rng
    got = e._free_spawn(exclude=exclude, placed=placed)
    e.rng = before
    return got == expected and new_rng.bit_generator.state == reference_rng.bit_generator.state


def test_spawn_points_are_searched_the_same_way() -> None:
    cfg = load_config("paper", robots=4)
    points = ((1.0, 1.0), (2.0, 5.0), (5.5, 3.0), (7.0, 7.0), (3.0, 3.0))
    world = dataclasses.replace(cfg.world, spawn_points=points)
    e = Engine(world, seed=7)
    assert same_search(e, 2)


def test_a_robot_at_a_nan_position_does_not_stop_a_restart() -> None:
    """A broken body's NaN position is left out of the distances: the others still count,
    and with every other robot at NaN the restart still gets a pose."""
    e = Engine(load_config("paper", robots=4).world, seed=3)
    e.pos[2] = np.nan
    x, y, _ = e._free_spawn(exclude=0)
    free = [j for j in (1, 3) if math.hypot(e.pos[j, 0] - x, e.pos[j, 1] - y) < e.cfg.spawn_margin]
    assert math.isfinite(x) and math.isfinite(y) and not free
    e.pos[1:] = np.nan
    assert all(math.isfinite(c) for c in e._free_spawn(exclude=0))


def test_a_crowded_arena_is_said_once_at_the_start(caplog) -> None:
    with caplog.at_level("WARNING", logger="simulator.engine"):
        roomy = Engine(load_config("paper", robots=3).world, 1)
    assert roomy.crowded_spawns == 0 and "crowded" not in caplog.text
    with caplog.at_level("WARNING", logger="simulator.engine"):
        packed = Engine(load_config("paper", robots=300).world, 1)
    said = [r.getMessage() for r in caplog.records if "crowded" in r.getMessage()]
    assert len(said) == 1 and packed.crowded_spawns > 100
    assert said[0].startswith(f"the arena is crowded: {packed.crowded_spawns} of 300 robots")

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


def reference_spawn(e: Engine, exclude: int) -> tuple[float, float, float]:
    """The search as it was: one distance call per robot."""
    cfg = e.cfg
    others = [j for j in range(len(e.names)) if j != exclude]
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


def same_search(e: Engine, exclude: int) -> bool:
    """The same pose from the same random stream, and the stream left in the same state."""
    before = e.rng
    reference_rng, new_rng = copy.deepcopy(before), copy.deepcopy(before)
    e.rng = reference_rng
    expected = reference_spawn(e, exclude)
    e.rng = new_rng
    got = e._free_spawn(exclude=exclude)
    e.rng = before
    return got == expected and new_rng.bit_generator.state == reference_rng.bit_generator.state


def test_spawn_points_are_searched_the_same_way() -> None:
    cfg = load_config("paper", robots=4)
    points = ((1.0, 1.0), (2.0, 5.0), (5.5, 3.0), (7.0, 7.0), (3.0, 3.0))
    world = dataclasses.replace(cfg.world, spawn_points=points)
    e = Engine(world, seed=7)
    assert same_search(e, 2)

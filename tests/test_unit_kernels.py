"""The compiled sensor kernel (simulator/kernels.py) reads what the numpy reference reads.

Every scene is sensed twice, by ``Engine.sense_arrays`` (the kernel) and by
``Engine.sense_arrays_numpy`` (simulator/sensors.py: all pairs up to DENSE_MAX robots, a
k-d tree beyond), and the two must agree to 1e-9 with the same robots seen. The scenes are
random: robots spread out, packed on top of each other, against and through the walls,
stacked at one point, flung far outside the arena; at any yaw, axis-aligned ones included.
"""

from __future__ import annotations

import dataclasses
import math
from unittest import mock

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import simulator.engine as engine_module
from simulator import kernels
from simulator.engine import Engine
from simulator.sensors import sonar_ranges
from swarm.bench.main import scaled_world
from swarm.config import load_config

TOL = 1e-9
COUNTS = [1, 2, 3, 16, 17, 50, 300]
LAYOUTS = ["spread", "packed", "walls", "stacked", "far", "mixed"]
# Robot models: the Pioneer as in the paper; with the rear sonar ring and a minimum range;
# with a short, narrow fiducial finder (shorter than the sonar's reach, which changes
# which pairs the reference keeps, and a field of view that cuts).
MODELS = ["pioneer", "rear_ring", "narrow_fiducial"]


def _model(world, name: str):
    m = world.robot
    if name == "rear_ring":
        return dataclasses.replace(m, sonar_rear=True, sonar_min=0.1)
    if name == "narrow_fiducial":
        return dataclasses.replace(m, fiducial_range=3.0, fiducial_fov_deg=90.0)
    return m


@pytest.fixture(scope="module")
def engine_for():
    """An Engine per (world, robots, model), built once: building is the slow part, and a
    scene only moves the robots."""
    built: dict[tuple[str, int, str], Engine] = {}

    def get(world: str, n: int, model: str) -> Engine:
        key = (world, n, model)
        if key not in built:
            source = "paper" if world == "paper" else scaled_world(max(n, 4))
            w = load_config(source, robots=n).world
            # no spawn margin: the robots are placed by the scene anyway
            w = dataclasses.replace(w, robot=_model(w, model), spawn_margin=0.0)
            built[key] = Engine(w, 0)
        return built[key]

    return get


def scene(engine: Engine, seed: int, layout: str) -> list[tuple[float, float, float]]:
    """Random poses for every robot of ``engine``'s world, laid out as ``layout`` says."""
    rng = np.random.default_rng(seed)
    cfg = engine.cfg
    n = len(engine.names)
    w, h = cfg.width, cfg.height
    x, y = rng.uniform(0, w, n), rng.uniform(0, h, n)
    if layout == "packed":  # heavily overlapping bodies
        side = 0.25 * math.sqrt(n) + 0.1
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        x, y = cx + rng.uniform(-side, side, n), cy + rng.uniform(-side, side, n)
    elif layout == "walls":  # touching, or part through, a wall
        along = rng.integers(0, 4, n)
        off = rng.uniform(-0.1, 0.3, n)
        x = np.where(along == 0, off, np.where(along == 1, w - off, x))
        y = np.where(along == 2, off, np.where(along == 3, h - off, y))
    elif layout == "stacked":  # groups at exactly the same point
        spots = rng.integers(0, max(n // 3, 1), n)
        x, y = x[spots], y[spots]
    elif layout == "far":  # a few robots far outside the arena: the grid must grow
        far = rng.random(n) < 0.2
        x = np.where(far, rng.uniform(-1e4, 1e4, n), x)
        y = np.where(far, rng.uniform(-1e4, 1e4, n), y)
    elif layout == "mixed":
        half = n // 2
        x[:half] = x[0] + rng.uniform(-1.0, 1.0, half)
        y[:half] = y[0] + rng.uniform(-1.0, 1.0, half)
    kind = rng.integers(0, 3, n)
    yaw = np.where(
        kind == 0,
        rng.uniform(-40.0, 40.0, n),  # pymunk's angle is not wrapped
        np.where(
            kind == 1, rng.integers(-4, 5, n) * (math.pi / 2), rng.uniform(-math.pi, math.pi, n)
        ),
    )
    return [(float(a), float(b), float(c)) for a, b, c in zip(x, y, yaw)]


def _angle_gap(a: np.ndarray, b: np.ndarray) -> float:
    """The largest difference of two arrays of angles, taken around the circle: a bearing
    of pi and one an ulp above -pi are the same reading."""
    d = np.abs(a - b)
    return float(np.minimum(d, 2 * math.pi - d).max(initial=0.0))


def assert_same_readings(got: dict, want: dict) -> None:
    for key in ("sonar", "range", "bearing", "pose", "in_task"):
        assert got[key].shape == want[key].shape, key
        assert got[key].dtype == want[key].dtype, key
    for key in ("sonar", "range", "pose"):
        assert float(np.abs(got[key] - want[key]).max(initial=0.0)) <= TOL, key
    assert _angle_gap(got["bearing"], want["bearing"]) <= TOL
    assert np.array_equal(got["in_task"], want["in_task"])
    (gi, gr, gb), (wi, wr, wb) = got["robots_seen"], want["robots_seen"]
    assert np.array_equal(gi, wi), "not the same robots seen"
    assert gr.shape == wr.shape == gb.shape
    assert float(np.abs(gr - wr).max(initial=0.0)) <= TOL
    assert _angle_gap(gb, wb) <= TOL


def sense_both(engine: Engine, poses, rays: int = 1) -> tuple[dict, dict]:
    engine.place(poses)
    with mock.patch.object(engine_module, "RAYS_PER_CONE", rays):
        return engine.sense_arrays(), engine.sense_arrays_numpy()


@settings(max_examples=150, deadline=None)
@given(
    n=st.sampled_from(COUNTS),
    world=st.sampled_from(["paper", "scaled"]),
    model=st.sampled_from(MODELS),
    layout=st.sampled_from(LAYOUTS),
    rays=st.sampled_from([1, 1, 3]),
    seed=st.integers(0, 2**32 - 1),
)
def test_kernel_reads_what_numpy_reads(engine_for, n, world, model, layout, rays, seed):
    engine = engine_for(world, n, model)
    got, want = sense_both(engine, scene(engine, seed, layout), rays)
    assert_same_readings(got, want)


@settings(max_examples=150, deadline=None)
@given(
    poses=st.lists(
        st.tuples(
            st.floats(-0.5, 8.5),
            st.floats(-0.5, 6.5),
            st.one_of(st.floats(-50.0, 50.0), st.sampled_from([0.0, math.pi / 2, -math.pi])),
        ),
        min_size=3,
        max_size=3,
    ),
)
def test_kernel_reads_what_numpy_reads_three_robots(engine_for, poses):
    """The paper's three robots anywhere, with the edge values hypothesis tries first."""
    engine = engine_for("paper", 3, "pioneer")
    got, want = sense_both(engine, poses)
    assert_same_readings(got, want)


@pytest.mark.parametrize("n", [17, 300])
def test_kernel_reads_what_numpy_reads_after_collisions(engine_for, n):
    """Robots that drove into each other and the walls for a while: poses that physics
    makes, not a generator."""
    engine = engine_for("scaled", n, "pioneer")
    engine.place(scene(engine, 7, "packed"))
    rng = np.random.default_rng(3)
    everyone = np.arange(n)
    for _ in range(40):
        engine.commands(everyone, rng.uniform(-0.1, 0.5, n), rng.uniform(-1.0, 1.0, n))
        engine.step()
        got, want = engine.sense_arrays(), engine.sense_arrays_numpy()
        assert_same_readings(got, want)
    assert len(want["robots_seen"][0]) > n  # the robots do see each other


def test_sonar_sees_bodies_in_packed_scenes(engine_for):
    """The comparisons above would pass vacuously if no ray met a body: in a packed scene
    many sonars read shorter than the walls alone would give."""
    engine = engine_for("scaled", 50, "pioneer")
    engine.place(scene(engine, 11, "packed"))
    got = engine.sense_arrays()
    m = engine.model
    walls = engine.arena.walls
    walls_only = sonar_ranges(
        engine.pos,
        engine.yaw,
        engine.sonar_pose,
        math.radians(m.sonar_cone_deg),
        1,
        walls,
        np.full(len(walls), -1),
        m.sonar_min,
        m.sonar_max,
    )
    assert (got["sonar"] < walls_only - 0.1).sum() > 100


@settings(max_examples=200, deadline=None)
@given(
    n=st.integers(0, 120),
    reach=st.floats(0.0, 20.0),
    spread=st.sampled_from([1.0, 30.0, 1e5]),
    seed=st.integers(0, 2**32 - 1),
)
def test_neighbours_are_every_close_pair_in_order(n, reach, spread, seed):
    """The grid finds every pair within reach (it may add ones a rounding error beyond),
    each robot's in increasing index, never a robot itself."""
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0, spread, (n, 2))
    if n > 4:
        pos[: n // 4] = pos[0]  # some exactly on top of each other
    start, js = kernels.neighbours(pos, reach)
    assert start.shape == (n + 1,) and start[0] == 0 and start[-1] == len(js)
    for i in range(n):
        run = js[start[i] : start[i + 1]]
        d = np.hypot(*(pos - pos[i]).T)
        want = np.flatnonzero(d <= reach)
        want = want[want != i]
        assert np.all(np.diff(run) > 0)
        assert i not in run
        assert set(want) <= set(run)
        assert np.all(d[run] <= reach * (1 + 1e-8))


def test_engine_compiles_the_kernel_once():
    """The Engine warms the kernel up when it is built, with the very argument types that
    sense_arrays passes: a world's first tick compiles nothing."""
    Engine(load_config("paper").world, 0)
    assert kernels.sense.signatures
    before = list(kernels.sense.signatures)
    for model in MODELS:
        world = load_config("paper").world
        engine = Engine(dataclasses.replace(world, robot=_model(world, model)), 1)
        engine.sense_arrays()
        engine.step()
        Engine.from_state(engine.state()).sense_arrays()
    assert list(kernels.sense.signatures) == before

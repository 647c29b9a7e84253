"""The largest sample the simulator and a host can publish, which decides whether each
asks for Zenoh's low-latency transport (swarm.transport: it closes a link on a sample
larger than the link's batch)."""

from __future__ import annotations

import dataclasses
import json

import pytest

from agents.host import AgentHost, AgentOptions
from simulator.driver import SimDriver, SimOptions
from simulator.engine import Engine
from simulator.sample_bound import largest_sample, sample_bounds
from swarm.config import load_config
from swarm.transport import Endpoints, zenoh_config


def crowded_world(robots: int):
    """The paper's arena with every robot seeing every marker and every other robot."""
    world = load_config("paper", robots=robots).world
    sight = dataclasses.replace(world.robot, fiducial_range=100.0, fiducial_fov_deg=360.0)
    return dataclasses.replace(world, robot=sight)


@pytest.mark.parametrize("robots", [1, 3, 12])
def test_no_sense_batch_is_larger_than_its_bound_and_the_bound_is_not_loose(robots):
    engine = Engine(crowded_world(robots), seed=3)
    largest = 0
    for _ in range(20):
        engine.step()
        engine.frames_and_layouts(False, split=False)
        largest = max(largest, len(engine.last_sense_batch()))
        bounds = sample_bounds(engine, b"")
        for i in range(robots):
            assert len(engine.fiducials(i).encode()) <= bounds["fiducials"]
    bound = engine.sense_batch_bound()
    assert bounds["sense batch"] == bound
    assert largest <= bound
    # Every number is counted at its longest (a float 9 bytes, where a frame's are), so
    # the bound is more than the batch, but of its order: it counts every detection.
    assert bound < 2 * largest, (largest, bound)


def test_each_bound_is_at_least_its_sample_and_the_largest_sample_is_their_largest():
    from swarm.messages import StatusBatch

    engine = Engine(crowded_world(3), seed=3)
    bounds = sample_bounds(engine, b"x" * 5000)
    assert bounds["world state"] >= 5000
    assert largest_sample(engine, b"x" * 5000) == max(bounds.values())
    assert largest_sample(engine, b"x" * 50_000) > 50_000
    for _ in range(5):
        engine.step()
        statuses = tuple(s.encode() for s in engine.statuses())
        batch = StatusBatch(engine.tick, engine.time, engine.names, statuses).encode()
        assert len(batch) <= bounds["status batch"]
    assert len(engine.sonar_geometry().encode()) <= bounds["sonar geometry"]


def test_a_robot_of_many_sonars_counts_its_geometry():
    world = crowded_world(1)
    angles = tuple(float(a % 360 - 180) for a in range(1200))
    world = dataclasses.replace(
        world, robot=dataclasses.replace(world.robot, sonar_angles_deg=angles)
    )
    engine = Engine(world, seed=3)
    geometry = len(engine.sonar_geometry().encode())
    assert geometry > 40_000  # more than the low-latency transport takes
    assert largest_sample(engine, b"") >= geometry


def test_the_simulator_asks_for_low_latency_only_where_its_samples_fit_it():
    ask = Endpoints(low_latency=True)
    small = SimDriver(load_config("paper", robots=3), SimOptions("ll", endpoints=ask))
    assert small._endpoints().low_latency
    large = SimDriver(load_config("paper-x100", robots=100), SimOptions("ll", endpoints=ask))
    assert not large._endpoints().low_latency  # a sense batch of 100 robots may not fit
    assert large._endpoints().listen == ask.listen
    unasked = SimDriver(load_config("paper", robots=3), SimOptions("ll"))
    assert not unasked._endpoints().low_latency


def test_a_host_asks_for_low_latency_only_where_its_command_batch_fits_it(monkeypatch):
    import swarm.transport

    cfg = load_config("paper", robots=3)
    ask = Endpoints(low_latency=True)
    host = AgentHost(cfg, AgentOptions(("r0", "r1", "r2"), "rl", 1, "ll", ask))
    assert host._endpoints().low_latency
    # A command batch of 3 robots is about 100 bytes: below a limit of 64, it does not fit.
    monkeypatch.setattr(swarm.transport, "LOW_LATENCY_MAX_SAMPLE", 64)
    assert not host._endpoints().low_latency


def test_low_latency_asks_zenoh_for_it_with_qos_off_and_one_way_gossip():
    plain = zenoh_config(Endpoints())
    asked = zenoh_config(Endpoints.from_options(low_latency=True))  # as --low-latency
    assert json.loads(plain.get_json("transport/unicast/lowlatency")) is False
    assert json.loads(plain.get_json("scouting/gossip/autoconnect_strategy")) is None
    assert json.loads(asked.get_json("transport/unicast/lowlatency")) is True
    assert json.loads(asked.get_json("transport/unicast/qos/enabled")) is False
    strategy = json.loads(asked.get_json("scouting/gossip/autoconnect_strategy"))
    assert strategy["peer"]["to_peer"] == "greater-zid"
    # The monitor of swarm run: the one-way gossip, on the default transport.
    monitor = zenoh_config(Endpoints(one_way_gossip=True))
    assert json.loads(monitor.get_json("transport/unicast/lowlatency")) is False
    strategy = json.loads(monitor.get_json("scouting/gossip/autoconnect_strategy"))
    assert strategy["peer"]["to_peer"] == "greater-zid"
    # A part that falls back to the default transport keeps the one-way gossip.
    fallen = dataclasses.replace(Endpoints.from_options(low_latency=True), low_latency=False)
    assert json.loads(zenoh_config(fallen).get_json("transport/unicast/lowlatency")) is False
    # Everything else as the defaults: loopback only, multicast scouting off.
    assert json.loads(asked.get_json("listen/endpoints")) == ["tcp/127.0.0.1:0"]
    assert json.loads(asked.get_json("scouting/multicast/enabled")) is False

"""agents.host: in process a host takes the layout a frame's sample carries, not its
bytes; without one it reads the bytes, and a bad frame is a counted drop."""

from __future__ import annotations

import logging

import numpy as np

from agents.behaviors import Sonars
from agents.core import AgentCore, agent_rng
from agents.exchange import KnowledgeExchange
from agents.host import AgentHost, AgentOptions, _Agent
from simulator.engine import Engine
from swarm.config import load_config
from swarm.drops import DropCounter
from swarm.inbox import Inbound
from swarm.inproc import InprocNetwork
from swarm.keys import WorldKeys

CFG = load_config("paper")
KEYS = WorldKeys("frames")


def host_of_r0(engine: Engine) -> AgentHost:
    host = AgentHost(CFG, AgentOptions(("r0",), "rl", 1, "frames"))
    bus = InprocNetwork(verify=False).open("host")
    agent = host.agents["r0"] = _Agent(bus, KEYS.robot("r0"), False)
    host._by_sense_key[agent.sense_key] = agent
    exchange = KnowledgeExchange(
        bus,
        KEYS,
        KEYS.robot("r0"),
        CFG,
        lambda stream: agent_rng(1, "r0", stream),
        DropCounter(logging.getLogger("test")),
        host.local,
    )
    sonars = Sonars.from_geometry(engine.sonar_geometry())
    agent.core = AgentCore(CFG, "rl", 1, "r0", sonars, exchange)
    return host


def test_a_host_takes_the_carried_layout_and_else_reads_the_bytes():
    engine = Engine(CFG.world, 1)
    engine.step()
    frames, layouts = engine.frames_and_layouts(True)
    host = host_of_r0(engine)
    agent = host.agents["r0"]
    key = KEYS.robot("r0").sense
    # Robot r1's bytes with r0's layout: the layout is what the host takes.
    host._take([Inbound("sense", key, frames[1], True, layouts[0])])
    assert agent.pending is not None and agent.pending.data is layouts[0]
    assert agent.pending.x == layouts[0][2]
    agent.pending = None
    host._take([Inbound("sense", key, frames[1], True, None)])
    assert agent.pending is not None
    assert np.array_equal(agent.pending.data[: len(layouts[1])], layouts[1])
    agent.pending = None
    host._take([Inbound("sense", key, b"\x80", True, None)])  # bad bytes, nothing carried
    assert agent.pending is None
    assert host.drops.as_dict() == {"invalid": 1}

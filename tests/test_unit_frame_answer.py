"""agents.host's single-agent ticks over Zenoh: an agent alone whose frames are read and
answered in one compiled call (agents.frame_answer) sends, sample for sample, what it
sends through read_frame and on_view, through decisions, whole seconds, the actuator, a
death, a frame sent again, a bad frame and a simulator that starts over."""

from __future__ import annotations

import numpy as np
import pytest

from agents.host import AgentHost, AgentOptions, _Agent
from simulator.engine import Engine
from swarm.config import load_config
from swarm.frame_layout import frame_width
from swarm.inbox import Inbound, Inbox
from swarm.inproc import InprocNetwork
from swarm.keys import WorldKeys
from swarm.messages import WorldState
from swarm.velocity_wire import read_velocity

CFG = load_config("paper")
KEYS = WorldKeys("single")


class Alone:
    """An AgentHost of one robot wired by hand to an in-process bus whose commands go as
    bytes alone, as over Zenoh; ``one_call``: with its frames answered in one call."""

    def __init__(self, engine: Engine, one_call: bool, mode: str = "rl") -> None:
        self.host = host = AgentHost(CFG, AgentOptions(("r0",), mode, 1, KEYS.world))
        bus = InprocNetwork(verify=False).open("host")
        self.sent = Inbox()
        bus.subscribe(KEYS.everything, self.sent, "sent")  # the commands, the telemetry
        agent = host.agents["r0"] = _Agent(bus, KEYS.robot("r0"), False)
        host._by_sense_key[agent.keys.sense] = agent
        host._start_agent(bus, agent, engine.sonar_geometry(), [])
        for publisher in agent.publishers():
            publisher.carries = False
        host.cmd_batch = None
        host._prepare_batched_ticks()
        host._prepare_frame_ticks()
        if not one_call:
            host._answer_frame = None

    def tick(self, payload: bytes, *more: Inbound) -> list[tuple[str, bytes]]:
        """Hand the host a frame (and ``more`` in the same drain) as its loop does; what
        it sent for it."""
        host = self.host
        host._take([Inbound("sense", KEYS.robot("r0").sense, payload, True), *more])
        host._answer_taken_batch()
        agents = host.due()
        if agents:
            host.finish_tick(host.share_tick(agents))
        return [(item.key, bytes(item.payload)) for item in self.sent.drain()]


def step(engine: Engine, sent: list[tuple[str, bytes]]) -> bool:
    """Apply r0's velocity command, step; whether r0 died."""
    for key, payload in sent:
        if key == KEYS.robot("r0").cmd_vel:
            _, v, w = read_velocity(payload)
            engine.command(0, v, w)
    return any(i == 0 and event.event == "death" for i, event in engine.step())


@pytest.mark.parametrize("mode", ["rl", "random"])
def test_an_agent_alone_sends_in_one_call_what_it_sends_through_on_view(mode):
    engine = Engine(CFG.world, 1)
    fast, slow = Alone(engine, True, mode), Alone(engine, False, mode)
    assert fast.host._answer_frame is not None
    deaths = 0
    for tick in range(1500):
        if tick == 700:
            engine.resources.levels[0, :] = 0.0  # r0 dies at the next step
        frame = engine.frames_and_layouts(False)[0][0]
        sent = fast.tick(frame)
        assert sent == slow.tick(frame), f"tick {tick}"
        commands = (KEYS.robot("r0").cmd_task, KEYS.robot("r0").cmd_vel)
        assert sent[0][0] in commands and commands[1] in [k for k, _ in sent]  # commands first
        if tick % 50 in (0, 3):  # the simulator sends the frame again: the same answer
            again = fast.tick(frame)
            assert again == slow.tick(frame) and again
        if tick == 1200:  # the actuator's state unknown: said again at the next frame
            for alone in (fast, slow):
                alone.host.agents["r0"].core.actuator = None
        if tick == 1201:
            assert sent[0][0] == KEYS.robot("r0").cmd_task
        if tick == 1000:  # a frame that does not decode: a counted drop on both sides
            assert fast.tick(b"\x93\x01") == slow.tick(b"\x93\x01") == []
            assert fast.host.drops.total == slow.host.drops.total == 1
        deaths += step(engine, sent)
    assert deaths >= 1
    # Most ticks in the one call: not the first, nor one showing a death or sent again,
    # nor a decision, a whole second (150) or an actuator's change.
    assert 1100 < fast.host.frame_ticks < 1350
    assert slow.host.frame_ticks == 0
    b, a = fast.host.cores["r0"], slow.host.cores["r0"]
    assert b.hot.tolist() == a.hot.tolist() and b.learner.q == a.learner.q
    assert b.last_frame is not None and a.last_frame is not None
    width = frame_width(a.last_frame.sonar_count, a.last_frame.detection_count)
    assert b.last_frame.data[:width].tolist() == a.last_frame.data[:width].tolist()
    assert b.last_frame.tick == 1499
    # A simulator that starts over: its ticks go back, the agent sees a new world.
    fresh = Engine(CFG.world, 1)
    for _ in range(30):
        frame = fresh.frames_and_layouts(False)[0][0]
        sent = fast.tick(frame)
        assert sent == slow.tick(frame)
        step(fresh, sent)
    assert fast.host.cores["r0"].hot.tolist() == slow.host.cores["r0"].hot.tolist()


def test_two_frames_in_one_drain_and_a_lost_simulator_alike():
    engine = Engine(CFG.world, 1)
    fast, slow = Alone(engine, True), Alone(engine, False)
    frames = []
    for _ in range(40):
        frame = engine.frames_and_layouts(False)[0][0]
        frames.append(frame)
        sent = fast.tick(frame)
        assert sent == slow.tick(frame)
        step(engine, sent)
    # A host that fell behind: two frames in one drain, the older one skipped.
    newer = engine.frames_and_layouts(False)[0][0]
    engine.step()
    newest = engine.frames_and_layouts(False)[0][0]
    more = Inbound("sense", KEYS.robot("r0").sense, newest, True)
    assert fast.tick(newer, more) == slow.tick(newer, more)
    assert fast.host.skipped_frames == slow.host.skipped_frames == 1
    # A frame, then the simulator's token gone in the same drain: not answered.
    engine.step()
    frame = engine.frames_and_layouts(False)[0][0]
    gone = Inbound("sim", KEYS.alive_sim, b"", False)
    assert fast.tick(frame, gone) == slow.tick(frame, gone) == []


def test_not_with_the_exchange_nor_in_process():
    engine = Engine(CFG.world, 1)
    assert Alone(engine, True, "hybrid").host._answer_frame is None
    host = AgentHost(CFG, AgentOptions(("r0",), "rl", 1, KEYS.world))
    bus = InprocNetwork(verify=False).open("host")
    agent = host.agents["r0"] = _Agent(bus, KEYS.robot("r0"), False)
    host._start_agent(bus, agent, engine.sonar_geometry(), [])
    host.cmd_batch = None
    host._prepare_frame_ticks()  # in process the frames come laid out, carried
    assert host._answer_frame is None


def test_frames_held_for_the_call_and_not_answered_are_taken_as_before():
    """A frame held to be answered in one call, then the simulator gone, a stop or the
    world's end in the same drain: taken as it was without the call (its drop counted,
    a frame sent again answered again, a restarted simulator's world seen)."""
    engine = Engine(CFG.world, 1)
    fast, slow = Alone(engine, True), Alone(engine, False)
    gone = Inbound("sim", KEYS.alive_sim, b"", False)
    back = Inbound("sim", KEYS.alive_sim, b"", True)

    def both(payload: bytes, *more: Inbound) -> list[tuple[str, bytes]]:
        sent = fast.tick(payload, *more)
        assert sent == slow.tick(payload, *more)
        assert fast.host.drops.total == slow.host.drops.total
        hot = (fast.host.cores["r0"].hot, slow.host.cores["r0"].hot)
        assert np.array_equal(*hot, equal_nan=True)  # NaN: no last tick, a new world
        return sent

    frames = []
    for _ in range(40):
        frames.append(engine.frames_and_layouts(False)[0][0])
        step(engine, both(frames[-1]))
    assert both(frames[-1], gone)  # sent again: answered again, then the simulator went
    both(frames[-1], back)
    assert both(b"\x93\x01", gone) == [] and fast.host.drops.total == 1
    both(frames[-1], back)
    both(frames[30], gone)  # a restarted simulator's older frame: a new world
    for _ in range(10):
        step(engine, both(engine.frames_and_layouts(False)[0][0], back))
    ended = WorldState("ended", engine.tick, engine.time, 1, 0.1, engine.names, "lockstep", {})
    end = Inbound("world", KEYS.world_state, ended.encode(), True)
    assert both(b"\x93\x02", end) == [] and fast.host.drops.total == 2
    assert fast.host.ended and slow.host.ended

"""agents.host's batched ticks: a host that answers a sense batch in one compiled call
(agents.tick_kernel.hosted_tick) sends, sample for sample, what a host whose agents each
answer their frame alone sends, through decisions, whole seconds, a death, a frame sent
again and a simulator that starts over."""

from __future__ import annotations

import pytest

from agents.host import AgentHost, AgentOptions, _Agent
from simulator.engine import Engine
from swarm.carried import LaidOutBatch, LaidOutCommands
from swarm.config import load_config
from swarm.frame_layout import frame_width
from swarm.inbox import Inbound, Inbox
from swarm.inproc import InprocNetwork
from swarm.keys import WorldKeys
from swarm.messages import CommandBatch, SenseBatch, WorldState, decode

CFG = load_config("paper")
KEYS = WorldKeys("batched")
ROBOTS = ("r0", "r1", "r2")


class Host:
    """An AgentHost wired by hand to an in-process bus, and what it sends."""

    def __init__(
        self, engine: Engine, batched: bool, mode: str = "rl", carries: bool = False
    ) -> None:
        """``carries``: the commands go with their numbers laid out, as in process;
        otherwise bytes alone, as over Zenoh."""
        self.host = AgentHost(CFG, AgentOptions(ROBOTS, mode, 1, KEYS.world))
        bus = InprocNetwork(verify=False).open("host")
        self.sent = Inbox()
        bus.subscribe(KEYS.everything, self.sent, "sent")  # the commands, the telemetry
        host = self.host
        for name in ROBOTS:
            agent = host.agents[name] = _Agent(bus, KEYS.robot(name), True)
            host._start_agent(bus, agent, engine.sonar_geometry(), [])
        host.cmd_batch = bus.publisher(KEYS.cmd_batch(host.host_name))
        host.cmd_batch.carries = carries
        host._prepare_batched_ticks()
        if not batched:
            host._batched = False

    def tick(
        self, payload: bytes, *more: Inbound, laid_out: LaidOutBatch | None = None
    ) -> list[tuple[str, bytes]]:
        """Hand the host a sense batch (and ``more`` in the same drain) as its loop does;
        what it sent for it. ``laid_out``: the batch as it comes in process, its frames
        laid out and no bytes."""
        host = self.host
        if laid_out is not None:
            payload = b""
        host._take([Inbound("batch", KEYS.sense_batch, payload, True, laid_out), *more])
        host._answer_taken_batch()
        agents = host.due()
        if agents:
            host.finish_tick(host.share_tick(agents))
        return [(item.key, bytes(item.payload)) for item in self.sent.drain()]


@pytest.mark.parametrize("mode", ["rl", "random"])
def test_a_batched_host_sends_what_its_agents_alone_send(mode):
    engine = Engine(CFG.world, 1)
    batched, alone = Host(engine, True, mode), Host(engine, False, mode)
    in_process = Host(engine, True, mode, carries=True)  # the batches laid out, both ways
    assert batched.host._batched and not alone.host._batched
    assert batched.host._answerer is not None  # the bytes read and answered in one call
    assert in_process.host._answerer is None
    commands_key = KEYS.cmd_batch(batched.host.host_name)
    telemetry = 0
    deaths_seen = set()  # the ticks whose frames show a death
    for tick in range(1200):
        if tick == 700:
            engine.resources.levels[1, :] = 0.0  # r1 dies at the next step
        engine.frames_and_layouts(True, split=False)
        payload = engine.last_sense_batch()
        sent = batched.tick(payload)
        assert sent == alone.tick(payload), f"tick {tick}"
        assert sent == in_process.tick(payload, laid_out=laid_out(engine)), f"tick {tick}"
        commands = [p for k, p in sent if k == commands_key]
        assert len(commands) == 1 and sent[0][0] == commands_key  # the commands first
        assert decode(CommandBatch, commands[0]).tick == tick
        telemetry += len(sent) - 1
        if tick == 900:  # the simulator sends the tick again: the same answer again
            again = batched.tick(payload)
            assert again == alone.tick(payload) == [(commands_key, commands[0])]
            assert in_process.tick(payload, laid_out=laid_out(engine)) == again
        engine.command_batch(commands[0])
        if any(event.event == "death" for _, event in engine.step()):
            deaths_seen.add(tick + 1)
    assert 701 in deaths_seen
    # Answered alone: the first frame (no last tick to follow) and the frames that show a
    # death (the frame sent again is answered again, not counted). The 120 whole seconds,
    # in which every agent reports, are answered in one call too.
    alone_ticks = {0} | deaths_seen
    batched_ticks = 1200 - len(alone_ticks)
    assert batched.host.batched_ticks == in_process.host.batched_ticks == batched_ticks
    # Over Zenoh the call wrote the command batch itself but where an agent decided.
    assert batched_ticks - 100 < batched.host.written_batches < batched_ticks  # 1138, 1148
    assert in_process.host.written_batches == 0
    assert isinstance(in_process.host.last_batch[1], LaidOutCommands)  # what went, carried
    assert isinstance(batched.host.last_batch[1], bytes)
    assert alone.host.batched_ticks == 0
    assert telemetry > 3 * 120  # decisions between the seconds were reported as well
    for name in ROBOTS:  # the same state in the end, the last frame's too
        b, a = batched.host.cores[name], alone.host.cores[name]
        assert b.hot.tolist() == a.hot.tolist()
        assert b.learner.q == a.learner.q
        assert b.last_frame is not None and a.last_frame is not None
        width = frame_width(a.last_frame.sonar_count, a.last_frame.detection_count)
        assert b.last_frame.data[:width].tolist() == a.last_frame.data[:width].tolist()
    # A simulator that starts over: its ticks go back, every agent sees a new world.
    fresh = Engine(CFG.world, 1)
    for _ in range(30):
        fresh.frames_and_layouts(False, split=False)
        payload = fresh.last_sense_batch()
        sent = batched.tick(payload)
        assert sent == alone.tick(payload)
        fresh.command_batch(sent[0][1])
        fresh.step()
    assert batched.host.batched_ticks == batched_ticks + 30 - 1  # 0: a new world


def laid_out(engine: Engine) -> LaidOutBatch:
    """The batch of the frames the engine laid out last, as the simulator carries it."""
    return LaidOutBatch(engine.tick, engine.time, engine.names, *engine.last_layouts())


@pytest.mark.parametrize("carries", [True, False])
def test_a_batched_host_of_the_exchange_sends_what_its_agents_alone_send(carries):
    """Hybrid mode: a tick in which an agent fuses or asks goes agent by agent; in the
    others every agent shares its state after the one call, as it would alone. In
    process (``carries``) and over Zenoh, where the batch's bytes are read and answered
    in one call (agents.batch_kernel)."""
    engine = Engine(CFG.world, 1)
    batched, alone = Host(engine, True, "hybrid", carries=carries), Host(engine, False, "hybrid")
    assert batched.host._batched and not alone.host._batched
    assert (batched.host._answerer is None) == carries
    events_key = KEYS.robot("r0").exchange_events.rsplit("/", 1)[-1]
    events = 0
    deaths_seen = set()  # the ticks whose frames show a death
    for tick in range(1500):
        if tick == 700:
            engine.resources.levels[1, :] = 0.0  # r1 dies at the next step: it asks all
        engine.frames_and_layouts(True, split=False)
        payload = engine.last_sense_batch()
        sent = batched.tick(payload, laid_out=laid_out(engine) if carries else None)
        assert sent == alone.tick(payload), f"tick {tick}"
        events += sum(key.endswith(events_key) for key, _ in sent)
        engine.command_batch(sent[0][1])
        if any(event.event == "death" for _, event in engine.step()):
            deaths_seen.add(tick + 1)
    assert 701 in deaths_seen and events >= 1
    exchanges = [batched.host.agents[r].core.exchange for r in ROBOTS]
    asks = {t for x in exchanges for t in range(1500) if t % x.period_ticks == x.phase}
    assert len(asks) == 3 * 5  # each agent asks every 300 ticks, at its own phase
    # Alone: the first, the ticks of an ask or of a death, and those in which an agent
    # fuses an offer that a peer left (at most one a fusion event).
    alone_ticks = {0} | asks | deaths_seen
    most = 1500 - len(alone_ticks)
    assert most - events <= batched.host.batched_ticks <= most
    assert alone.host.batched_ticks == 0
    for name in ROBOTS:
        b, a = batched.host.cores[name], alone.host.cores[name]
        assert b.hot.tolist() == a.hot.tolist() and b.exchanges == a.exchanges
        assert b.exchange.snapshots == a.exchange.snapshots


def test_checkpoints_keep_agents_answering_alone(tmp_path):
    engine = Engine(CFG.world, 1)
    host = AgentHost(CFG, AgentOptions(ROBOTS, "rl", 1, KEYS.world, checkpoint_dir=tmp_path))
    bus = InprocNetwork(verify=False).open("host")
    for name in ROBOTS:
        agent = host.agents[name] = _Agent(bus, KEYS.robot(name), True)
        host._start_agent(bus, agent, engine.sonar_geometry(), [])
    host._prepare_batched_ticks()
    assert not host._batched


def batch_of(engine: Engine, robots: tuple[str, ...]) -> bytes:
    """The engine's sense batch of this tick, with the frames of ``robots`` only."""
    frames = dict(zip(engine.names, engine.last_frames()))
    return SenseBatch(engine.tick, engine.time, robots, tuple(frames[r] for r in robots)).encode()


def test_incomplete_ticks_skipped_frames_a_lost_simulator_and_the_end_alike():
    engine = Engine(CFG.world, 1)
    batched, alone = Host(engine, True), Host(engine, False)

    def both(payload: bytes, *more: Inbound) -> list[tuple[str, bytes]]:
        sent = batched.tick(payload, *more)
        assert sent == alone.tick(payload, *more)
        for _, answer in sent[:1]:
            engine.command_batch(answer)
        return sent

    def frames() -> bytes:
        engine.frames_and_layouts(False, split=False)
        return engine.last_sense_batch()

    for _ in range(25):
        both(frames())
        engine.step()
    # A tick whose batch lacks r2: nobody answers yet; the next full batch is answered.
    frames()
    assert both(batch_of(engine, ("r0", "r1"))) == []
    assert len(both(engine.last_sense_batch())) >= 1
    engine.step()
    # Two batches in one drain (a host behind the real-time clock): the newer answered.
    older = frames()
    engine.step()
    newer = frames()
    sent = both(older, Inbound("batch", KEYS.sense_batch, newer, True, None))
    assert decode(CommandBatch, sent[0][1]).tick == engine.tick
    # skipped: r0's and r1's frames of the incomplete tick, then the older batch's three
    assert batched.host.skipped_frames == alone.host.skipped_frames == 2 + 3
    engine.step()
    # The simulator vanishes after its batch came: the batch is not answered.
    gone = Inbound("sim", KEYS.alive_sim, b"", False, None)
    assert both(frames(), gone) == []
    back = Inbound("sim", KEYS.alive_sim, b"", True, None)
    assert len(both(frames(), back)) >= 1
    # A bad batch, then the simulator gone: its drop counted all the same.
    assert both(b"\x93\x01", gone) == []
    assert batched.host.drops.total == alone.host.drops.total == 1
    assert len(both(frames(), back)) >= 1
    engine.step()
    for _ in range(5):
        both(frames())
        engine.step()
    # The world ends after its batch came: nothing more is sent.
    ended = WorldState("ended", engine.tick, engine.time, 1, 0.1, engine.names, "lockstep", {})
    end = Inbound("world", KEYS.world_state, ended.encode(), True, None)
    assert both(b"\x93\x02", end) == []  # a bad batch before the end: counted
    assert batched.host.drops.total == alone.host.drops.total == 2
    batched.host.ended = alone.host.ended = False
    assert both(frames(), end) == []
    assert batched.host.ended and alone.host.ended
    assert batched.host.batched_ticks > 20
    for name in ROBOTS:
        assert batched.host.cores[name].hot.tolist() == alone.host.cores[name].hot.tolist()

"""An agent host: the agents of one or more robots in one process, on one transport.

It knows nothing of the simulator. For each robot it waits for the robot to appear (its
liveliness token), asks for the sonar geometry, declares the agent's token, and then
answers every sense frame with a velocity command. A host of one robot speaks the
robot's own keys (``sense``, ``cmd/vel``, ``cmd/task``); a host of several takes the
world's sense batch and answers each tick with one command batch. Each agent keeps its
own state and random streams (seeded by its robot's name), so hosting changes nothing in
what an agent does: a seeded lockstep run gives the same results either way.

A tick is handled in two phases for all hosted agents: each answers its frame and shares
its state, then each asks its peers if it is time. So hosted agents find each other's
state of the tick, as agents in separate processes do.

A host of a sense batch answers a plain tick (every frame there, after the last, no
death, not a whole second) for all its agents in one compiled call instead
(:func:`agents.tick_kernel.hosted_tick`, :meth:`AgentHost._answer_batch_tick`), unless
its agents exchange knowledge or keep checkpoints; the samples it sends are the same.

The host exits cleanly when the world ends (the world state says so) or on SIGINT or
SIGTERM. A simulator that vanishes without ending its world has crashed: the agents keep
what they learnt, wait, and rejoin the next simulator of the world (resumed from its
checkpoint or afresh).
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents import checkpoint
from agents.batch_kernel import NOT_PLAIN, NOT_READ, BatchAnswerer, CommandLayout
from agents.behaviors import Sonars
from agents.core import AgentCore, AgentOutput, agent_rng
from agents.exchange import KnowledgeExchange, LocalPeers
from agents.frame_answer import NOT_PLAIN as FRAME_NOT_PLAIN
from agents.frame_answer import NOT_READ as FRAME_NOT_READ
from agents.frame_answer import answer_frame
from agents.frames import FAST_MAX_BYTES, BatchReader, FrameView, read_frame
from agents.scheduler import HostScheduler
from agents.tick_kernel import ACTUATOR, HOT_SIZE, RUNNING, hosted_tick
from swarm.bus import Bus, Publisher, ZenohBus
from swarm.carried import LaidOutBatch, LaidOutCommands
from swarm.config import SwarmConfig
from swarm.drops import DropCounter
from swarm.frame_layout import HEAD
from swarm.inbox import Inbound, Inbox
from swarm.jit import entry_point
from swarm.keys import RobotKeys, WorldKeys
from swarm.messages import (
    SCHEMA_VERSION,
    CommandBatch,
    MessageError,
    SonarGeometry,
    WorldState,
    decode,
)
from swarm.transport import Endpoints, StopOnSignal, asks_low_latency, low_latency_if_fits
from swarm.velocity_wire import velocity_bytes, velocity_bytes_of

log = logging.getLogger("swarm.agent")

GEOMETRY_TIMEOUT_S = 2.0
WAIT_LOG_PERIOD_S = 5.0
# A host waits for the frames of all its robots before it answers any; if some never
# come (a broken subscription), it answers the others after this long, and says so.
INCOMPLETE_TICK_S = 2.0
# A host driven by the in-process scheduler looks at its inbox this often itself, for the
# end of the world (or of its simulator).
DRIVEN_CHECK_S = 0.1
# A simulator that ends its world drops its liveliness token as it exits, and the token's
# end can come before the world's "ended" sample: the loss is a warning only if the end
# has not come this long after.
SIM_GONE_GRACE_S = 1.0


@dataclass(frozen=True)
class AgentOptions:
    robots: tuple[str, ...]
    mode: str = "rl"
    seed: int = 1
    world_id: str = "default"
    endpoints: Endpoints = Endpoints()
    batch: bool | None = None  # batched samples; None: when hosting more than one robot
    host: str | None = None  # the name in the command batch key; None: from the robots
    checkpoint_dir: Path | None = None  # save and resume the learning state here
    checkpoint_every_s: float = 60.0  # simulated s between checkpoints (and at exit)


class _Agent:
    """One hosted agent: its robot's keys, its publishers, its core once joined."""

    def __init__(self, bus: Bus, keys: RobotKeys, batch: bool) -> None:
        self.keys = keys
        self.name = keys.name
        self.sense_key = keys.sense  # kept: a bad frame of a batch is dropped under it
        self.telemetry = bus.publisher(keys.telemetry)
        self.cmd_vel: Publisher | None = None
        self.cmd_task: Publisher | None = None
        if not batch:
            self.cmd_vel = bus.publisher(keys.cmd_vel, express=True)
            self.cmd_task = bus.publisher(keys.cmd_task)
        self.core: AgentCore | None = None
        self.pending: FrameView | None = None
        self.robot_alive = False
        self.checkpoint: Path | None = None
        self.checkpoint_time: float | None = None  # simulated s of the last checkpoint
        self.last_answer: tuple[bytes, ...] = ()  # the encoded commands of the last tick

    def publishers(self) -> list[Publisher]:
        return [p for p in (self.telemetry, self.cmd_vel, self.cmd_task) if p is not None]


class AgentHost(StopOnSignal):
    def __init__(
        self, cfg: SwarmConfig, options: AgentOptions, scheduler: HostScheduler | None = None
    ) -> None:
        if not options.robots:
            raise ValueError("an agent host needs at least one robot")
        if len(set(options.robots)) != len(options.robots):
            raise ValueError("a robot is named twice")
        self.cfg = cfg
        self.options = options
        self.keys = WorldKeys(options.world_id)
        for name in options.robots:
            self.keys.robot(name)  # a bad name fails here, before anything is declared
        self.batch = options.batch if options.batch is not None else len(options.robots) > 1
        self.host_name = options.host or f"host-{options.robots[0]}"
        # In process the sense batch comes laid out, and no bytes need be made for it.
        self.inbox = Inbox(carried=("batch",))
        self.drops = DropCounter(log)
        self.local = LocalPeers()
        self.stop_requested = False
        self.agents: dict[str, _Agent] = {}
        self._by_sense_key: dict[str, _Agent] = {}  # each frame's agent in one lookup
        self._batch_reader = BatchReader(options.robots)
        # The agents' hot states, a row each in options.robots' order (AgentCore.hot), and
        # what a batched tick needs besides (_prepare_batched_ticks).
        self._table = np.zeros((len(options.robots), HOT_SIZE))
        self._batched = False  # each sense batch answered in one compiled call if it can
        self._exchanges: list[tuple[KnowledgeExchange, AgentCore]] = []  # hybrid: each agent's
        self._batch_tick: tuple[np.ndarray, np.ndarray] | None = None  # read, not answered
        # Over Zenoh, the batch's bytes, not read yet: read and answered in one call
        # (agents.batch_kernel) if it can.
        self._batch_payload: bytes | None = None
        self._answerer: BatchAnswerer | None = None
        # Over Zenoh, a single agent's frame's bytes, not read yet: read and answered in
        # one call (agents.frame_answer) if it can; the compiled function, once prepared.
        self._frame_payload: tuple[_Agent, bytes] | None = None
        self._answer_frame: Any = None
        self._unsettled_frame: tuple[AgentCore, np.ndarray] | None = None  # see _settle
        self.frame_ticks = 0  # a single agent's ticks answered in that one call
        self._unsettled: np.ndarray | None = None  # the frames of _frames_at: see _settle
        self._any_pending = False  # some agent holds a frame (AgentHost._Agent.pending)
        self.batched_ticks = 0  # answered by _answer_batch_tick
        self.written_batches = 0  # of them, the command batch written in the call too
        self.skipped_frames = 0
        self.sim_gone = False
        self._sim_gone_since: float | None = None  # not yet said: the end may follow
        # The last command batch sent: its bytes, or in process its numbers laid out.
        self.last_batch: tuple[int, bytes | LaidOutCommands] | None = None
        self.last_world_state: tuple[int, float] | None = None
        self.ended = False  # the world said it ended
        self._waiting_since: float | None = None  # first frame of an incomplete tick
        # In process: the scheduler that runs this host's ticks in the simulator's thread.
        self.scheduler = scheduler
        self._wake = threading.Event()

    def request_stop(self, *_: Any) -> None:
        super().request_stop()
        self._wake.set()

    @property
    def cores(self) -> dict[str, AgentCore]:
        self._settle()
        return {n: a.core for n, a in self.agents.items() if a.core is not None}

    # ---- the process ---------------------------------------------------------------------

    def run(self, bus: Bus | None = None) -> int:
        """Run on ``bus`` (closed at the end), or on a Zenoh session of the options."""
        if bus is None:
            bus = ZenohBus.open(self._endpoints(), self.host_name)
        declared: list[Any] = []
        try:
            return self._run(bus, declared)
        finally:
            bus.close(declared)

    def _endpoints(self) -> Endpoints:
        """The options' endpoints; without the low-latency transport where a command
        batch of this host's robots could be larger than it takes (swarm.transport). The
        host's other samples (commands, telemetry, the exchange's) are of a fixed size, or
        nearly: an exchange event lists the weight of each peer fused, 9 bytes each."""
        endpoints = self.options.endpoints
        if not asks_low_latency(endpoints):
            return endpoints
        robots = self.options.robots
        n = len(robots)
        worst = CommandBatch((1 << 63) - 1, robots, (0.0,) * n, (0.0,) * n, (-1,) * n)
        return low_latency_if_fits(endpoints, len(worst.encode()), "command batches", log)

    def _run(self, bus: Bus, declared: list[Any]) -> int:
        k = self.keys
        declared.append(bus.subscribe(k.world_state, self.inbox, "world"))
        declared.append(bus.watch_liveliness(k.alive_sim, self.inbox, "sim"))
        declared.append(bus.watch_liveliness(k.alive_robots, self.inbox, "robot"))
        for name in self.options.robots:
            agent = _Agent(bus, k.robot(name), self.batch)
            self.agents[name] = agent
            self._by_sense_key[agent.keys.sense] = agent
            declared += agent.publishers()
            if not self.batch:
                # A single robot's frames carry its ticks: its owner takes them itself.
                one = len(self.options.robots) == 1
                declared.append(bus.subscribe(agent.keys.sense, self.inbox, "sense", channel=one))
        self.cmd_batch: Publisher | None = None
        if self.batch:
            declared.append(bus.subscribe(k.sense_batch, self.inbox, "batch", channel=True))
            self.cmd_batch = bus.publisher(k.cmd_batch(self.host_name), express=True)
            declared.append(self.cmd_batch)

        geometries = self._join(bus)
        if geometries is None:
            return 0
        scheduler = self.scheduler
        with scheduler.lock if scheduler is not None else contextlib.nullcontext():
            for name, geometry in geometries.items():
                self._start_agent(bus, self.agents[name], geometry, declared)
            self._prepare_batched_ticks()
            self._prepare_frame_ticks()
            if scheduler is not None:
                scheduler.attach(self)  # before the simulator can see a frame answered
        log.info(
            "%s for %s %s live (mode %s, seed %d%s)",
            "agent" if len(self.agents) == 1 else f"{len(self.agents)} agents",
            ", ".join(self.agents),
            "is" if len(self.agents) == 1 else "are",
            self.options.mode,
            self.options.seed,
            ", batched" if self.batch else "",
        )
        end = self._loop() if scheduler is None else self._driven(scheduler)
        self._settle()
        if self._batched:
            log.info(
                "%s: %d ticks answered in one call (%d command batches written in it)",
                self.host_name,
                self.batched_ticks,
                self.written_batches,
            )
        if self._answer_frame is not None:
            log.info("%s: %d frames answered in one call", self.host_name, self.frame_ticks)
        if self.skipped_frames or self.drops.total:
            log.info("skipped %d old frames; dropped %s", self.skipped_frames, self.drops.as_dict())
        if self.inbox.has_channel:
            taken = self.inbox.channel_items
            log.info("%s: %d samples came through the inbox's channel", self.host_name, taken)
        for agent in self.agents.values():
            core = agent.core
            if core is not None and core.last_frame is not None:
                self._save_checkpoint(agent, core.last_frame.time)
                final = core.telemetry(core.last_frame, False, final=True, at=end)
                final.dropped = self.drops.total
                agent.telemetry.put(final.encode())
        return 0

    def _save_checkpoint(self, agent: _Agent, time_s: float) -> None:
        if agent.checkpoint is None or agent.core is None:
            return
        state = checkpoint.snapshot(agent.core, agent.name, self.keys.world, time_s)
        try:
            checkpoint.save(agent.checkpoint, state)
        except OSError as exc:
            log.error("cannot write the checkpoint %s: %s", agent.checkpoint, exc)
            return
        agent.checkpoint_time = time_s

    def _start_agent(
        self, bus: Bus, agent: _Agent, geometry: SonarGeometry, declared: list[Any]
    ) -> None:
        rk, seed = agent.keys, self.options.seed
        exchange = None
        if self.options.mode == "hybrid":
            exchange = KnowledgeExchange(
                bus,
                self.keys,
                rk,
                self.cfg,
                lambda stream, name=rk.name: agent_rng(seed, name, stream),
                self.drops,
                self.local,
            )
            declared.append(exchange)  # undeclared before the session closes
        agent.core = AgentCore(
            self.cfg,
            self.options.mode,
            seed,
            rk.name,
            Sonars.from_geometry(geometry),
            exchange=exchange,
            ticks_per_second=round(1 / self.cfg.world.dt),
            hot=self._table[self.options.robots.index(rk.name)],
        )
        if self.options.checkpoint_dir is not None:
            agent.checkpoint = checkpoint.checkpoint_path(
                self.options.checkpoint_dir, self.keys.world, rk.name
            )
            checkpoint.resume(agent.core, agent.checkpoint, rk.name, self.keys.world)
        declared.append(bus.token(rk.alive_agent))

    # ---- joining -------------------------------------------------------------------------

    def _join(self, bus: Bus) -> dict[str, SonarGeometry] | None:
        """Wait for every robot to appear, then ask for its sonar geometry (Player's
        request). None when asked to stop, or when the world ends before the host joined."""
        geometries: dict[str, SonarGeometry] = {}
        last_log = time.monotonic()
        while not self.stop_requested:
            for name, agent in self.agents.items():
                if agent.robot_alive and name not in geometries:
                    geometry = self._ask_geometry(bus, agent.keys)
                    if geometry is not None:
                        geometries[name] = geometry
                    else:
                        log.info("no sonar geometry from %s yet; asking again", name)
            if len(geometries) == len(self.agents):
                return geometries
            waiting = any(not a.robot_alive for a in self.agents.values())
            item = self.inbox.get(timeout=WAIT_LOG_PERIOD_S if waiting else 0)
            if item is None:
                if waiting and time.monotonic() - last_log >= WAIT_LOG_PERIOD_S:
                    missing = [n for n, a in self.agents.items() if not a.robot_alive]
                    log.info("waiting for robots %s to appear", ", ".join(missing))
                    last_log = time.monotonic()
            elif item.tag == "robot":
                self._on_robot_token(item)
            elif item.tag == "world" and self._world_ended(item.payload):
                log.info("world %s ended before the agents joined", self.keys.world)
                return None
        return None

    def _on_robot_token(self, item: Inbound) -> None:
        agent = self.agents.get(self.keys.robot_of(item.key) or "")
        if agent is not None:
            agent.robot_alive = item.alive

    def _ask_geometry(self, bus: Bus, rk: RobotKeys) -> SonarGeometry | None:
        for key, payload in bus.query([rk.sonar_geometry], None, GEOMETRY_TIMEOUT_S):
            try:
                return decode(SonarGeometry, payload)
            except MessageError as exc:
                self.drops.drop("invalid", key, str(exc))
        return None

    def _world_ended(self, payload: bytes) -> bool:
        try:
            state = decode(WorldState, payload)
        except MessageError as exc:
            self.drops.drop("invalid", self.keys.world_state, str(exc))
            return False
        self.last_world_state = (state.tick, state.time)
        return state.state == "ended"

    # ---- the loop ------------------------------------------------------------------------

    def _loop(self) -> tuple[int, float] | None:
        """Answer ticks until the world ends or a stop; return the end's (tick, time)."""
        while not (self.stop_requested or self.ended):
            timeout = None if self._waiting_since is None else INCOMPLETE_TICK_S
            if self._sim_gone_since is not None:
                timeout = SIM_GONE_GRACE_S if timeout is None else min(timeout, SIM_GONE_GRACE_S)
            first = self.inbox.get(timeout=timeout)
            self._take([first, *self.inbox.drain()] if first is not None else [])
            self._answer_taken_batch()
            agents = self.due()
            if agents:
                self.finish_tick(self.share_tick(agents))
        return self.last_world_state if self.ended else None

    def _driven(self, scheduler: HostScheduler) -> tuple[int, float] | None:
        """In process: the simulator's thread runs this host's ticks (the scheduler);
        this thread waits for the end. It looks at the inbox itself now and then, for an
        end the simulator's thread did not stay to pass on; it never answers a tick, which
        only the simulator's thread does, once the tick's frames are all out."""
        try:
            while not (self.stop_requested or self.ended):
                if not self._wake.wait(DRIVEN_CHECK_S):
                    scheduler.take(self)
        finally:
            scheduler.detach(self)
        return self.last_world_state if self.ended else None

    def take_queued(self, answer: bool = False) -> None:
        """Take what the inbox holds now, without waiting. ``answer``: the scheduler's
        pump, which alone answers ticks in process, answers a sense batch that can be
        answered in one call now: in such a tick no agent asks a peer, and each shares its
        state in the call's wake, before any host's agents ask (HostScheduler.pump)."""
        self._take(self.inbox.drain())
        if answer:
            self._answer_taken_batch()

    def _take(self, items: list[Inbound]) -> None:
        for item in items:
            if self.ended:
                return
            if item.tag == "sense":
                agent = self._by_sense_key.get(item.key)
                self._take_frame(agent, item.key, item.payload, item.carried)
            elif item.tag == "batch":
                self._take_batch(item)
            elif item.tag == "world" and self._world_ended(item.payload):
                log.info("world %s ended; %s exits", self.keys.world, self.host_name)
                self.ended = True
                self._wake.set()
            elif item.tag == "sim":
                self._on_sim_token(item.alive)
        if self._sim_gone_since is not None:
            self._say_if_sim_gone()

    def due(self) -> list[_Agent]:
        """The agents to answer now: all of them once every hosted robot's frame is in;
        those with frames if the others' have not come for INCOMPLETE_TICK_S."""
        if self.stop_requested or self.ended:
            return []
        if not self._any_pending:  # most ticks of a batched host: answered in its one call
            self._waiting_since = None
            return []
        pending = [a for a in self.agents.values() if a.pending is not None]
        if not pending or len(pending) == len(self.agents):
            self._waiting_since = None
            return pending
        if self._waiting_since is None:
            self._waiting_since = time.monotonic()
        elif time.monotonic() - self._waiting_since >= INCOMPLETE_TICK_S:
            missing = [a.name for a in self.agents.values() if a.pending is None]
            log.warning("no frames for %s; answering the others", ", ".join(missing))
            self._waiting_since = None
            return pending
        return []

    def _on_sim_token(self, alive: bool) -> None:
        """A simulator that vanishes without ending its world crashed: the agents stay,
        keep what they learnt, and carry on with the next simulator of this world."""
        if not alive:
            self._take_held()  # taken as the frames were before the simulator went
            self.sim_gone = True
            self._sim_gone_since = time.monotonic()
            self._batch_tick = None
            for agent in self.agents.values():
                agent.pending = None
            self._any_pending = False
        elif self.sim_gone:
            # The same simulator after a network cut, or a new one: a new one's frames go
            # back in time (afresh, or to its checkpoint), and _take_frame sees that.
            log.info("a simulator is back; %s carries on", self.host_name)
            self.sim_gone = False
            self._sim_gone_since = None

    def _say_if_sim_gone(self) -> None:
        """Warn of a simulator gone without ending its world, once SIM_GONE_GRACE_S has
        passed without the end."""
        since = self._sim_gone_since
        if self.ended or since is None or time.monotonic() - since < SIM_GONE_GRACE_S:
            return
        log.warning("the simulator is gone; %s waits for it to come back", self.host_name)
        self._sim_gone_since = None

    def _take_frame(
        self, agent: _Agent | None, key: str, payload: bytes, layout: np.ndarray | None = None
    ) -> None:
        """Keep the newest frame of ``agent``'s robot: when a host falls behind the
        real-time clock, older frames are history. In lockstep there is never more than
        one. ``layout``: in process, the frame as the simulator laid it out (what
        ``read_frame`` would give; swarm.carried)."""
        if agent is None or agent.core is None:
            return
        if self._frame_payload is not None:  # an older frame, not answered: as alone
            older, old_payload = self._frame_payload
            self._frame_payload = None
            self._read_frame(older, older.sense_key, old_payload)
        elif (
            self._answer_frame is not None
            and agent.pending is None
            and layout is None
            and type(payload) is bytes
            and len(payload) <= FAST_MAX_BYTES
        ):
            self._frame_payload = (agent, payload)  # read and answered in one call (_loop)
            return
        if type(layout) is np.ndarray:
            self._take_view(agent, key, FrameView(layout))
        else:
            self._read_frame(agent, key, payload)

    def _read_frame(self, agent: _Agent, key: str, payload: bytes) -> None:
        try:
            frame = read_frame(payload)
        except MessageError as exc:
            self.drops.drop("invalid", key, str(exc))
            return
        self._take_view(agent, key, frame)

    def _take_view(self, agent: _Agent, key: str, frame: FrameView) -> None:
        assert agent.core is not None
        self._settle()
        if frame.sonar_count != len(agent.core.sonars.cos):
            self.drops.drop("invalid", key, "sonar count differs from the geometry")
            return
        if agent.pending is not None:
            self.skipped_frames += 1
            if frame.tick <= agent.pending.tick:
                return  # older than the one waiting (a stale or replayed sample)
        last = agent.core.last_frame
        if last is not None and frame.tick == last.tick and agent.pending is None:
            self._answer_again(agent, frame.tick)  # the simulator sent it again
            return
        if last is not None and frame.tick <= last.tick:
            agent.core.new_world()  # a restarted simulator, seen before its token
        agent.pending = frame
        self._any_pending = True

    def _take_batch(self, item: Inbound) -> None:
        older = self._batch_tick is not None or self._batch_payload is not None
        if older:
            self._take_unanswered()  # an older batch, not answered: as alone
        one_call = not older and self._batched and not self._any_pending
        laid_out = item.carried  # in process, the frames in their layout (swarm.carried)
        if type(laid_out) is LaidOutBatch:
            read = self._batch_reader.laid_out(laid_out)
            if one_call:
                self._batch_tick = read
            else:
                self._take_views(read)
            return
        if one_call and self._answerer is not None and type(item.payload) is bytes:
            self._batch_payload = item.payload  # read and answered in one call (_loop)
            return
        self._take_payload(item.payload, item.key, one_call)

    def _take_unanswered(self) -> None:
        older, payload = self._batch_tick, self._batch_payload
        self._batch_tick = self._batch_payload = None
        if older is not None:
            self._take_views(older)
        if payload is not None:
            self._take_payload(payload, self.keys.sense_batch, False)

    def _take_payload(self, payload: bytes, key: str, one_call: bool) -> None:
        """A sense batch's bytes: read by the compiled passes and kept to be answered in
        one call (``one_call``, where they read it), or each agent taking its frame as
        alone (a bad frame's precise error counted as a drop)."""
        if one_call:
            read = self._batch_reader.read_all(payload)
            if read is not None:
                self._batch_tick = read  # answered in one call if it can (_loop)
                return
        try:
            frames = self._batch_reader.read(payload)
        except MessageError as exc:
            self.drops.drop("invalid", key, str(exc))
            return
        for name, frame in frames:
            agent = self.agents.get(name)
            if agent is None or agent.core is None:
                continue
            if isinstance(frame, MessageError):
                self.drops.drop("invalid", agent.sense_key, str(frame))
            else:
                self._take_view(agent, agent.sense_key, frame)

    # ---- batched ticks ------------------------------------------------------------------

    def _prepare_batched_ticks(self) -> None:
        """Answer each sense batch with one compiled call for all agents (hosted_tick),
        but not with checkpoints, whose times each agent keeps. With the knowledge
        exchange, a tick is answered so only when no agent fuses or asks in it (most
        ticks: an agent asks every exchange period); its agents then share their state
        of the tick after the call, as each would after its answer (share_tick)."""
        cores = [self.agents[name].core for name in self.options.robots]
        if not self.batch or self.options.checkpoint_dir is not None:
            return
        if any(c is None for c in cores):
            return
        exchanges = [(c.exchange, c) for c in cores if c is not None and c.exchanging]
        if not all(isinstance(x, KnowledgeExchange) for x, _ in exchanges):
            return
        if exchanges and len(exchanges) != len(cores):
            return  # a host's agents are all of one mode
        if len({x.period_ticks for x, _ in exchanges}) > 1:
            return  # one configuration's: never
        self._exchanges = exchanges
        n = len(cores)
        sonars = [c.sonars for c in cores if c is not None]
        width = max(len(s.cos) for s in sonars)
        self._sonar_cos = np.zeros((n, width))
        self._sonar_sin = np.zeros((n, width))
        self._sonar_counts = np.array([len(s.cos) for s in sonars], dtype=np.int64)
        for i, s in enumerate(sonars):
            self._sonar_cos[i, : len(s.cos)] = s.cos
            self._sonar_sin[i, : len(s.sin)] = s.sin
        first = cores[0]  # every agent's are the same: made from the host's configuration
        assert first is not None
        self._gains = first._gains
        self._full, self._timeout = first._full, first._timeout
        self._ticks_per_second = first.ticks_per_second
        self._answer = np.zeros((n, 4))  # hosted_tick's: status, state, x, y
        # The ticks at which an agent asks its peers (none without the exchange).
        self._ask_period = exchanges[0][0].period_ticks if exchanges else 0
        self._ask_phases = np.array([x.phase for x, _ in exchanges], dtype=np.int64)
        self._frames_at = np.zeros((n, 2), dtype=np.int64)  # start, size in out
        self._deciders = np.zeros(n, dtype=np.int64)
        self._names = tuple(self.options.robots)
        self._batched = True
        none = np.zeros((0, 5), dtype=np.int64)  # compiled or loaded now, not at a tick
        self._hosted_tick(np.zeros(1), none, np.zeros((n, 2)), np.zeros(n, dtype=np.int64))
        # Over Zenoh, the sense batch's bytes are read and answered in one call, with the
        # command batch's bytes written in it if they are CommandBatch.encode's (in
        # process, the batches go as arrays).
        carries = self.cmd_batch is None or self.cmd_batch.carries
        layout = CommandLayout(self.options.robots)
        if layout.ok and not carries:
            answerer = BatchAnswerer(layout)
            answerer(b"", *self._answer_args(answerer))  # compiled or loaded now: NOT_READ
            self._answerer = answerer

    def _tick_args(self, commands: np.ndarray, tasks: np.ndarray) -> tuple[Any, ...]:
        """hosted_tick's arguments after the frames: the same objects at every tick (the
        scalars made so by their conversion), for answer_batch's compiled function too."""
        return (
            self._table,
            self._sonar_cos,
            self._sonar_sin,
            self._sonar_counts,
            self._gains,
            float(self._full),
            float(self._timeout),
            int(self._ask_period),
            self._ask_phases,
            self._answer,
            commands,
            tasks,
            self._frames_at,
            self._deciders,
        )

    def _hosted_tick(
        self, out: np.ndarray, matches: np.ndarray, commands: np.ndarray, tasks: np.ndarray
    ) -> tuple[float, int]:
        return hosted_tick(out, matches, *self._tick_args(commands, tasks))

    def _answer_args(self, answerer: BatchAnswerer) -> tuple[tuple[Any, ...], tuple[Any, ...]]:
        args = self._tick_args(answerer.commands, answerer.tasks)
        return self._batch_reader.kernel_args(), args

    def _answer_taken_batch(self) -> None:
        """Answer the sense batch taken last, or a single agent's frame taken to be answered
        in one call, unless the host stops or its world ended."""
        if self.stop_requested or self.ended:
            self._take_held()
            return
        if self._batch_tick is not None:
            self._answer_batch_tick()
        elif self._batch_payload is not None:
            self._answer_batch_payload()
        elif self._frame_payload is not None:
            self._answer_frame_payload()

    def _take_held(self) -> None:
        """Take the bytes held to be answered in one call as they would have been taken
        without it, when they will not be answered (the world ended, a stop, the
        simulator gone): their drops counted, a frame sent again answered again, a
        restarted simulator's world seen."""
        if self._batch_payload is not None:
            payload, self._batch_payload = self._batch_payload, None
            self._take_payload(payload, self.keys.sense_batch, True)
        if self._frame_payload is not None:
            (agent, payload), self._frame_payload = self._frame_payload, None
            self._read_frame(agent, agent.sense_key, payload)

    # ---- a single agent's ticks ------------------------------------------------------------

    def _prepare_frame_ticks(self) -> None:
        """Over Zenoh, read and answer a single agent's frames in one compiled call
        (agents.frame_answer): not with the knowledge exchange, whose hooks see each
        frame, nor with checkpoints, whose times each tick keeps (as batched ticks)."""
        if self.batch or len(self.agents) != 1 or self.options.checkpoint_dir is not None:
            return
        agent = next(iter(self.agents.values()))
        core = agent.core
        if core is None or core.exchanging or agent.cmd_vel is None or agent.cmd_vel.carries:
            return
        args = (b"", np.empty(1), SCHEMA_VERSION, *self._frame_args(core))
        run = entry_point(answer_frame, args)
        run(*args)  # compiled or loaded now, not at a tick: NOT_READ
        self._answer_frame = run

    @staticmethod
    def _frame_args(core: AgentCore) -> tuple[Any, ...]:
        """answer_frame's arguments after the frame's: the same objects at every tick."""
        gains, full, timeout = core._gains, float(core._full), float(core._timeout)
        return (core.hot, core._sonar_cos, core._sonar_sin, gains, full, timeout)

    def _answer_frame_payload(self) -> None:
        """A single agent's frame read and answered in one call: its velocity command
        sent from the call's answer where the action runs on, in a tick that is not a
        whole second, with the actuator as it was; the rest as ``on_view`` goes on after
        ``agent_tick`` (``conclude``), and a frame that is not plain as alone."""
        assert self._frame_payload is not None
        agent, payload = self._frame_payload
        self._frame_payload = None
        core, key = agent.core, agent.sense_key
        assert core is not None and agent.cmd_vel is not None
        data = np.empty(HEAD + len(payload))  # as read_frame: new, the views outlive it
        args = (payload, data, SCHEMA_VERSION, *self._frame_args(core))
        status, tick, state, v, w, actuator = self._answer_frame(*args)
        if status == FRAME_NOT_READ:
            self._read_frame(agent, key, payload)
            return
        if status == FRAME_NOT_PLAIN:
            self._take_view(agent, key, FrameView(data))
            return
        tick = int(tick)
        if (
            status == RUNNING
            and tick % core.ticks_per_second != 0
            and core.hot[ACTUATOR] == (1.0 if actuator else 0.0)
        ):
            velocity = velocity_bytes_of(tick, v, w)
            agent.cmd_vel.put(velocity)
            agent.last_answer = (b"", velocity)
            self._unsettled_frame = (core, data)  # made only when read (_settle)
            self.frame_ticks += 1
            return
        self._unsettled_frame = None  # older than this frame, which conclude keeps
        frame = FrameView(data)
        self.finish_tick([(agent, frame, core.conclude(frame, status, state, v, w, actuator))])

    def _answer_batch_payload(self) -> None:
        """Read and answer the sense batch's bytes taken last in one compiled call
        (agents.batch_kernel), its command batch's bytes written in it when no agent
        decides; what it does not answer, each agent answers as alone."""
        payload, answerer = self._batch_payload, self._answerer
        assert payload is not None and answerer is not None
        self._batch_payload = None
        if self._exchanges and self._exchange_holds():
            self._take_payload(payload, self.keys.sense_batch, False)
            return
        answered = answerer(payload, *self._answer_args(answerer))
        if answered.status == NOT_READ:
            self._take_payload(payload, self.keys.sense_batch, False)
        elif answered.status == NOT_PLAIN:
            self._take_views((answered.frames, answered.matches))
        else:
            commands, tasks = answerer.commands, answerer.tasks
            self._finish_batch_tick(
                answered.frames, answered.tick, answered.deciding, commands, tasks, answered.encoded
            )

    def _answer_batch_tick(self) -> None:
        """Answer the sense batch read last in one compiled call (hosted_tick); when it
        is not a plain tick, each agent takes its frame as alone (due, share_tick)."""
        assert self._batch_tick is not None
        out, matches = self._batch_tick
        self._batch_tick = None
        if self._exchanges and self._exchange_holds():
            self._take_views((out, matches))
            return
        # New at every tick: in process they go to the simulator as they are.
        n = len(self._answer)
        commands, tasks = np.empty((n, 2)), np.empty(n, dtype=np.int64)
        tick, deciding = self._hosted_tick(out, matches, commands, tasks)
        if tick < 0:
            self._take_views((out, matches))
            return
        self._finish_batch_tick(out, tick, deciding, commands, tasks, None)

    def _finish_batch_tick(
        self,
        out: np.ndarray,
        tick: float,
        deciding: int,
        commands: np.ndarray,
        tasks: np.ndarray,
        encoded: bytes | None,
    ) -> None:
        """The rest of a tick that hosted_tick answered: the decisions and reports in
        Python, the exchange's shares, then the command batch (``encoded``: its bytes,
        written already when no agent decided) and the telemetry."""
        assert self.cmd_batch is not None
        answer = self._answer
        self.batched_ticks += 1
        self._unsettled = out
        self._waiting_since = None
        reports = []
        frames_at = self._frames_at
        deciders = self._deciders[:deciding].tolist() if deciding else []
        second = tick % self._ticks_per_second == 0  # every agent reports
        robots = self.options.robots
        for i in range(len(robots)) if second else deciders:  # Python's part
            agent = self.agents[robots[i]]
            core = agent.core
            assert core is not None
            start, size = frames_at[i].tolist()
            frame = FrameView(out[start : start + size])
            status = int(answer[i, 0])
            if status == RUNNING:  # only its report: the kernel answered the rest
                reports.append((agent, core.report(frame)))
                continue
            decided = core.conclude(frame, status, int(answer[i, 1]), 0.0, 0.0, False)
            commands[i, 0], commands[i, 1] = decided.velocity.v, decided.velocity.w
            tasks[i] = -1 if decided.task is None else int(decided.task.on)
            if decided.telemetry is not None:
                reports.append((agent, decided.telemetry))
        if self._exchanges:
            at = int(tick)
            for (exchange, core), row in zip(self._exchanges, answer.tolist()):
                exchange.share_at(core, at, row[2], row[3])
        if encoded is not None and not self.cmd_batch.carries:
            self.cmd_batch.put(encoded)
            self.last_batch = (int(tick), encoded)
            self.written_batches += 1
        else:
            laid_out = LaidOutCommands(int(tick), self._names, commands, tasks)
            if self.cmd_batch.carries:  # in process: the numbers as they are (swarm.carried)
                self.cmd_batch.put_carried(laid_out, laid_out.encode)
                self.last_batch = (laid_out.tick, laid_out)
            else:
                payload = laid_out.encode()
                self.cmd_batch.put(payload)
                self.last_batch = (laid_out.tick, payload)
        for agent, telemetry in reports:
            telemetry.dropped = self.drops.total
            agent.telemetry.put_carried(telemetry, telemetry.encode)

    def _exchange_holds(self) -> bool:
        """Whether an agent's exchange acts at this tick whatever it is (it fuses an
        offer left during the last tick, or asks after a death), which its hooks do agent
        by agent; the ticks of its phase, when it asks too, are hosted_tick's to see."""
        return any(exchange.pending or exchange.death_pending for exchange, _ in self._exchanges)

    def _take_views(self, read: tuple[np.ndarray, np.ndarray]) -> None:
        """Each agent takes its frame of a batch read by BatchReader.read_all as alone."""
        for name, frame in self._batch_reader.views(*read):
            agent = self.agents[name]
            if agent.core is not None and isinstance(frame, FrameView):
                self._take_view(agent, agent.sense_key, frame)

    def _settle(self) -> None:
        """A batched tick leaves each agent's last frame unset, and a single agent's tick
        answered in one call its agent's: it is only read apart from ticks (a frame taken
        as alone, the end, ``cores``), and made then."""
        single = self._unsettled_frame
        if single is not None:
            self._unsettled_frame = None
            single[0].last_frame = FrameView(single[1])
        out = self._unsettled
        if out is None:
            return
        self._unsettled = None
        for name, (start, size) in zip(self.options.robots, self._frames_at.tolist()):
            core = self.agents[name].core
            assert core is not None  # batched ticks are only for hosts of joined agents
            core.last_frame = FrameView(out[start : start + size])

    def _answer_again(self, agent: _Agent, tick: int) -> None:
        """The same commands again for a frame answered already: the simulator sends a
        frame again when its answer did not come (lost in a reconnection)."""
        if self.cmd_batch is not None:
            if self.last_batch is not None and self.last_batch[0] == tick:
                sent = self.last_batch[1]
                if isinstance(sent, LaidOutCommands):
                    self.cmd_batch.put_carried(sent, sent.encode)
                else:
                    self.cmd_batch.put(sent)
                self.last_batch = (tick - 1, b"")  # once per tick, not once per robot
            return
        publishers = (agent.cmd_task, agent.cmd_vel)
        for pub, payload in zip(publishers, agent.last_answer):
            if pub is not None and payload:
                pub.put(payload)

    def share_tick(self, agents: list[_Agent]) -> list[tuple[_Agent, FrameView, AgentOutput]]:
        """The first half of a tick: each agent answers its frame and shares its state.

        Then :meth:`finish_tick`: each asks its peers if it is time, then the commands go
        out. In lockstep the world cannot step past this tick until every exchange of the
        tick is over, which keeps the exchange deterministic. In process, the scheduler
        runs the first half of every host before the second half of any."""
        answers = []
        for agent in agents:
            core, frame = agent.core, agent.pending
            assert core is not None and frame is not None
            answers.append((agent, frame, core.on_view(frame)))
            if core.exchanging:
                core.exchange.share(core, frame)
        return answers

    def finish_tick(self, answers: list[tuple[_Agent, FrameView, AgentOutput]]) -> None:
        """The commands first, the simulator's next step waits on them; then the telemetry
        and the checkpoints, which the host sends while the simulator steps."""
        for agent, frame, _ in answers:
            assert agent.core is not None
            if agent.core.exchanging:
                agent.core.exchange.ask(agent.core, frame)
        for agent, _, _ in answers:
            agent.pending = None
        self._any_pending = any(agent.pending is not None for agent in self.agents.values())
        for agent, _, out in answers:
            if agent.cmd_vel is not None and agent.cmd_task is not None:
                task = out.task.encode() if out.task is not None else b""
                velocity = velocity_bytes(out.velocity)
                if task:
                    agent.cmd_task.put(task)
                agent.cmd_vel.put_with(velocity, out.velocity)
                agent.last_answer = (task, velocity)
        if self.cmd_batch is not None:
            names, v, w, task = [], [], [], []
            for agent, _, out in answers:
                names.append(agent.name)
                v.append(out.velocity.v)
                w.append(out.velocity.w)
                task.append(-1 if out.task is None else int(out.task.on))
            tick = answers[0][1].tick
            batch = CommandBatch(tick, tuple(names), tuple(v), tuple(w), tuple(task))
            payload = batch.encode()
            self.cmd_batch.put(payload)
            self.last_batch = (batch.tick, payload)
        every = self.options.checkpoint_every_s
        for agent, frame, out in answers:
            if out.telemetry is not None:
                out.telemetry.dropped = self.drops.total
                agent.telemetry.put_carried(out.telemetry, out.telemetry.encode)
            if agent.checkpoint is not None:
                if agent.checkpoint_time is None:
                    agent.checkpoint_time = frame.time
                elif frame.time - agent.checkpoint_time >= every - 1e-9:
                    self._save_checkpoint(agent, frame.time)


def run_agents(cfg: SwarmConfig, options: AgentOptions) -> int:
    """Run a host's agents until their world ends or a signal; return the exit code."""
    host = AgentHost(cfg, options)
    host.install_signal_handlers()
    return host.run()

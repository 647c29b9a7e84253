"""The simulator's Zenoh face: each robot's driver key space, the clock and the world loop.

Two clocks drive the world:
- lockstep: each tick publishes every robot's sense frame and waits until every live
  agent has answered it with a velocity command, then steps. An agent's liveliness token
  decides whether it is waited for: when it goes, the world stops waiting (the robot's
  watchdog stops it), and when an agent for that robot comes back it is waited for again
  from the next tick on.
- real time with a factor: ticks are paced by the wall clock and use the latest command.

Sense frames go out per robot (``robot/NAME/sense``) and, for agent hosts that drive
several robots, as one batch of all robots (``batch/sense``), each only while somebody
subscribes. A host answers with one command batch. The driver speaks to a
:class:`~swarm.bus.Bus`: a Zenoh session, or an in-memory one (``--transport inproc``).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from operator import attrgetter
from pathlib import Path
from typing import Any

import numpy as np

from simulator.checkpoint import load_engine, save_engine
from simulator.engine import Engine
from simulator.sample_bound import largest_sample
from swarm.bus import Bus, Publisher, ZenohBus
from swarm.carried import DecodedStatusBatch, LaidOutBatch, LaidOutCommands
from swarm.config import SwarmConfig, config_to_dict
from swarm.drops import DropCounter
from swarm.frame_layout import EXACT
from swarm.inbox import Inbound, Inbox
from swarm.keys import RobotKeys, WorldKeys
from swarm.messages import (
    Clock,
    CommandBatch,
    MessageError,
    SimHealth,
    StatusBatch,
    TaskCommand,
    VelocityCommand,
    WorldState,
    decode,
)
from swarm.transport import Endpoints, StopOnSignal, asks_low_latency, low_latency_if_fits
from swarm.velocity_wire import read_velocity

log = logging.getLogger("swarm.sim")

WAIT_LOG_PERIOD_S = 5.0
# Lockstep: a tick's frame goes again to a robot whose answer has not come after this
# long. After a reconnection an agent's token can reach us before its subscription, so
# the frame went to nobody; a duplicate is harmless (the agent answers it again).
RESEND_S = 1.0
ROUTER_CHECK_S = 1.0
LAG_LOG_PERIOD_S = 10.0  # wall s between two warnings of a real-time schedule reset


# On the slow path (a command batch that simulator.command_batches does not read), batches
# of up to this many commands are applied one by one: for a few robots, numpy's array
# calls cost more than the commands (4.4 against 2.7 us for three).
SMALL_BATCH = 8


@dataclass(frozen=True)
class SimOptions:
    world_id: str = "default"
    seed: int = 1
    duration: float | None = None  # simulated s; None: until stopped
    rtf: float | None = None  # None: lockstep; else real-time factor
    wait_for_agents: bool = True  # lockstep: start when every robot has an agent
    observers: tuple[str, ...] = ()  # liveliness names to wait for before the first step
    endpoints: Endpoints = Endpoints()
    checkpoint: Path | None = None  # save the world here, and resume it from here
    checkpoint_every_s: float = 60.0  # simulated s between checkpoints (also at the end)
    fresh: bool = False  # start afresh even if the checkpoint exists


class _RobotFace:
    """The publishers of one robot's driver key space."""

    STREAMS = ("odom", "sonar", "fiducials", "power", "task_state")

    def __init__(self, bus: Bus, keys: RobotKeys) -> None:
        self.keys = keys
        self.sense = bus.publisher(keys.sense, express=True)
        self.status = bus.publisher(keys.status)
        self.event = bus.publisher(keys.event)
        # Driver-style streams are encoded only while somebody subscribes to them.
        self.streams: dict[str, Publisher] = {
            name: bus.publisher(getattr(keys, name)) for name in self.STREAMS
        }

    def refresh_matching(self) -> None:
        """Ask the transport now whether each stream has a subscriber, instead of waiting
        for its listener: before the first step, so that an observer misses no early
        sample, and when an agent comes (its subscription precedes its token)."""
        self.sense.refresh()
        self.status.refresh()
        for pub in self.streams.values():
            pub.refresh()

    def undeclare(self) -> None:
        for pub in (self.sense, self.status, self.event, *self.streams.values()):
            pub.undeclare()


_MATCHING = attrgetter("matching")


class SimDriver(StopOnSignal):
    """Runs one world on a Zenoh session until its duration is reached or it is stopped."""

    def __init__(self, cfg: SwarmConfig, options: SimOptions) -> None:
        self.cfg = cfg
        self.options = options
        self.engine = self._make_engine()
        self.keys = WorldKeys(options.world_id)
        # In process a batched host's commands come laid out, and need no bytes.
        self.inbox = Inbox(carried=("batch",))
        self.drops = DropCounter(log)
        self.schedule_resets = 0  # real time: ticks that ended too late to catch up
        self._reset_logged_at = -math.inf
        self.live_agents: set[str] = set()
        self.live_observers: set[str] = set()
        self.stop_requested = False
        self.ticks_per_second = round(1.0 / cfg.world.dt)
        d = options.duration
        self._end_tick = None if d is None else round(d / cfg.world.dt)  # _done, every tick
        # Each robot's velocity command key: the sample of every robot at every tick.
        self._velocity_keys = {
            self.keys.robot(name).cmd_vel: (name, i) for i, name in enumerate(self.engine.names)
        }
        self._tick_frames: list[bytes] | None = None  # this tick's, if split out
        # The rows a host's last batch answered for, and their names (_on_batch).
        self._answered: tuple[list[int], tuple[str, ...]] = ([], ())
        self.faces = []

    @property
    def faces(self) -> list[_RobotFace]:
        """Each robot's publishers (and subscriptions), once declared."""
        return self._faces

    @faces.setter
    def faces(self, faces: list[_RobotFace]) -> None:
        self._faces = faces
        # Looked at every tick: who takes a robot's frames, or a driver-style stream.
        self._senses = [face.sense for face in faces]
        self._streams = [pub for face in faces for pub in face.streams.values()]
        self._takers_seen = (-1, False, False)  # _takers' count of changes, and its answer

    def _takers(self) -> tuple[bool, bool]:
        """Whether anybody takes a robot's own frames, and a driver-style stream: looked
        at again only when some publisher's ``matching`` changed (Bus.matching_changes)."""
        changes = self.bus.matching_changes[0]  # before the flags (see swarm.bus.Bus)
        seen = self._takers_seen
        if seen[0] != changes:
            seen = (changes, any(map(_MATCHING, self._senses)), any(map(_MATCHING, self._streams)))
            self._takers_seen = seen
        return seen[1], seen[2]

    def _make_engine(self) -> Engine:
        """A new world, or the one saved in the checkpoint (CheckpointError if it is bad:
        the user decides, with --fresh, to throw it away)."""
        path = self.options.checkpoint
        if path is None or self.options.fresh or not Path(path).exists():
            return Engine(self.cfg.world, self.options.seed)
        engine = load_engine(path, self.cfg.world, self.options.seed)
        log.info("resumed the world from %s at t=%.1f s (tick %d)", path, engine.time, engine.tick)
        return engine

    def _save_checkpoint(self) -> None:
        if self.options.checkpoint is None:
            return
        try:
            save_engine(self.engine, self.options.checkpoint, self.options.seed)
        except OSError as exc:
            log.error("cannot write the checkpoint %s: %s", self.options.checkpoint, exc)

    # ---- the process ---------------------------------------------------------------------

    def run(self, bus: Bus | None = None) -> int:
        """Run on ``bus`` (closed at the end), or on a Zenoh session of the options."""
        if bus is None:
            bus = ZenohBus.open(self._endpoints(), "sim")
        declared: list[Any] = []
        faces: list[_RobotFace] = []
        try:
            self._declare(bus, declared, faces)
            self.faces = faces
            self._wait_for_start()
            self._world_state("running")
            if self.options.rtf is None:
                self._run_lockstep()
            else:
                self._run_realtime(self.options.rtf)
            self._publish_status(final=True)
            self._save_checkpoint()
            self._world_state("ended")
            self.inbox.idle()  # in process: agent hosts driven by this thread see the end
            log.info(
                "world %s ended at t=%.1f s (tick %d); drops: %s",
                self.keys.world,
                self.engine.time,
                self.engine.tick,
                self.drops.as_dict() or 0,
            )
            if self.schedule_resets:
                log.warning(
                    "real time: %d ticks ended too late to catch up; the world ran slower "
                    "than --rtf %g asked",
                    self.schedule_resets,
                    self.options.rtf,
                )
            if self.channel_tag is not None:
                taken = self.inbox.channel_items
                log.info(
                    "%d samples came through the inbox's channel (%s)", taken, self.channel_tag
                )
            return 0
        finally:
            bus.close([*declared, *faces])

    def _declare(self, bus: Bus, declared: list[Any], faces: list[_RobotFace]) -> None:
        keys = self.keys
        self.clock_pub = bus.publisher(keys.clock)
        self.world_pub = bus.publisher(keys.world_state)
        self.health_pub = bus.publisher(keys.sim_health)
        declared.append(self.health_pub)
        self.batch_pub = bus.publisher(keys.sense_batch, express=True)
        self.status_batch_pub = bus.publisher(keys.status_batch)
        declared += [self.clock_pub, self.world_pub, self.batch_pub, self.status_batch_pub]

        geometry = self.engine.sonar_geometry().encode()
        for name in self.engine.names:
            rk = keys.robot(name)
            faces.append(_RobotFace(bus, rk))
            declared.append(bus.queryable(rk.sonar_geometry, lambda _, g=geometry: g))
        self.bus = bus
        self.inputs: list[Any] = []
        self.channel_tag: str | None = None
        self._declare_inputs()
        declared.append(self)  # its inputs are undeclared with the rest
        declared.append(bus.token(keys.alive_sim))
        for name in self.engine.names:
            declared.append(bus.token(keys.alive_robot(name)))

    def _declare_inputs(self) -> None:
        """What the simulator listens to: commands and the agents' and observers' tokens."""
        keys, bus = self.keys, self.bus
        self.inputs = [
            *self._command_inputs(),
            bus.watch_liveliness(keys.alive_agents, self.inbox, "agent"),
            bus.watch_liveliness(keys.alive_observers, self.inbox, "observer"),
        ]
        self.routers_checked = time.monotonic()

    def _command_inputs(self) -> list[Any]:
        """The subscriptions of the robots' commands and of the hosts' command batches; the
        one of :attr:`channel_tag` is the inbox's channel (swarm.inbox)."""
        keys, bus, tag = self.keys, self.bus, self.channel_tag
        return [
            bus.subscribe(keys.all_commands, self.inbox, "cmd", channel=tag == "cmd"),
            bus.subscribe(keys.all_cmd_batches, self.inbox, "batch", channel=tag == "batch"),
        ]

    _CHANNELS = {
        "cmd": "robots' frames: the robots' commands are the inbox's channel",
        "batch": "sense batches: the command batches are the inbox's channel",
    }

    def _choose_channel(self) -> None:
        """In lockstep, before the first tick: the subscription that the agents answer
        through becomes the inbox's channel, the command batches when every agent takes a
        sense batch, the robots' commands when each takes its robot's frames, neither for
        a mix. It only makes the ticks cheaper; every subscription delivers either way."""
        if not self.bus.channels:
            return
        per_robot = any(face.sense.matching for face in self.faces)
        batched = self.batch_pub.matching
        if per_robot == batched:
            takers = "both robots' frames and batches" if per_robot else "no frames yet"
            log.info("subscribers take %s: the inbox has no channel", takers)
            return
        self.channel_tag = "cmd" if per_robot else "batch"
        log.info("subscribers take %s", self._CHANNELS[self.channel_tag])
        # No command is on its way before the first tick; were one, the new subscription,
        # declared first, would deliver it, at worst twice (a command applies the same twice).
        old = self.inputs[:2]
        self.inputs[:2] = self._command_inputs()
        for entity in reversed(old):
            entity.undeclare()

    def _check_routers(self) -> None:
        """Once a second, behind a router: ask which agents are alive, and if the token
        watch missed one (Zenoh 1.x does not always re-deliver tokens to a client whose
        router was restarted), declare the inputs again and take the agent in."""
        now = time.monotonic()
        if now - self.routers_checked < ROUTER_CHECK_S:
            return
        self.routers_checked = now
        if not self.bus.routers():
            return
        alive = self.bus.live_tokens(self.keys.alive_agents)
        missed = {k for k in alive if self.keys.robot_of(k) not in self.live_agents}
        if not missed:
            return
        log.warning("the token watch missed %s: declaring the inputs again", sorted(missed))
        self.undeclare()
        self._declare_inputs()
        for key in sorted(missed):
            self._handle(Inbound("agent", key, b"", True))

    def undeclare(self) -> None:
        for entity in reversed(self.inputs):
            entity.undeclare()
        self.inputs = []

    def _endpoints(self) -> Endpoints:
        """The options' endpoints; without the low-latency transport where one of this
        world's samples could be larger than it takes (swarm.transport)."""
        endpoints = self.options.endpoints
        if not asks_low_latency(endpoints):
            return endpoints
        largest = largest_sample(self.engine, self._world_state_message("running").encode())
        return low_latency_if_fits(endpoints, largest, "samples of this world", log)

    def _world_state(self, state: str) -> None:
        self.world_pub.put(self._world_state_message(state).encode())

    def _world_state_message(self, state: str) -> WorldState:
        e = self.engine
        return WorldState(
            state,
            e.tick,
            e.time,
            self.options.seed,
            self.cfg.world.dt,
            e.names,
            "lockstep" if self.options.rtf is None else "realtime",
            {
                "world": config_to_dict(self.cfg.world),
                "duration": self.options.duration,
                "dropped": self.drops.as_dict(),
            },
        )

    # ---- inbox handling ------------------------------------------------------------------

    def _handle(self, item: Inbound) -> tuple[str, ...]:
        """Apply one inbox item; return the robots it answered this tick for."""
        if item.tag == "cmd":
            name = self._on_command(item)
            return (name,) if name is not None else ()
        if item.tag == "batch":
            return self._on_batch(item)
        if item.tag == "observer":
            name = item.key.rsplit("/", 1)[-1]
            (self.live_observers.add if item.alive else self.live_observers.discard)(name)
            return ()
        if item.tag == "agent":
            name = self.keys.robot_of(item.key)
            if name is None or name not in self.engine.index:
                return ()
            if item.alive:
                if name not in self.live_agents:
                    log.info("agent for %s is live", name)
                self.live_agents.add(name)
                # Its subscription came before its token: see it before the next tick.
                self.faces[self.engine.index[name]].sense.refresh()
                self.batch_pub.refresh()
            else:
                log.warning("agent for %s is gone; its robot stops by the watchdog", name)
                self.live_agents.discard(name)
        return ()

    def _on_batch(self, item: Inbound) -> tuple[str, ...]:
        """A host's command batch applied; the robots it answered this tick for."""
        commands = item.carried  # in process, its numbers in arrays (swarm.carried)
        if type(commands) is LaidOutCommands:
            read = self.engine.laid_out_commands(commands)
            if read is None:
                return self._apply_decoded(item.key, commands.batch())
        else:
            read = self.engine.command_batch(item.payload)  # in one compiled pass
            if read is None:
                return self._on_decoded_batch(item)
        tick, rows = read
        if tick != self.engine.tick:
            return ()
        if rows != self._answered[0]:  # a host answers for the same robots every tick
            names = self.engine.names
            self._answered = (rows, tuple([names[i] for i in rows]))
        return self._answered[1]

    def _on_decoded_batch(self, item: Inbound) -> tuple[str, ...]:
        """:meth:`_on_batch` the slow way: a batch the compiled pass does not read, which
        may be invalid or name a robot not in this world."""
        try:
            batch = decode(CommandBatch, item.payload)
        except MessageError as exc:
            self.drops.drop("invalid", item.key, str(exc))
            return ()
        return self._apply_decoded(item.key, batch)

    def _apply_decoded(self, key: str, batch: CommandBatch) -> tuple[str, ...]:
        """A decoded batch applied entry by entry: a robot not in this world is a drop."""
        engine = self.engine
        index = engine.index
        rows, v, w = [], [], []
        for name, vi, wi, task in zip(batch.robots, batch.v, batch.w, batch.task):
            i = index.get(name)
            if i is None:
                self.drops.drop("unknown robot", key, f"no robot {name!r} in this world")
                continue
            if task >= 0:
                engine.set_actuator(i, task == 1)
            rows.append(i)
            v.append(vi)
            w.append(wi)
        if len(rows) <= SMALL_BATCH:  # the same numbers, without numpy's fixed costs
            for i, vi, wi in zip(rows, v, w):
                engine.command(i, vi, wi)
        else:
            engine.commands(np.array(rows, dtype=np.intp), np.array(v), np.array(w))
        if batch.tick != self.engine.tick:
            return ()
        names = engine.names
        return tuple([names[i] for i in rows])

    def _on_command(self, item: Inbound) -> str | None:
        robot = self._velocity_keys.get(item.key)
        if robot is not None:
            command = item.carried  # in process, the agent's own (swarm.carried)
            if type(command) is VelocityCommand:
                tick, v, w = command.tick, command.v, command.w
            else:
                try:
                    tick, v, w = read_velocity(item.payload)
                except MessageError as exc:
                    self.drops.drop("invalid", item.key, str(exc))
                    return None
            self.engine.command(robot[1], v, w)
            return robot[0] if tick == self.engine.tick else None
        name = self.keys.robot_of(item.key)
        index = self.engine.index.get(name) if name is not None else None
        if index is None:
            self.drops.drop("unknown robot", item.key, "no such robot in this world")
            return None
        try:
            if item.key.endswith("/cmd/task"):
                self.engine.set_actuator(index, decode(TaskCommand, item.payload).on)
                return None
        except MessageError as exc:
            self.drops.drop("invalid", item.key, str(exc))
            return None
        self.drops.drop("unknown key", item.key, "not a command key")
        return None

    def _drain(self) -> None:
        while (item := self.inbox.get(timeout=0)) is not None:
            self._handle(item)

    # ---- publishing ----------------------------------------------------------------------

    def _publish_tick(self) -> None:
        """The tick's frames first, the agents' work waits on them; then the rest, which
        the simulator publishes while the agents answer (on another core)."""
        e = self.engine
        # In process, each frame goes with its layout, which the agent takes instead of
        # reading the bytes (swarm.carried); a tick beyond float64's integers, never; and
        # not when every agent takes the sense batch instead.
        # The sense batch goes with all of them (LaidOutBatch), and its bytes are made
        # only for a subscriber that reads them.
        exact = e.tick < EXACT
        per_robot = self._takers()[0]
        carry = per_robot and self.faces[0].sense.carries and exact
        batched = self.batch_pub.matching
        carry_batch = batched and self.batch_pub.carries and exact
        frames: list[bytes] | None = None  # split out only for whoever takes them one by one
        if carry:
            frames, layouts = e.frames_and_layouts(True)
            for face, frame, layout in zip(self.faces, frames, layouts):
                if face.sense.matching:
                    face.sense.put_with(frame, layout)
        else:
            e.frames_and_layouts(carry_batch, split=False)
            if per_robot:
                frames = e.last_frames()
                for face, frame in zip(self.faces, frames):
                    if face.sense.matching:
                        face.sense.put(frame)
        self._tick_frames = frames
        if carry_batch:
            data, bounds = e.last_layouts()
            laid_out = LaidOutBatch(e.tick, e.time, e.names, data, bounds)
            self.batch_pub.put_carried(laid_out, e.last_sense_batch)
        elif batched:
            self.batch_pub.put(e.last_sense_batch())
        if self.clock_pub.matching:
            self.clock_pub.put(Clock(e.tick, e.time).encode())
        status_due = e.tick % self.ticks_per_second == 0
        if status_due and self.health_pub.matching:
            counts = self.drops.as_dict()
            health = SimHealth(
                e.tick, e.time, self.drops.total, tuple(counts), tuple(counts.values())
            )
            self.health_pub.put(health.encode())
        if status_due:
            self._publish_status()
        if not self._takers()[1]:
            return  # most ticks: nobody takes the driver-style streams
        for i, face in enumerate(self.faces):
            streams = face.streams
            if streams["odom"].matching:
                streams["odom"].put(e.odometry(i).encode())
            if streams["sonar"].matching:
                streams["sonar"].put(e.sonar(i).encode())
            if streams["fiducials"].matching:
                streams["fiducials"].put(e.fiducials(i).encode())
            if streams["power"].matching:
                streams["power"].put(e.power(i).encode())
            if streams["task_state"].matching:
                streams["task_state"].put(e.task_state(i).encode())

    def _resend(self, robots: set[str]) -> None:
        """This tick's frames again, to the robots still awaited (the engine's last
        frames: it encodes none until the next tick)."""
        frames = self._tick_frames
        if frames is None:
            frames = self._tick_frames = self.engine.last_frames()
        for name in robots:
            face = self.faces[self.engine.index[name]]
            if face.sense.refresh():
                face.sense.put(frames[self.engine.index[name]])
        if self.batch_pub.refresh():
            self.batch_pub.put(self.engine.last_sense_batch())

    def _publish_status(self, final: bool = False) -> None:
        """Every robot's status, on its own key and in one batch, to whoever subscribes;
        ``final``: at the end of the world, asking the transport who does, now."""
        e = self.engine
        decoded = e.statuses()
        encoded: list[tuple[bytes, ...]] = []  # made once, if anybody needs the bytes

        def statuses() -> tuple[bytes, ...]:
            if not encoded:
                encoded.append(tuple([status.encode() for status in decoded]))
            return encoded[0]

        for i, face in enumerate(self.faces):
            if face.status.refresh() if final else face.status.matching:
                face.status.put(statuses()[i])
        batch = self.status_batch_pub
        if batch.refresh() if final else batch.matching:
            batch.put_carried(
                DecodedStatusBatch(e.tick, e.time, e.names, decoded),
                lambda: StatusBatch(e.tick, e.time, e.names, statuses()).encode(),
            )

    def _step(self) -> None:
        self._check_routers()
        if self.options.checkpoint is not None:
            every = max(1, round(self.options.checkpoint_every_s / self.cfg.world.dt))
            if self.engine.tick % every == 0 and self.engine.tick > 0:
                self._save_checkpoint()
        for i, event in self.engine.step():
            self.faces[i].event.put(event.encode())
            if event.event == "death":
                log.info(
                    "%s died at t=%.1f s after %.1f s",
                    self.engine.names[i],
                    event.time,
                    event.lifetime,
                )

    def _done(self) -> bool:
        if self.stop_requested:
            return True
        return self._end_tick is not None and self.engine.tick >= self._end_tick

    # ---- the clocks ----------------------------------------------------------------------

    def _missing(self) -> list[str]:
        missing = [f"observer {n}" for n in self.options.observers if n not in self.live_observers]
        if self.options.rtf is None and self.options.wait_for_agents:
            missing += [f"agent {n}" for n in self.engine.names if n not in self.live_agents]
        return missing

    def _wait_for_start(self) -> None:
        """Before the first step: every observer, and in lockstep every robot's agent."""
        last_log = time.monotonic()
        while (missing := self._missing()) and not self.stop_requested:
            item = self.inbox.get(timeout=WAIT_LOG_PERIOD_S)
            if item is not None:
                self._handle(item)
            elif time.monotonic() - last_log >= WAIT_LOG_PERIOD_S:
                log.info("waiting for %s", ", ".join(missing))
                last_log = time.monotonic()
        for face in self.faces:
            face.refresh_matching()
        self.clock_pub.refresh()
        self.health_pub.refresh()
        self.batch_pub.refresh()
        self.status_batch_pub.refresh()

    def _run_lockstep(self) -> None:
        names = self.engine.names
        self._choose_channel()
        while not self._done():
            awaited = self.live_agents.intersection(names)
            self._publish_tick()
            waited = 0.0
            while awaited and not self.stop_requested:
                item = self.inbox.get(timeout=RESEND_S)
                if item is None:
                    waited += RESEND_S
                    self._check_routers()
                    awaited &= self.live_agents
                    self._resend(awaited)
                    if waited % WAIT_LOG_PERIOD_S < RESEND_S:
                        log.info(
                            "tick %d: waiting %.0f s for %s",
                            self.engine.tick,
                            waited,
                            sorted(awaited),
                        )
                    continue
                awaited.difference_update(self._handle(item))
                awaited &= self.live_agents
            if self.stop_requested:
                break
            self._step()

    def _run_realtime(self, rtf: float) -> None:
        period = self.cfg.world.dt / rtf
        deadline = time.monotonic()
        while not self._done():
            self._publish_tick()
            deadline += period
            while not self.stop_requested:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                item = self.inbox.get(timeout=left)
                if item is not None:
                    self._handle(item)
            self._drain()
            if self.stop_requested:
                break
            self._step()
            lag = time.monotonic() - deadline
            if lag > 10 * period:
                self._reset_schedule(lag)
                deadline = time.monotonic()

    def _reset_schedule(self, lag: float) -> None:
        """Said at once, then at most every LAG_LOG_PERIOD_S with the count so far: a pace
        the world cannot keep would otherwise say so at every tick."""
        self.schedule_resets += 1
        now = time.monotonic()
        if now - self._reset_logged_at >= LAG_LOG_PERIOD_S:
            self._reset_logged_at = now
            log.warning(
                "real time lags by %.1f ms; resetting the schedule (%d so far)",
                lag * 1e3,
                self.schedule_resets,
            )


def run_simulator(cfg: SwarmConfig, options: SimOptions) -> int:
    """Run a world until its duration or a signal; return the process exit code."""
    if options.rtf is not None and not (options.rtf > 0 and math.isfinite(options.rtf)):
        raise ValueError("--rtf must be a positive number or 'max'")
    driver = SimDriver(cfg, options)
    driver.install_signal_handlers()
    return driver.run()

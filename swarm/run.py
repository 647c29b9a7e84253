"""``swarm run``: a simulator process and agent processes on loopback, watched by a
monitor in this process that shows progress and writes the run's data and pictures.

Over Zenoh (the default) the parts are separate OS processes that meet only over Zenoh;
this module starts them as ``python -m swarm sim|agent`` and never imports either side.
Each agent process hosts ``agents_per_process`` agents. Each child runs in its own
session (a terminal's Ctrl-C reaches only this process, which then stops the world in
order) and dies with this process if this process is killed.

In process (``--transport inproc``) the same simulator and agent code runs in this process
on an in-memory bus (:mod:`swarm.inproc`): each part has a thread, but the agent hosts'
ticks run in the simulator's thread (:mod:`agents.scheduler`). The CLI, which alone knows
both sides, hands in how to make them (:class:`InprocParts`).
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from swarm import __version__
from swarm.bus import Bus, ZenohBus
from swarm.carried import DecodedStatusBatch
from swarm.children import Part, ThreadChild, log_tail, start_child, stop_children
from swarm.config import SwarmConfig, config_to_dict
from swarm.cores import placement
from swarm.drops import DropCounter
from swarm.files import make_folder
from swarm.inbox import Inbox
from swarm.inproc import InprocNetwork
from swarm.keys import WorldKeys
from swarm.messages import (
    ExchangeEvent,
    MessageError,
    RobotEvent,
    RobotStatus,
    StatusBatch,
    Telemetry,
    WorldState,
    decode,
)
from swarm.metrics import Metrics, write_exchanges_csv, write_summary
from swarm.progress import RunProgress
from swarm.transport import Endpoints, free_port, loopback_endpoint

log = logging.getLogger("swarm.run")

START_TIMEOUT_S = 60.0
END_TIMEOUT_S = 15.0
OBSERVER = "monitor"
RECORDER = "recorder"  # the recorder's observer token name (swarm.recording.recorder)
REPORT_EVERY_S = 100.0  # simulated seconds between info lines on the log
# Where one agent process hosts every agent, it and the simulator ask for Zenoh's
# low-latency transport between them; each checks that its samples fit it
# (swarm.transport). The monitor and the recorder keep the default transport, so their
# links do too. Not with more agent processes: among 20 or 30 peers of that transport,
# one run in two or three lost a link as the peers met, and its part never started.
LOW_LATENCY = ("--low-latency",)


class RunError(RuntimeError):
    """The run could not start or its simulator failed."""


class StartInterrupted(RunError):
    """A stop came before the world started: there is nothing to write but the summary."""


class Runnable(Protocol):
    def run(self, bus: Bus | None = None) -> int: ...

    def request_stop(self, *_: Any) -> None: ...


@dataclass(frozen=True)
class InprocParts:
    """How to make the parts of an in-process run: a simulator that waits for the given
    observers, and an agent host for the given robots."""

    sim: Callable[[tuple[str, ...]], Runnable]
    host: Callable[[tuple[str, ...]], Runnable]


TRANSPORTS = ("zenoh", "inproc")
# Up to this many robots each agent has a process of its own, as on real robots; beyond,
# interpreters would outnumber the cores many times over, and agents share hosts.
PROCESS_PER_AGENT_MAX = 10
# Beyond that, one host for every HOST_ROBOTS robots, at most one per core. A host works
# in turn with the simulator, on its core (swarm.cores); a second host runs half the
# agents beside the first, but doubles the batches and the wake-ups across cores. On
# this project's 2-core machine one host ticked faster than two up to 300 robots (30:
# 979 against 1217 us; 100: 2219 against 2503 us; 300: 6612 against 6654 us).
HOST_ROBOTS = 300


def default_agents_per_process(robots: int, cores: int | None = None) -> int:
    """One process per agent up to PROCESS_PER_AGENT_MAX robots; beyond, one host for
    every HOST_ROBOTS robots, at most one per core."""
    if robots <= PROCESS_PER_AGENT_MAX:
        return 1
    cores = max(1, cores if cores is not None else (os.cpu_count() or 1))
    hosts = min(cores, math.ceil(robots / HOST_ROBOTS))
    return math.ceil(robots / hosts)


def default_hosting(robots: int, transport: str) -> int:
    """The agents of each host: in process all of them in one (a host there is not a
    process, and each costs the tick its own pass), else default_agents_per_process."""
    return robots if transport == "inproc" else default_agents_per_process(robots)


@dataclass
class RunOptions:
    robots: int = 3
    mode: str = "rl"
    duration: float = 7200.0
    seed: int = 1
    out: Path = Path("runs/latest")
    rtf: float | None = None  # None: lockstep, as fast as the agents allow
    world: str = "paper"
    world_id: str = "run"
    progress: bool = True
    plots: bool = True
    record: Path | None = None  # also run a recorder into this log
    transport: str = "zenoh"
    agents_per_process: int = 1
    inproc: InprocParts | None = None  # for transport "inproc"
    pin_cores: bool = True  # the simulator and the agent processes on cores of their own


class SwarmRun:
    def __init__(self, cfg: SwarmConfig, options: RunOptions) -> None:
        self.cfg = cfg
        self.options = options
        self.keys = WorldKeys(options.world_id)
        self.names = cfg.world.names()
        self.metrics = Metrics(self.names, cfg.world.dt, options.out / "metrics.csv")
        # The books' samples wait for the monitor's next look (at most 0.25 s): waking it
        # for each one cost an in-process run a fifth of its speed (swarm.inbox.Inbox).
        # Telemetry and statuses are taken decoded when carried: in process, nobody makes
        # their bytes (swarm.carried).
        self.inbox = Inbox(quiet=tuple(self._books()), carried=("telemetry", "status_batch"))
        self.drops = DropCounter(log)
        self.children: list[Part] = []
        self.stop_requested = False
        self.ended = False
        self.started_wall: float | None = None
        self.ended_wall: float | None = None
        self.end_time: float | None = None
        self.live_agents: set[str] = set()
        self.sim_live = False
        hosts = len(self.groups())
        self.sim_cores, self.host_cores = (
            placement(hosts) if options.pin_cores else (None, [None] * hosts)
        )
        self.relay = options.rtf is None  # a lockstep relay (swarm.cores)

    # ---- signals --------------------------------------------------------------------------

    def request_stop(self, *_: Any) -> None:
        if self.stop_requested:  # a second Ctrl-C: no more patience
            for child in self.children:
                if child.alive():
                    child.kill()
        self.stop_requested = True
        self.inbox.wake("stop")

    # ---- children -------------------------------------------------------------------------

    def _common_args(self) -> list[str]:
        o = self.options
        return [
            "--world",
            o.world,
            "--robots",
            str(o.robots),
            "--seed",
            str(o.seed),
            "--world-id",
            o.world_id,
        ]

    def groups(self) -> list[tuple[str, ...]]:
        """The robots of each agent process (or host thread)."""
        k = max(1, self.options.agents_per_process)
        return [tuple(self.names[i : i + k]) for i in range(0, len(self.names), k)]

    def _observers(self) -> tuple[str, ...]:
        return (OBSERVER,) + ((RECORDER,) if self.options.record is not None else ())

    def _low_latency(self) -> tuple[str, ...]:
        return LOW_LATENCY if len(self.groups()) == 1 else ()

    def _start_sim(self, endpoint: str) -> Part:
        o = self.options
        args = [
            "sim",
            *self._common_args(),
            "--duration",
            str(o.duration),
            "--listen",
            endpoint,
            *self._low_latency(),
        ]
        for name in self._observers():
            args += ["--observer", name]
        args += ["--rtf", "max" if o.rtf is None else str(o.rtf)]
        return start_child("sim", args, o.out / "logs", cores=self.sim_cores, relay=self.relay)

    def _start_recorder(self, endpoint: str) -> Part:
        o = self.options
        assert o.record is not None
        args = [
            "record",
            "--out",
            str(o.record),
            "--world-id",
            o.world_id,
            "--world",
            o.world,
            "--seed",
            str(o.seed),
            "--robots",
            str(o.robots),
            "--wait-for-agents",
            "--connect",
            endpoint,
        ]
        if self._low_latency():  # no two links at once with its peers (swarm.transport)
            args.append("--one-way-gossip")
        return start_child("recorder", args, o.out / "logs")

    def _start_agents(self, robots: tuple[str, ...], endpoint: str, cores: set[int] | None) -> Part:
        o = self.options
        name = robots[0] if len(robots) == 1 else f"agents-{robots[0]}"
        args = ["agent"]
        for robot in robots:
            args += ["--robot", robot]
        args += [
            "--mode",
            o.mode,
            *self._common_args(),
            "--connect",
            endpoint,
            *self._low_latency(),
        ]
        return start_child(name, args, o.out / "logs", robots, cores, self.relay)

    def _start_thread(self, name: str, part: Runnable, bus: Bus, robots: tuple[str, ...]) -> Part:
        return ThreadChild(
            name, lambda: part.run(bus), part.request_stop, self.options.out / "logs", robots
        )

    def _inproc_logging(self) -> None:
        """The parts' logs go to logs/inproc.log, as each process's go to its own file."""
        path = self.options.out / "logs" / "inproc.log"
        path.parent.mkdir(parents=True, exist_ok=True)
        handler = logging.FileHandler(path, mode="w")
        handler.setFormatter(
            logging.Formatter("%(asctime)s %(threadName)s %(levelname)s %(message)s")
        )
        for name in ("swarm.sim", "swarm.agent", "swarm.exchange", "swarm.inproc"):
            part_log = logging.getLogger(name)
            part_log.handlers = [handler]
            part_log.setLevel(logging.INFO)
            part_log.propagate = False

    # ---- the run --------------------------------------------------------------------------

    def run(self) -> dict[str, Any]:
        o = self.options
        if o.transport not in TRANSPORTS:
            raise RunError(f"unknown transport {o.transport!r}: {' or '.join(TRANSPORTS)}")
        inproc = o.inproc if o.transport == "inproc" else None
        if o.transport == "inproc" and inproc is None:
            raise RunError("the in-process transport needs the parts to run")
        if inproc is not None and o.record is not None:
            raise RunError("the recorder is a process of its own: record over Zenoh")
        make_folder(o.out, RunError, "the run's results")
        if o.record is not None:
            make_folder(o.record.parent, RunError, "the recording")
        wall0 = time.monotonic()
        declared: list[Any] = []
        progress = None
        bus: Bus | None = None
        try:
            if inproc is not None:
                self._inproc_logging()
                network = InprocNetwork()
                sim = self._start_thread(
                    "sim", inproc.sim(self._observers()), network.open("sim"), ()
                )
                bus = network.open("monitor")
            else:
                endpoint = loopback_endpoint(free_port())
                sim = self._start_sim(endpoint)
                bus = ZenohBus.open(Endpoints(connect=(endpoint,), one_way_gossip=True), "monitor")
            self.children.append(sim)
            k = self.keys
            for tag, key in [*self._books().items(), ("world", k.world_state)]:
                declared.append(bus.subscribe(key, self.inbox, tag))
            declared.append(bus.watch_liveliness(k.alive_sim, self.inbox, "sim"))
            declared.append(bus.watch_liveliness(k.alive_agents, self.inbox, "agent"))
            try:
                self._wait(lambda: self.sim_live, "the simulator to start", [sim])
                if inproc is not None:
                    for robots in self.groups():
                        host = inproc.host(robots)
                        name = robots[0] if len(robots) == 1 else f"agents-{robots[0]}"
                        self.children.append(
                            self._start_thread(name, host, network.open(name), robots)
                        )
                else:
                    if o.record is not None:
                        self.children.append(self._start_recorder(endpoint))
                    for robots, cores in zip(self.groups(), self.host_cores):
                        self.children.append(self._start_agents(robots, endpoint, cores))
                self._wait(
                    lambda: self.live_agents >= set(self.names),
                    "every agent to start",
                    self.children,
                )
            except StartInterrupted as exc:
                log.warning("%s", exc)
            else:
                # The progress display first: made after the token, its start-up (rich's
                # import, a few tenths of a second) ran while the world did, and the run's
                # wall time, from the world's "running" as the monitor takes it, lost it.
                progress = RunProgress(o.duration) if o.progress else None
                # Every agent is linked to us: now the simulator may start stepping.
                declared.append(bus.token(k.alive_observer(OBSERVER)))
                self._follow(sim, progress)
        finally:
            if progress is not None:
                progress.close()
            # The recorder goes last and by itself: it leaves once every producer has gone,
            # with their last samples (a SIGTERM would cut those off).
            recorders = [c for c in self.children if c.name == "recorder"]
            stop_children([c for c in self.children if c.name != "recorder"])
            stop_children(recorders, wait_first_s=END_TIMEOUT_S)
            if bus is not None:
                bus.close(declared)
        wall_total = time.monotonic() - wall0
        return self._finish(wall_total)

    def _wait(self, ready: Any, what: str, watch: list[Part]) -> None:
        deadline = time.monotonic() + START_TIMEOUT_S
        while not ready():
            if self.stop_requested:
                raise StartInterrupted(f"stopped while waiting for {what}")
            for child in watch:
                if not child.alive():
                    raise RunError(
                        f"{child.name} exited with code {child.returncode} while "
                        f"waiting for {what}; see {child.log_path}\n{log_tail(child.log_path)}"
                    )
            if time.monotonic() > deadline:
                raise RunError(f"timed out after {START_TIMEOUT_S:.0f} s waiting for {what}")
            item = self.inbox.get(timeout=0.2)
            if item is not None:
                self._handle(item)

    def _follow(self, sim: Part, progress: RunProgress | None) -> None:
        """Take samples until the world ends; on a signal, ask the simulator to end it."""
        term_sent_at: float | None = None
        next_report = REPORT_EVERY_S
        while not self.ended:
            if self.stop_requested and term_sent_at is None:
                log.warning("stopping: asking the simulator to end the world")
                if sim.alive():
                    sim.terminate()
                term_sent_at = time.monotonic()
            if term_sent_at is not None and time.monotonic() - term_sent_at > END_TIMEOUT_S:
                log.error("the world did not end in %.0f s after the stop", END_TIMEOUT_S)
                return
            if not sim.alive() and not self.ended:
                self._drain_for(0.5)
                if not self.ended:
                    raise RunError(
                        f"the simulator exited with code {sim.returncode}; "
                        f"see {sim.log_path}\n{log_tail(sim.log_path)}"
                    )
                break
            item = self.inbox.get(timeout=0.25)
            if item is not None:
                self._handle(item)
                for queued in self.inbox.drain():  # the checks above once per batch
                    self._handle(queued)
            if progress is not None:
                progress.update(self.metrics)
            if self.metrics.sim_time >= next_report:
                self.metrics.flush()  # rows to the file: memory stays flat however long
                while self.metrics.sim_time >= next_report:  # a batch may pass several
                    log.info("simulated %.0f s", next_report)
                    next_report += REPORT_EVERY_S
        self._collect_the_end()

    def _collect_the_end(self) -> None:
        """Wait for the last samples: every robot's final status and the final telemetry of
        every agent that ends cleanly. Zenoh delivers each subscription in order, but the
        subscriptions independently, so "ended" may overtake the last status samples."""
        end_time = self.end_time
        deadline = time.monotonic() + END_TIMEOUT_S
        while time.monotonic() < deadline:
            expected = {
                robot for c in self.children if c.alive() or c.returncode == 0 for robot in c.robots
            }
            if end_time is not None and self.metrics.complete(end_time, expected):
                return
            item = self.inbox.get(timeout=0.1)
            if item is not None:
                self._handle(item)
        log.warning("the last samples did not all arrive within %.0f s", END_TIMEOUT_S)

    def _drain_for(self, seconds: float) -> None:
        """Take what is already on its way (samples of processes that just exited)."""
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            item = self.inbox.get(timeout=left)
            if item is None:
                break
            self._handle(item)

    def _handle(self, item: Any) -> None:
        tag = item.tag
        if tag == "wake" or tag == "stop":
            return
        name = self.keys.robot_of(item.key)
        if name is not None and name not in self.metrics.robots:
            self.drops.drop("unknown robot", item.key, "not a robot of this world")
            return
        try:
            if tag == "status_batch":
                carried = item.carried  # in process, the simulator's own (swarm.carried)
                if type(carried) is DecodedStatusBatch:
                    self._add_statuses(item.key, carried.robots, carried.statuses)
                else:
                    batch = decode(StatusBatch, item.payload)
                    self._add_statuses(item.key, batch.robots, batch.statuses)
            elif tag == "telemetry" and name:
                telemetry = item.carried
                if type(telemetry) is not Telemetry:
                    telemetry = decode(Telemetry, item.payload)
                self.metrics.add_telemetry(name, telemetry)
            elif tag == "event" and name:
                self.metrics.add_event(name, decode(RobotEvent, item.payload))
            elif tag == "exchange" and name:
                self.metrics.add_exchange(name, decode(ExchangeEvent, item.payload))
            elif tag == "world":
                state = decode(WorldState, item.payload)
                if state.state == "running":
                    self.started_wall = time.monotonic()
                    log.info("world is running (%d robots, %s)", len(self.names), self.options.mode)
                elif state.state == "ended":
                    self.ended_wall = time.monotonic()
                    self.end_time = state.time
                    self.ended = True
            elif tag == "sim":
                self.sim_live = item.alive
            elif tag == "agent" and name:
                if item.alive:
                    self.live_agents.add(name)
                else:
                    self.live_agents.discard(name)
        except MessageError as exc:
            self.drops.drop("invalid", item.key, str(exc))

    def _books(self) -> dict[str, str]:
        """What the monitor takes only to keep the books (metrics.csv, summary.json), by
        inbox tag: samples that need not wake it (its inbox's quiet tags)."""
        k = self.keys
        return {
            "exchange": k.all_exchange_events,
            "status_batch": k.status_batch,
            "event": k.all_events,
            "telemetry": k.all_telemetry,
        }

    def _add_statuses(
        self, key: str, robots: tuple[str, ...], statuses: tuple[bytes | RobotStatus, ...]
    ) -> None:
        """A batch's statuses, encoded or (carried in process) decoded."""
        for name, status in zip(robots, statuses):
            if name not in self.metrics.robots:
                self.drops.drop("unknown robot", key, f"no robot {name!r} in this world")
                continue
            if type(status) is not RobotStatus:
                try:
                    status = decode(RobotStatus, status)
                except MessageError as exc:
                    self.drops.drop("invalid", key, f"{name}: {exc}")
                    continue
            self.metrics.add_status(name, status)

    # ---- results --------------------------------------------------------------------------

    def _finish(self, wall_total: float) -> dict[str, Any]:
        o = self.options
        sim_time = self.metrics.sim_time
        wall = (
            (self.ended_wall or time.monotonic()) - self.started_wall
            if self.started_wall is not None
            else wall_total
        )
        robots = [self.metrics.robot_summary(n) for n in self.names]
        summary = {
            "version": __version__,
            "duration_s": round(sim_time, 6),
            "requested_duration_s": o.duration,
            "completed": self.ended and abs(sim_time - o.duration) < 1e-6,
            "wall_s": round(wall, 3),
            "wall_total_s": round(wall_total, 3),
            "real_time_factor": round(sim_time / wall, 2) if wall > 0 else None,
            "seed": o.seed,
            "mode": o.mode,
            "clock": "lockstep" if o.rtf is None else f"realtime x{o.rtf}",
            "transport": o.transport,
            "agents_per_process": o.agents_per_process,
            "world": o.world,
            "robots": robots,
            "totals": {
                "task_points": round(self.metrics.live_points(), 6),
                "deaths": self.metrics.live_deaths(),
                "exchanges": {
                    role: sum(r["exchanges"][role] for r in robots)
                    for role in ("asker", "peer", "death")
                },
            },
            "dropped_samples": self.drops.as_dict(),
            "config": config_to_dict(self.cfg),
        }
        self.metrics.close()
        rows = self.metrics.rows() if o.plots else []
        if o.mode == "hybrid":
            write_exchanges_csv(o.out / "exchanges.csv", self.metrics.exchange_rows())
        write_summary(o.out / "summary.json", summary)
        if o.plots and rows:
            from swarm.plots import plot_run

            plot_run(o.out, rows, self.cfg.world)
        return summary

"""``swarm record``: a separate process that logs every sample of a world's key space."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgpack

from swarm import __version__
from swarm.inbox import Inbox
from swarm.keys import WorldKeys
from swarm.recording.logfile import FLUSH_PERIOD_S, LogWriter, Sample
from swarm.signals import on_stop_signal
from swarm.transport import Endpoints, close_session, open_session

log = logging.getLogger("swarm.record")

OBSERVER_NAME = "recorder"
END_DRAIN_S = 0.3  # after the last producer left: what is already on its way


@dataclass(frozen=True)
class RecordOptions:
    world_id: str
    out: Path
    endpoints: Endpoints = Endpoints()
    header: dict[str, Any] | None = None  # world configuration and seed, when known
    observer: bool = True  # declare the observer token the simulator may wait for
    stop_at_end: bool = True  # stop when the world says it ended
    # Declare the observer token only once the agents of these robots are seen: a peer
    # sees a token from the peer itself, so their samples then reach the recorder.
    agents: tuple[str, ...] = ()


def sim_time_of(payload: bytes, last: float | None) -> float | None:
    """The ``time`` field of a message, or the last time seen (e.g. for commands)."""
    try:
        obj = msgpack.unpackb(payload, raw=False)
    except Exception:
        return last
    if isinstance(obj, dict):
        value = obj.get("time")
        if isinstance(value, float | int) and not isinstance(value, bool):
            return float(value)
    return last


class Recorder:
    def __init__(self, options: RecordOptions) -> None:
        self.options = options
        self.keys = WorldKeys(options.world_id)
        self.inbox = Inbox()
        self.stop_requested = False
        self.samples = 0

    def request_stop(self, *_: Any) -> None:
        self.stop_requested = True
        self.inbox.wake("stop")

    def run(self) -> int:
        header = {
            "software": f"zenoh-swarm {__version__}",
            "world_id": self.options.world_id,
            "started_wall": time.time(),
            **(self.options.header or {}),
        }
        session = open_session(self.options.endpoints)
        entities: list[Any] = []
        try:
            with LogWriter(self.options.out, header) as writer:
                entities.append(
                    session.declare_subscriber(self.keys.everything, self.inbox.callback("s"))
                )
                entities.append(
                    session.liveliness().declare_subscriber(
                        f"{self.keys.prefix}/alive/**", self.inbox.callback("alive"), history=True
                    )
                )
                token_key = self.keys.alive_observer(OBSERVER_NAME)

                def declare_token() -> None:
                    entities.append(session.liveliness().declare_token(token_key))

                log.info("recording world %s into %s", self.keys.world, self.options.out)
                self._loop(writer, declare_token if self.options.observer else None)
                writer.flush()
            log.info("recorded %d samples", self.samples)
            return 0
        finally:
            close_session(session, entities)

    def _loop(self, writer: LogWriter, declare_token: Callable[[], None] | None) -> None:
        """Record until stopped or, after the world ended, until the simulator and every
        agent are gone: their last samples (final telemetry) come after the end."""
        awaited = {self.keys.alive_agent(name) for name in self.options.agents}
        if declare_token is not None and not awaited:
            declare_token()
            declare_token = None
        last_time: float | None = None
        ended = False
        producers: set[str] = set()  # liveliness tokens of the simulator and the agents
        observers = f"{self.keys.prefix}/alive/observer/"
        drain_until: float | None = None
        while not self.stop_requested:
            timeout = FLUSH_PERIOD_S
            if drain_until is not None:
                timeout = max(0.0, drain_until - time.monotonic())
            item = self.inbox.get(timeout=timeout)
            if item is None:
                writer.tick()
                if drain_until is not None:
                    break
                continue
            if item.tag == "alive":
                if not item.key.startswith(observers):
                    (producers.add if item.alive else producers.discard)(item.key)
                if declare_token is not None and awaited <= producers:
                    declare_token()
                    declare_token = None
            elif item.tag == "s":
                last_time = sim_time_of(item.payload, last_time)
                kind = "put" if item.alive else "delete"
                writer.write_sample(Sample(item.key, last_time, time.time(), kind, item.payload))
                self.samples += 1
                if item.key == self.keys.world_state and _says_ended(item.payload):
                    ended = True
            if self.options.stop_at_end and ended and not producers and drain_until is None:
                drain_until = time.monotonic() + END_DRAIN_S
        for item in self.inbox.drain():  # stopped: what was received is still written
            if item.tag == "s":
                last_time = sim_time_of(item.payload, last_time)
                kind = "put" if item.alive else "delete"
                writer.write_sample(Sample(item.key, last_time, time.time(), kind, item.payload))
                self.samples += 1


def _says_ended(payload: bytes) -> bool:
    try:
        obj = msgpack.unpackb(payload, raw=False)
    except Exception:
        return False
    return isinstance(obj, dict) and obj.get("state") == "ended"


def run_recorder(options: RecordOptions) -> int:
    recorder = Recorder(options)
    on_stop_signal(recorder.request_stop)
    return recorder.run()

"""``swarm replay``: a session log published back onto Zenoh with its original timing.

Samples go out in their recorded order, spaced by their recorded wall-clock gaps divided
by the rate (``None``: as fast as possible). ``world_id`` moves them to another world
prefix, so that a replay never mixes with a live world of the same id.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from swarm.inbox import Inbox
from swarm.keys import ROOT, WorldKeys
from swarm.recording.logfile import LogReader
from swarm.signals import on_stop_signal
from swarm.transport import Endpoints, close_session, open_session

log = logging.getLogger("swarm.replay")


@dataclass(frozen=True)
class ReplayOptions:
    log: Path
    rate: float | None = 1.0
    world_id: str | None = None  # publish under this world id instead of the recorded one
    endpoints: Endpoints = Endpoints()
    observers: tuple[str, ...] = ()  # wait for these observers' tokens before starting


def retarget(key: str, old: str, new: str | None) -> str:
    prefix = f"{ROOT}/{old}/"
    if new is None or not key.startswith(prefix):
        return key
    return f"{ROOT}/{new}/{key[len(prefix) :]}"


def replay(options: ReplayOptions, stop: threading.Event) -> int:
    """Publish the log; return how many samples went out."""
    reader = LogReader.open(options.log)
    old = str(reader.header.get("world_id", "default"))
    target = WorldKeys(options.world_id or old)
    session = open_session(options.endpoints)
    entities: list[Any] = []
    sent = 0
    try:
        if options.observers:
            inbox = Inbox()
            entities.append(
                session.liveliness().declare_subscriber(
                    target.alive_observers, inbox.callback("observer"), history=True
                )
            )
            live: set[str] = set()
            while not stop.is_set() and not set(options.observers) <= live:
                item = inbox.get(timeout=0.5)
                if item is not None and item.alive:
                    live.add(item.key.rsplit("/", 1)[-1])
        block = zenoh.CongestionControl.BLOCK
        first_wall: float | None = None
        start = time.monotonic()
        for sample in reader.samples():
            if stop.is_set():
                break
            if options.rate is not None:
                first_wall = sample.wall if first_wall is None else first_wall
                delay = (sample.wall - first_wall) / options.rate - (time.monotonic() - start)
                if delay > 0 and stop.wait(delay):
                    break
            key = retarget(sample.key, old, options.world_id)
            if sample.kind == "put":
                session.put(key, sample.payload, congestion_control=block)
            else:
                session.delete(key, congestion_control=block)
            sent += 1
        for issue in reader.issues:  # found while reading, so known only now
            log.warning(
                "%s at byte %d: %d bytes skipped", issue.what, issue.offset, issue.skipped_bytes
            )
        log.info("replayed %d samples of %s onto world %s", sent, options.log, target.world)
        return sent
    finally:
        close_session(session, entities)


def run_replay(options: ReplayOptions) -> int:
    stop = threading.Event()

    on_stop_signal(stop.set)
    replay(options, stop)
    return 0

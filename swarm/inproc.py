"""An in-memory :class:`~swarm.bus.Bus`: the same interface as Zenoh, for batch work.

An :class:`InprocNetwork` stands for the Zenoh network; each participant (simulator,
agent host, monitor) opens its own :class:`InprocBus` on it, as each process opens its
own session. Delivery is synchronous on the publisher's thread: a sample is in every
matching subscriber's inbox when ``put`` returns, and a query's handlers have run when
``query`` returns. ``put_with`` hands the subscribers the decoded object as well
(:mod:`swarm.carried`). Key expressions match as Zenoh matches them (``*``, ``**``).

What it does not model: loss, latency, links and leases. Lockstep needs none of them,
which is why a seeded lockstep run gives the same results here and over Zenoh.
"""

from __future__ import annotations

import itertools
import logging
import os
import threading
from collections.abc import Callable, Sequence
from functools import lru_cache
from typing import Any

import zenoh

from swarm.bus import Entity, QueryHandler
from swarm.carried import check_carried
from swarm.inbox import Inbound, Inbox

VERIFY_ENV = "SWARM_INPROC_VERIFY"

log = logging.getLogger(__name__)

# Inbound(...) runs a Python-level __new__ (a namedtuple's); the tuple's own is C: 0.26
# against 0.11 us, for every sample of every robot at every tick.
_new = tuple.__new__


@lru_cache(maxsize=1 << 18)  # pairs of a pattern and a key: 100 robots make ~10^5
def _intersects(pattern: str, key: str) -> bool:
    return zenoh.KeyExpr(pattern).intersects(zenoh.KeyExpr(key))


class _Declared:
    def __init__(self, undeclare: Any) -> None:
        self._undeclare = undeclare
        self._done = False

    def undeclare(self) -> None:
        if not self._done:
            self._done = True
            self._undeclare()


class InprocNetwork:
    """The shared registry of every participant's declarations."""

    def __init__(self, verify: bool | None = None) -> None:
        """``verify``: check every carried object against its payload (a test's switch;
        None: whether ``SWARM_INPROC_VERIFY`` is set)."""
        if verify is None:
            verify = os.environ.get(VERIFY_ENV, "").lower() not in ("", "0", "false", "no")
        self.verify = verify
        if self.verify:
            log.info("every carried object is checked against its payload (%s)", VERIFY_ENV)
        self._lock = threading.RLock()
        self._ids = itertools.count()
        self.matching_changes = [0]  # every participant's bus's (see swarm.bus.Bus)
        self._subscribers: dict[int, tuple[str, Inbox, str]] = {}
        self._watchers: dict[int, tuple[str, Inbox, str]] = {}
        self._tokens: dict[int, tuple[str, InprocBus]] = {}
        self._queryables: dict[int, tuple[str, QueryHandler, InprocBus]] = {}
        self._by_key: dict[str, list[tuple[Inbox, str]]] = {}
        self._publishers: dict[int, _InprocPublisher] = {}

    def open(self, name: str = "inproc") -> InprocBus:
        return InprocBus(self, name)

    # ---- subscriptions -------------------------------------------------------------------

    def _add_subscriber(self, pattern: str, inbox: Inbox, tag: str) -> Entity:
        with self._lock:
            sid = next(self._ids)
            self._subscribers[sid] = (pattern, inbox, tag)
            self._subscriptions_changed(pattern)

        def remove() -> None:
            with self._lock:
                if self._subscribers.pop(sid, None) is not None:
                    self._subscriptions_changed(pattern)

        return _Declared(remove)

    def _subscriptions_changed(self, pattern: str) -> None:
        """A subscription to ``pattern`` came or went (call with the lock held): forget
        the matches of the keys it meets, and give their publishers their subscribers
        anew, so that a publisher's ``put`` and ``matching`` look nothing up."""
        self._by_key = {k: v for k, v in self._by_key.items() if not _intersects(pattern, k)}
        for publisher in self._publishers.values():
            if _intersects(pattern, publisher.key):
                publisher.deliver_to(self.subscribers_for(publisher.key))

    def _add_publisher(self, key: str) -> _InprocPublisher:
        with self._lock:
            pid = next(self._ids)
            publisher = _InprocPublisher(key, self.subscribers_for(key), pid, self)
            self._publishers[pid] = publisher
        return publisher

    def _remove_publisher(self, pid: int) -> None:
        with self._lock:
            self._publishers.pop(pid, None)

    def subscribers_for(self, key: str) -> list[tuple[Inbox, str]]:
        found = self._by_key.get(key)
        if found is None:
            with self._lock:
                found = [
                    (inbox, tag)
                    for pattern, inbox, tag in self._subscribers.values()
                    if _intersects(pattern, key)
                ]
                self._by_key[key] = found
        return found

    # ---- liveliness ----------------------------------------------------------------------

    def _add_token(self, key: str, owner: InprocBus) -> Entity:
        with self._lock:
            tid = next(self._ids)
            self._tokens[tid] = (key, owner)
            watchers = [(i, t) for p, i, t in self._watchers.values() if _intersects(p, key)]
        for inbox, tag in watchers:
            inbox.put(Inbound(tag, key, b"", True))

        def remove() -> None:
            with self._lock:
                if self._tokens.pop(tid, None) is None:
                    return
                watchers = [(i, t) for p, i, t in self._watchers.values() if _intersects(p, key)]
            for inbox, tag in watchers:
                inbox.put(Inbound(tag, key, b"", False))

        return _Declared(remove)

    def _add_watcher(self, pattern: str, inbox: Inbox, tag: str) -> Entity:
        with self._lock:
            wid = next(self._ids)
            self._watchers[wid] = (pattern, inbox, tag)
            live = [key for key, _ in self._tokens.values() if _intersects(pattern, key)]
            for key in live:  # history: the tokens alive now
                inbox.put(Inbound(tag, key, b"", True))

        def remove() -> None:
            with self._lock:
                self._watchers.pop(wid, None)

        return _Declared(remove)

    # ---- queries -------------------------------------------------------------------------

    def _add_queryable(self, key: str, handler: QueryHandler, owner: InprocBus) -> Entity:
        with self._lock:
            qid = next(self._ids)
            self._queryables[qid] = (key, handler, owner)

        def remove() -> None:
            with self._lock:
                self._queryables.pop(qid, None)

        return _Declared(remove)

    def _query(
        self, keys: Sequence[str], payload: bytes | None, asker: InprocBus, remote_only: bool
    ) -> list[tuple[str, bytes]]:
        with self._lock:
            targets = [
                (qkey, handler)
                for key in keys
                for qkey, handler, owner in self._queryables.values()
                if not (remote_only and owner is asker) and _intersects(key, qkey)
            ]
        replies = []
        for qkey, handler in targets:  # outside the lock: a handler may wait
            reply = handler(payload or b"")
            if reply is not None:
                replies.append((qkey, reply))
        return replies


class _InprocPublisher:
    """Its subscribers are kept up to date by the network (see
    :meth:`InprocNetwork._subscriptions_changed`)."""

    carries = True

    def __init__(
        self, key: str, targets: list[tuple[Inbox, str]], pid: int, network: InprocNetwork
    ) -> None:
        self.key = key
        self._pid = pid
        self._network = network
        self.deliver_to(targets)

    def deliver_to(self, targets: list[tuple[Inbox, str]]) -> None:
        """From now on, samples go to these subscribers: a new list, as a put may be on."""
        self._sinks = [(inbox.sink(tag), tag) for inbox, tag in targets]
        self._bytes_read = self._network.verify or not all(
            inbox.takes_carried(tag) for inbox, tag in targets
        )
        self.matching = bool(targets)
        self._network.matching_changes[0] += 1  # after the flag (see swarm.bus.Bus)

    def refresh(self) -> bool:
        return self.matching

    def put(self, payload: bytes) -> None:
        key = self.key
        for sink, tag in self._sinks:
            sink(_new(Inbound, (tag, key, payload, True, None)))

    def put_with(self, payload: bytes, carried: Any) -> None:
        if self._network.verify:
            check_carried(payload, carried)
        key = self.key
        for sink, tag in self._sinks:
            sink(_new(Inbound, (tag, key, payload, True, carried)))

    def put_carried(self, carried: Any, encode: Callable[[], bytes]) -> None:
        """The bytes only for a subscriber that reads them; the others get b""."""
        self.put_with(encode() if self._bytes_read else b"", carried)

    def undeclare(self) -> None:
        self._network._remove_publisher(self._pid)


class InprocBus:
    """One participant's session on an :class:`InprocNetwork`."""

    def __init__(self, network: InprocNetwork, name: str) -> None:
        self.network = network
        self.name = name
        self.channels = False  # every item goes into its inbox's queue
        self.matching_changes = network.matching_changes
        self._declared: list[Entity] = []

    def _keep(self, entity: Entity) -> Entity:
        self._declared.append(entity)
        return entity

    def publisher(self, key: str, *, express: bool = False) -> _InprocPublisher:
        return self.network._add_publisher(key)

    def subscribe(self, pattern: str, inbox: Inbox, tag: str, *, channel: bool = False) -> Entity:
        return self._keep(self.network._add_subscriber(pattern, inbox, tag))

    def watch_liveliness(self, pattern: str, inbox: Inbox, tag: str) -> Entity:
        return self._keep(self.network._add_watcher(pattern, inbox, tag))

    def token(self, key: str) -> Entity:
        return self._keep(self.network._add_token(key, self))

    def queryable(self, key: str, handler: QueryHandler) -> Entity:
        return self._keep(self.network._add_queryable(key, handler, self))

    def query(
        self,
        keys: Sequence[str],
        payload: bytes | None,
        timeout: float,
        remote_only: bool = False,
    ) -> list[tuple[str, bytes]]:
        return self.network._query(keys, payload, self, remote_only)

    def routers(self) -> tuple[str, ...]:
        return ()

    def close(self, entities: Sequence[Any] = ()) -> None:
        """Undeclare everything, as a closing Zenoh session does: tokens go last."""
        for entity in reversed(entities):
            entity.undeclare()
        for entity in reversed(self._declared):
            entity.undeclare()
        self._declared = []

"""The transport the simulator, the agents and the monitor program against.

A :class:`Bus` is one participant's session: it publishes, subscribes, declares
liveliness tokens and queryables, and asks queries. :class:`ZenohBus` is the real one,
over a Zenoh session; :mod:`swarm.inproc` implements the same interface in memory, so
that the same driver and agent code runs as separate processes over Zenoh or as threads
of one process (``--transport inproc``) with the same results in lockstep.

Everything received goes into an :class:`~swarm.inbox.Inbox` (one blocking queue per
participant, one of its subscriptions perhaps a channel), except queries, which a
handler answers on the transport's thread.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import zenoh

from swarm.inbox import WAKE, Inbox
from swarm.transport import Endpoints, close_session, open_session

# A queryable's handler: the query's payload in, the reply's payload out (None: no reply).
# The reply goes on the queryable's own key.
QueryHandler = Callable[[bytes], "bytes | None"]


class Entity(Protocol):
    def undeclare(self) -> None: ...


class Publisher(Protocol):
    """A declared publisher. ``matching`` says whether somebody subscribes; it is kept up
    to date by the transport, and :meth:`refresh` asks the transport right now."""

    key: str
    matching: bool
    carries: bool  # put_with hands the subscribers the object (in process only)

    def put(self, payload: bytes) -> None: ...

    def put_with(self, payload: bytes, carried: Any) -> None:
        """:meth:`put`, handing in-process subscribers ``carried``, the object that
        ``payload`` decodes to, so that they need not decode it (:mod:`swarm.carried`).
        Over Zenoh only the bytes go."""
        ...

    def put_carried(self, carried: Any, encode: Callable[[], bytes]) -> None:
        """:meth:`put_with` of ``encode()``, which runs only if somebody needs the bytes:
        over Zenoh always; in process only for a subscriber that does not take carried
        objects (:meth:`Inbox.takes_carried`), or to check them."""
        ...

    def refresh(self) -> bool: ...

    def undeclare(self) -> None: ...


class Bus(Protocol):
    name: str
    channels: bool  # whether subscribe(channel=True) can make an inbox's channel
    # One cell: how many times the ``matching`` of one of this bus's publishers changed,
    # each publisher counting after its flag. A part that looks at many publishers' flags
    # at every tick looks again only when the count moved.
    matching_changes: list[int]

    def publisher(self, key: str, *, express: bool = False) -> Publisher: ...

    def subscribe(self, pattern: str, inbox: Inbox, tag: str, *, channel: bool = False) -> Entity:
        """Put the samples of ``pattern`` into ``inbox`` as items of ``tag``. ``channel``:
        the one subscription the owner's thread takes straight from the transport, where
        it can (swarm.inbox: the one that carries a lockstep tick)."""
        ...

    def watch_liveliness(self, pattern: str, inbox: Inbox, tag: str) -> Entity:
        """Tokens matching ``pattern``; the live ones are replayed at once."""
        ...

    def token(self, key: str) -> Entity: ...

    def queryable(self, key: str, handler: QueryHandler) -> Entity: ...

    def query(
        self,
        keys: Sequence[str],
        payload: bytes | None,
        timeout: float,
        remote_only: bool = False,
    ) -> list[tuple[str, bytes]]:
        """Ask every queryable on any of ``keys`` at once; return the (key, payload) of
        each good reply. ``remote_only`` leaves out this participant's own queryables."""
        ...

    def routers(self) -> tuple[str, ...]:
        """The routers this session is linked to now (none for peers in a mesh)."""
        ...

    def close(self, entities: Sequence[Any] = ()) -> None:
        """Undeclare ``entities`` (newest first), then close the session."""
        ...


# ---- Zenoh ------------------------------------------------------------------------------


class _ZenohPublisher:
    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        express: bool,
        changes: tuple[list[int], threading.Lock],
    ) -> None:
        self.key = key
        self._pub = session.declare_publisher(
            key, congestion_control=zenoh.CongestionControl.BLOCK, express=express
        )
        self.matching = False
        self._changes = changes
        self.carries = False
        self._listener = self._pub.declare_matching_listener(self._on_match)
        self.put = self._pub.put

    def put_with(self, payload: bytes, carried: Any) -> None:
        self._pub.put(payload)  # another process: the bytes are all there is

    def put_carried(self, carried: Any, encode: Callable[[], bytes]) -> None:
        self._pub.put(encode())

    def _on_match(self, status: zenoh.MatchingStatus) -> None:
        self._set_matching(status.matching)

    def refresh(self) -> bool:
        self._set_matching(self._pub.matching_status.matching)
        return self.matching

    def _set_matching(self, matching: bool) -> None:
        if matching != self.matching:
            self.matching = matching
            count, lock = self._changes
            with lock:  # Zenoh's threads (the listener) and the owner's (refresh)
                count[0] += 1  # after the flag: whoever sees the count sees the flag

    def undeclare(self) -> None:
        self._listener.undeclare()
        self._pub.undeclare()


# A channel's FIFO holds a tick or two of samples in lockstep. Were it full (a real-time
# owner 65536 samples behind), Zenoh's receiving thread would wait for the owner, holding
# back all of the session's input, where a callback's queue would grow instead.
CHANNEL_CAPACITY = 1 << 16


def wake_key(pattern: str) -> str:
    """A key that ``pattern`` matches: each wildcard chunk becomes ``_wake``."""
    return "/".join("_wake" if chunk in ("*", "**") else chunk for chunk in pattern.split("/"))


class _ChannelSubscription:
    """A subscription whose samples ``inbox``'s owner takes from a FIFO (swarm.inbox),
    and the session-local publisher of the DELETE samples that wake it."""

    def __init__(self, session: zenoh.Session, pattern: str, inbox: Inbox, tag: str) -> None:
        self._inbox = inbox
        self._sub = session.declare_subscriber(
            pattern, zenoh.handlers.FifoChannel(CHANNEL_CAPACITY)
        )
        self._waker: zenoh.Publisher | None = session.declare_publisher(
            wake_key(pattern), allowed_destination=zenoh.Locality.SESSION_LOCAL
        )
        # Wakes come from other threads (callbacks, the signal watcher, the inbox's
        # timer); the publisher must not be undeclared while one of them uses it.
        self._waker_lock = threading.Lock()
        inbox.attach_channel(
            tag, self._sub.handler, self._wake, lambda: not session.is_closed(), keep=self
        )

    def _wake(self) -> None:
        with self._waker_lock:
            if self._waker is not None:
                self._waker.delete(attachment=WAKE)

    def undeclare(self) -> None:
        try:
            self._inbox.detach_channel(self._sub.undeclare)
        finally:
            with self._waker_lock:
                waker, self._waker = self._waker, None
            if waker is not None:
                waker.undeclare()


class ZenohBus:
    """A :class:`Bus` over one Zenoh session. Samples and data are sent reliably with
    congestion control BLOCK: in lockstep none may be lost."""

    def __init__(self, session: zenoh.Session, name: str = "zenoh") -> None:
        self.session = session
        self.name = name
        self.channels = True
        self.matching_changes = [0]
        self._changes_lock = threading.Lock()

    @classmethod
    def open(cls, endpoints: Endpoints, name: str = "zenoh") -> ZenohBus:
        return cls(open_session(endpoints), name)

    def publisher(self, key: str, *, express: bool = False) -> Publisher:
        changes = (self.matching_changes, self._changes_lock)
        return _ZenohPublisher(self.session, key, express, changes)

    def subscribe(self, pattern: str, inbox: Inbox, tag: str, *, channel: bool = False) -> Entity:
        if channel and not inbox.has_channel:
            return _ChannelSubscription(self.session, pattern, inbox, tag)
        return self.session.declare_subscriber(pattern, inbox.callback(tag))

    def watch_liveliness(self, pattern: str, inbox: Inbox, tag: str) -> Entity:
        return self.session.liveliness().declare_subscriber(
            pattern, inbox.callback(tag), history=True
        )

    def token(self, key: str) -> Entity:
        return self.session.liveliness().declare_token(key)

    def queryable(self, key: str, handler: QueryHandler) -> Entity:
        def on_query(query: zenoh.Query) -> None:
            try:
                payload = query.payload.to_bytes() if query.payload is not None else b""
                reply = handler(payload)
                if reply is not None:
                    query.reply(key, reply)
            finally:
                query.drop()

        return self.session.declare_queryable(key, on_query)

    def query(
        self,
        keys: Sequence[str],
        payload: bytes | None,
        timeout: float,
        remote_only: bool = False,
    ) -> list[tuple[str, bytes]]:
        where = zenoh.Locality.REMOTE if remote_only else zenoh.Locality.ANY
        handlers = [
            self.session.get(
                key,
                payload=payload,
                target=zenoh.QueryTarget.ALL,
                consolidation=zenoh.ConsolidationMode.NONE,
                timeout=timeout,
                allowed_destination=where,
            )
            for key in keys
        ]
        replies = []
        for handler in handlers:
            for reply in handler:
                if reply.ok is not None:  # a timeout or an error reply is left out
                    replies.append((str(reply.ok.key_expr), reply.ok.payload.to_bytes()))
        return replies

    def routers(self) -> tuple[str, ...]:
        return tuple(sorted(str(z) for z in self.session.info.routers_zid()))

    def live_tokens(self, pattern: str, timeout: float = 1.0) -> set[str]:
        return {
            str(r.ok.key_expr)
            for r in self.session.liveliness().get(pattern, timeout=timeout)
            if r.ok is not None
        }

    def close(self, entities: Sequence[Any] = ()) -> None:
        close_session(self.session, entities)

"""Opening Zenoh sessions, and the inbox that turns Zenoh callbacks into one blocking queue.

The rest of the code receives a ready session. Defaults are embedded and loopback-only:
peer mode, multicast scouting off, listening on ``tcp/127.0.0.1:0`` (a free port).
A Zenoh json5 file (``--zenoh-config``) replaces the defaults, endpoints given on the
command line are added to it.
"""

from __future__ import annotations

import json
import queue
import socket
from collections import deque
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import zenoh

from swarm.deadline import exit_if_stuck
from swarm.signals import on_stop_signal

LOOPBACK_LISTEN = "tcp/127.0.0.1:0"


class TransportError(RuntimeError):
    """A Zenoh session could not be configured or opened."""


@dataclass(frozen=True)
class Endpoints:
    """Where a process listens and what it connects to."""

    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    mode: str = "peer"
    config_file: Path | None = None
    lease_ms: int | None = None

    @classmethod
    def from_options(
        cls,
        listen: Sequence[str] | None = None,
        connect: Sequence[str] | None = None,
        mode: str = "peer",
        config_file: Path | None = None,
    ) -> Endpoints:
        return cls(tuple(listen or ()), tuple(connect or ()), mode, config_file)


_IP_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")


def check_endpoint(endpoint: str) -> str:
    """Refuse an endpoint that cannot parse (Zenoh would retry it for ever): PROTO/HOST:PORT
    with a known protocol and a port in 1..65535; an IPv4 address must be one."""
    proto, sep, rest = endpoint.partition("/")
    if not sep or not rest:
        raise TransportError(f"endpoint {endpoint!r} is not of the form tcp/HOST:PORT")
    if proto not in _IP_PROTOCOLS:
        if proto.startswith("unixsock"):
            return endpoint
        raise TransportError(f"endpoint {endpoint!r}: unknown protocol {proto!r}")
    address = rest.split("#", 1)[0].split("?", 1)[0]
    host, colon, port = address.rpartition(":")
    if not colon or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise TransportError(f"endpoint {endpoint!r}: expected HOST:PORT with a port 1..65535")
    octets = host.split(".")
    if len(octets) == 4 and all(o.isdigit() for o in octets) and any(int(o) > 255 for o in octets):
        raise TransportError(f"endpoint {endpoint!r}: {host} is not an IPv4 address")
    return endpoint


def zenoh_config(endpoints: Endpoints) -> zenoh.Config:
    """A zenoh.Config for these endpoints; loopback-only unless a file says otherwise."""
    if endpoints.mode not in ("peer", "client", "router"):
        raise TransportError(f"unknown Zenoh mode {endpoints.mode!r}: peer, client or router")
    for ep in (*endpoints.listen, *endpoints.connect):
        check_endpoint(ep)
    if endpoints.config_file is not None:
        path = Path(endpoints.config_file)
        if not path.is_file():
            raise TransportError(f"no Zenoh configuration file {str(path)!r}")
        try:
            cfg = zenoh.Config.from_file(str(path))
        except Exception as exc:  # zenoh raises its own ZError
            raise TransportError(f"{path}: not a valid Zenoh configuration: {exc}") from None
        if "multicast" not in path.read_text():
            # Our defaults keep multicast scouting off; a file must ask for it by name.
            cfg.insert_json5("scouting/multicast/enabled", "false")
        if endpoints.listen:
            cfg.insert_json5("listen/endpoints", json.dumps(list(endpoints.listen)))
        if endpoints.connect:
            cfg.insert_json5("connect/endpoints", json.dumps(list(endpoints.connect)))
        return cfg
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(endpoints.mode))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    listen = list(endpoints.listen)
    if not listen and endpoints.mode != "client":
        listen = [LOOPBACK_LISTEN]
    cfg.insert_json5("listen/endpoints", json.dumps(listen))
    cfg.insert_json5("connect/endpoints", json.dumps(list(endpoints.connect)))
    if endpoints.connect and endpoints.mode == "client":
        # A client opened before its router exists waits for it instead of failing.
        cfg.insert_json5("connect/timeout_ms", "10000")
    if endpoints.lease_ms is not None:
        cfg.insert_json5("transport/link/tx/lease", str(int(endpoints.lease_ms)))
    return cfg


def open_session(endpoints: Endpoints) -> zenoh.Session:
    """Open a Zenoh session; raise TransportError with the reason if it cannot open."""
    cfg = zenoh_config(endpoints)
    try:
        return zenoh.open(cfg)
    except Exception as exc:
        raise TransportError(f"cannot open a Zenoh session: {exc}") from None


def close_session(session: zenoh.Session | None, entities: Sequence[Any]) -> None:
    """Undeclare what was declared, newest first, then close the session, even when an
    undeclare fails: a session left open with Python callbacks can hang the interpreter
    at exit (ZENOH_NOTES)."""
    try:
        for entity in reversed(entities):
            entity.undeclare()
    finally:
        if session is not None:
            session.close()


def free_port() -> int:
    """A TCP port on 127.0.0.1 that is free right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def loopback_endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


class Inbound(NamedTuple):
    """One item of an inbox: where it came from and its bytes."""

    tag: str
    key: str
    payload: bytes
    alive: bool  # False for a liveliness DELETE (or a sample DELETE)
    carried: Any = None  # in process: what the payload decodes to (see Publisher.put_with)


class Inbox:
    """One blocking queue fed by any number of Zenoh subscriptions.

    Zenoh runs callbacks on its own threads; they only enqueue. The owner's thread takes
    items with :meth:`get`, which blocks without polling and can be woken by :meth:`wake`
    (for a signal or a stop request).

    Items of a ``quiet`` tag do not wake the owner: they wait, in order, for its next
    :meth:`get`, which returns them before anything else. For an owner that only keeps
    the books (the monitor of ``swarm run``): in process, waking it for every sample
    handed the interpreter's lock to it hundreds of times a second, which cost an
    in-process run a fifth of its speed.
    """

    def __init__(self, quiet: Collection[str] = (), carried: Collection[str] = ()) -> None:
        """``carried``: the tags whose items the owner takes by their carried object when
        there is one (swarm.carried); in process, their publishers may then leave the
        bytes unmade."""
        self._queue: queue.SimpleQueue[Inbound] = queue.SimpleQueue()
        self._quiet_tags = frozenset(quiet)
        self._carried_tags = frozenset(carried)
        self._quiet: deque[Inbound] = deque()  # appends and pops are thread-safe
        # In process, the parts that feed this inbox may run in its owner's thread: this
        # is called before the owner waits on an empty inbox (see agents/scheduler.py).
        self.on_idle: Callable[[], None] | None = None

    def callback(self, tag: str) -> Callable[[zenoh.Sample], None]:
        put = self.sink(tag)
        delete = zenoh.SampleKind.DELETE

        def on_sample(sample: zenoh.Sample) -> None:
            put(
                Inbound(tag, str(sample.key_expr), sample.payload.to_bytes(), sample.kind != delete)
            )

        return on_sample

    def sink(self, tag: str) -> Callable[[Inbound], None]:
        """What :meth:`put` does with the items of ``tag``, looked up once."""
        return self._quiet.append if tag in self._quiet_tags else self._queue.put

    def takes_carried(self, tag: str) -> bool:
        return tag in self._carried_tags

    def put(self, item: Inbound) -> None:
        if item.tag in self._quiet_tags:
            self._quiet.append(item)
        else:
            self._queue.put(item)

    def wake(self, tag: str = "wake") -> None:
        self._queue.put(Inbound(tag, "", b"", True))

    def drain(self) -> list[Inbound]:
        """Everything queued right now, without blocking."""
        items = []
        while self._quiet:
            items.append(self._quiet.popleft())
        queued = self._queue
        while not queued.empty():  # only the owner takes: what is there stays there
            items.append(queued.get_nowait())
        return items

    def idle(self) -> None:
        """Let the parts run that wait for this inbox's owner (nothing over Zenoh)."""
        if self.on_idle is not None:
            self.on_idle()

    def get(self, timeout: float | None = None) -> Inbound | None:
        if self._quiet:
            return self._quiet.popleft()
        if self.on_idle is not None and self._queue.empty():
            self.on_idle()
        try:
            return self._queue.get(timeout=timeout)
        except queue.Empty:
            return self._quiet.popleft() if self._quiet else None


class StopOnSignal:
    """Base of a part whose loop waits on ``self.inbox``: SIGTERM, SIGINT or
    :meth:`request_stop` set ``stop_requested`` and wake the loop."""

    inbox: Inbox
    stop_requested: bool = False

    def request_stop(self, *_: Any) -> None:
        self.stop_requested = True
        self.inbox.wake("stop")

    def install_signal_handlers(self) -> None:
        """For a process's main part: SIGTERM and SIGINT stop it, and start the deadline
        after which a process that did not stop exits anyway (swarm.deadline)."""

        def on_signal() -> None:
            try:
                exit_if_stuck()  # armed before the part wakes to stop, and perhaps gets stuck
            finally:
                self.request_stop()

        on_stop_signal(on_signal)


def declare_liveliness_watch(session: zenoh.Session, pattern: str, inbox: Inbox, tag: str) -> Any:
    """Watch liveliness tokens matching ``pattern``; live ones are replayed at once."""
    return session.liveliness().declare_subscriber(pattern, inbox.callback(tag), history=True)

"""Opening Zenoh sessions, and the base of a part that a stop signal wakes.

The rest of the code receives a ready session. Defaults are embedded and loopback-only:
peer mode, multicast scouting off, listening on ``tcp/127.0.0.1:0`` (a free port).
A Zenoh json5 file (``--zenoh-config``) replaces the defaults, endpoints given on the
command line are added to it.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import socket
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from swarm.deadline import exit_if_stuck
from swarm.inbox import Inbox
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
    low_latency: bool = False  # ask for it: see LOW_LATENCY_MAX_SAMPLE
    one_way_gossip: bool = False  # see _one_way_gossip
    # Keep the default transport even where the configuration file asks for low latency:
    # this part's samples may not fit it (low_latency_if_fits).
    low_latency_refused: bool = False

    @classmethod
    def from_options(
        cls,
        listen: Sequence[str] | None = None,
        connect: Sequence[str] | None = None,
        mode: str = "peer",
        config_file: Path | None = None,
        low_latency: bool = False,
    ) -> Endpoints:
        return cls(
            tuple(listen or ()),
            tuple(connect or ()),
            mode,
            config_file,
            low_latency=low_latency,
            one_way_gossip=low_latency,
        )


# Zenoh's low-latency transport: a sample is written to the link by the thread that puts
# it, in one piece, and read in one piece by the receiving thread, where the default
# transport hands it to a sending thread that batches it, and splits what does not fit a
# batch. A link uses it only if both of its ends ask for it (with QoS off), and other
# links keep the default. It does not split: a sample larger than the receiving link's
# batch (49152 bytes on loopback here with the default batch size of 65535; measured:
# the batch size of either end where it is smaller) closes that link. So a part uses it
# only when none of its samples can be larger than two thirds of its configured batch
# size, and at most this (``swarm run`` asks for it, and the simulator and each host check
# their own samples: docs/performance.md). A configuration file that asks for the
# transport itself is checked the same way, with its own batch size.
LOW_LATENCY_MAX_SAMPLE = 32 * 1024


def low_latency_limit(batch_size: int) -> int:
    """The largest sample a part sends on the low-latency transport, for its
    ``transport/link/tx/batch_size``: 32 KiB is two thirds of the 49152 bytes measured
    with the default, and the same margin is kept below a smaller batch size. A link's
    batch is the smaller of its two ends': give every part the same batch size."""
    return min(LOW_LATENCY_MAX_SAMPLE, batch_size * 2 // 3)


def asks_low_latency(endpoints: Endpoints) -> bool:
    """Whether this part would open its session on the low-latency transport, asked for
    by ``--low-latency`` or by its configuration file."""
    if endpoints.low_latency_refused:
        return False
    if endpoints.low_latency:
        return True
    if endpoints.config_file is None:
        return False
    return json.loads(zenoh_config(endpoints).get_json("transport/unicast/lowlatency")) is True


def low_latency_if_fits(
    endpoints: Endpoints, largest: int, what: str, log: logging.Logger
) -> Endpoints:
    """``endpoints``, without the low-latency transport if a part's largest sample
    (``largest`` bytes, ``what`` says of which kind) could be more than it takes."""
    if not asks_low_latency(endpoints):
        return endpoints
    batch_size = json.loads(zenoh_config(endpoints).get_json("transport/link/tx/batch_size"))
    limit = low_latency_limit(int(batch_size))
    if largest > limit:
        (log.warning if endpoints.config_file is not None else log.info)(
            "the default Zenoh transport: %s may take %d bytes, more than the low-latency "
            "transport's %d (for a batch size of %d)",
            what,
            largest,
            limit,
            batch_size,
        )
        # Its peers may be on the low-latency transport: it opens its links one way too.
        refused = dataclasses.replace(endpoints, low_latency=False, low_latency_refused=True)
        return dataclasses.replace(refused, one_way_gossip=True)
    log.info("Zenoh's low-latency transport: %s of at most %d bytes", what, largest)
    return endpoints


def _ask_low_latency(cfg: zenoh.Config) -> None:
    cfg.insert_json5("transport/unicast/lowlatency", "true")
    cfg.insert_json5("transport/unicast/qos/enabled", "false")


def _one_way_gossip(cfg: zenoh.Config) -> None:
    """Two peers that learn of each other by gossip open a link each at once. With the
    low-latency transport at one end or both, both links can be lost (each end closes
    the other's) and the peers stay apart: three times in twenty for two peers. With this,
    of two peers that both have it only the one of the greater id opens the link.
    ``swarm run`` gives it to the monitor and, beside low-latency parts, the recorder
    (``swarm record --one-way-gossip``): its parts all reach each other on loopback."""
    cfg.insert_json5("scouting/gossip/autoconnect_strategy", '{peer: {to_peer: "greater-zid"}}')


def _apply_options(cfg: zenoh.Config, endpoints: Endpoints) -> None:
    if endpoints.low_latency_refused:
        cfg.insert_json5("transport/unicast/lowlatency", "false")
    elif endpoints.low_latency:
        _ask_low_latency(cfg)
    # Every part on the low-latency transport opens its links one way (_one_way_gossip),
    # unless its file sets a strategy of its own.
    low_latency = json.loads(cfg.get_json("transport/unicast/lowlatency")) is True
    own = json.loads(cfg.get_json("scouting/gossip/autoconnect_strategy")) is not None
    if endpoints.one_way_gossip or (low_latency and not own):
        _one_way_gossip(cfg)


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
        text = path.read_text()
        if "multicast" not in text:
            # Our defaults keep multicast scouting off; a file must ask for it by name.
            cfg.insert_json5("scouting/multicast/enabled", "false")
        if endpoints.listen:
            cfg.insert_json5("listen/endpoints", json.dumps(list(endpoints.listen)))
        if endpoints.connect:
            cfg.insert_json5("connect/endpoints", json.dumps(list(endpoints.connect)))
        _apply_options(cfg, endpoints)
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
    _apply_options(cfg, endpoints)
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

"""Test hosts made of Linux network namespaces, and processes run inside them.

:class:`Lan` builds a small LAN on one machine: a ``base`` namespace holds a bridge with
the router's address, and each other host is a namespace whose ``eth0`` is one end of a
veth pair plugged into that bridge. These are the only non-loopback addresses the tests
use; the root namespace is left alone. Everything is deleted by :meth:`Lan.destroy`
(deleting a namespace deletes its veth ends with it).

Run as a module inside a namespace (``python -m tests.netns relay ENDPOINT WORLD``), this
file is a relay: a Zenoh client that prints a world's samples as JSON lines, so that a
test in the root namespace can watch a world it cannot reach.
"""

from __future__ import annotations

import base64
import json
import os
import queue
import shutil
import signal
import subprocess
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import IO, Any

from swarm.inbox import Inbound
from swarm.messages import ExchangeEvent, MessageError, decode
from tests.procs import Observer, ProcessGroup

ROOT = Path(__file__).resolve().parents[1]
IP = shutil.which("ip") or "/usr/sbin/ip"
SUBNET = "10.199.0"  # a /24 on the bridge: base is .1, host i is .(10 + i)
BRIDGE = "br0"
HOST_DEV = "eth0"


def ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    """Run ``ip ARGS``; raise RuntimeError with ip's message when it fails and check."""
    done = subprocess.run([IP, *args], capture_output=True, text=True, timeout=30)
    if check and done.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {done.stderr.strip()}")
    return done


def cannot_make_namespaces() -> str | None:
    """Why network namespaces cannot be made here, or None when they can."""
    if os.geteuid() != 0:
        return "network namespaces need root (CI runs as root)"
    if not Path(IP).exists():
        return "iproute2's ip is not installed"
    probe = f"zsprobe{os.getpid()}"
    done = ip("netns", "add", probe, check=False)
    if done.returncode != 0:
        return f"ip netns add fails here: {done.stderr.strip()}"
    ip("netns", "delete", probe, check=False)
    return None


class Lan:
    """A bridge in a ``base`` namespace and one veth-linked namespace per host."""

    def __init__(self, hosts: Sequence[str], tag: str | None = None) -> None:
        self.tag = tag or f"zs{os.getpid()}"
        self.hosts = list(hosts)
        self.created: list[str] = []

    def ns(self, host: str) -> str:
        """The namespace name of ``host`` (``base`` or one of the hosts)."""
        return f"{self.tag}-{host}"

    def address(self, host: str) -> str:
        """The IPv4 address of ``host`` on the LAN."""
        if host == "base":
            return f"{SUBNET}.1"
        return f"{SUBNET}.{10 + self.hosts.index(host)}"

    def port_dev(self, host: str) -> str:
        """The name, in base, of the bridge port that leads to ``host``."""
        return f"p{self.hosts.index(host)}"

    def create(self) -> None:
        """Make the namespaces, the bridge and the links; undo what was made on failure."""
        try:
            base = self.ns("base")
            self._add(base)
            ip("-n", base, "link", "add", BRIDGE, "type", "bridge")
            ip("-n", base, "addr", "add", f"{self.address('base')}/24", "dev", BRIDGE)
            ip("-n", base, "link", "set", BRIDGE, "up")
            for host in self.hosts:
                ns, port = self.ns(host), self.port_dev(host)
                self._add(ns)
                ip("-n", base, "link", "add", port, "type", "veth", "peer", HOST_DEV, "netns", ns)
                ip("-n", base, "link", "set", port, "master", BRIDGE, "up")
                ip("-n", ns, "addr", "add", f"{self.address(host)}/24", "dev", HOST_DEV)
                ip("-n", ns, "link", "set", HOST_DEV, "up")
        except BaseException:
            self.destroy()
            raise

    def _add(self, ns: str) -> None:
        ip("netns", "add", ns)
        self.created.append(ns)
        ip("-n", ns, "link", "set", "lo", "up")

    def set_link(self, host: str, up: bool) -> None:
        """``ip link set eth0 up|down`` on ``host``: plug its cable in or pull it out."""
        ip("-n", self.ns(host), "link", "set", HOST_DEV, "up" if up else "down")

    def prefix(self, host: str) -> list[str]:
        """The command prefix that runs a command inside ``host``."""
        return [IP, "netns", "exec", self.ns(host)]

    def destroy(self) -> None:
        """Delete every namespace this Lan made (their veth ends go with them)."""
        while self.created:
            ip("netns", "delete", self.created.pop(), check=False)


class HostProcesses(ProcessGroup):
    """A :class:`ProcessGroup` whose processes run inside the hosts of a :class:`Lan`."""

    def __init__(self, logs: Path, lan: Lan) -> None:
        super().__init__(logs)
        self.lan = lan

    def start_in(
        self,
        host: str,
        name: str,
        *argv: str,
        module: str = "swarm",
        env: dict[str, str] | None = None,
    ) -> subprocess.Popen[bytes]:
        """Start ``python -m MODULE ARGV`` in ``host`` (``ip netns exec`` execs it, so the
        PID is the Python process's own)."""
        self.logs.mkdir(parents=True, exist_ok=True)
        with (self.logs / f"{name}.log").open("wb") as fh:
            proc = subprocess.Popen(
                [*self.lan.prefix(host), sys.executable, "-m", module, *argv],
                stdout=fh,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                cwd=ROOT,
                env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})},
                start_new_session=True,
            )
        self.procs[name] = proc
        return proc


class _LineInbox:
    """What :class:`Observer` reads from, fed by the relay's JSON lines."""

    def __init__(self) -> None:
        self.queue: queue.SimpleQueue[Inbound] = queue.SimpleQueue()

    def get(self, timeout: float | None = None) -> Inbound | None:
        try:
            return self.queue.get(timeout=timeout)
        except queue.Empty:
            return None


class RelayObserver(Observer):
    """An :class:`Observer` of a world in another namespace, through a relay process.

    The relay (``python -m tests.netns relay``) runs in ``host``, is a client of the
    router at ``endpoint``, and declares the observer token ``name`` once it listens.
    """

    def __init__(
        self, procs: HostProcesses, host: str, endpoint: str, world_id: str, name: str = "test"
    ) -> None:
        # No session of our own: every attribute Observer reads is set here.
        from swarm.keys import WorldKeys

        self.keys = WorldKeys(world_id)
        self.inbox = _LineInbox()  # type: ignore[assignment]
        self.entities = []
        self.status = {}
        self.world_states = []
        self.odom = {}
        self.agents = set()
        self.sim_alive = False
        self.exchanges: dict[str, list[ExchangeEvent]] = {}
        self.ready = threading.Event()
        self.procs = procs
        self.proc = subprocess.Popen(
            [*procs.lan.prefix(host), sys.executable, "-m", "tests.netns", "relay"]
            + [endpoint, world_id, name],
            stdout=subprocess.PIPE,
            stderr=(procs.logs / "relay.log").open("wb"),
            stdin=subprocess.DEVNULL,
            cwd=ROOT,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
            start_new_session=True,
        )
        procs.procs["relay"] = self.proc
        self.reader = threading.Thread(target=self._read, args=(self.proc.stdout,), daemon=True)
        self.reader.start()

    def _read(self, stream: IO[bytes]) -> None:
        for line in stream:
            item = json.loads(line)
            if item["tag"] == "ready":
                self.ready.set()
                continue
            inbound = Inbound(
                item["tag"], item["key"], base64.b64decode(item["payload"]), item["alive"]
            )
            if inbound.tag == "exchange":
                name = self.keys.robot_of(inbound.key)
                try:
                    event = decode(ExchangeEvent, inbound.payload)
                except MessageError:
                    continue
                self.exchanges.setdefault(name or "?", []).append(event)
            self.inbox.queue.put(inbound)

    def wait_ready(self, timeout: float = 60.0) -> None:
        """Wait until the relay listens (and has declared its observer token)."""
        if not self.ready.wait(timeout):
            raise AssertionError("the relay did not start:\n" + self.procs.log("relay"))

    def watch_odometry(self, robot: str) -> None:
        """The relay always watches every robot's odometry."""

    def close(self) -> None:
        """Stop the relay, then take in every sample it printed: the exchange events are
        recorded as they are read, the rest only when taken, so a check made after the
        world's end would otherwise see events whose odometry is still queued."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        self.proc.wait(timeout=15)
        self.reader.join(timeout=15)
        assert not self.reader.is_alive(), "the relay's output did not end"
        while self._take(0):
            pass


def relay(endpoint: str, world_id: str, name: str) -> int:
    """Print a world's samples as JSON lines until SIGTERM (runs inside a namespace)."""
    from swarm.keys import WorldKeys
    from swarm.transport import Endpoints, close_session, open_session

    keys = WorldKeys(world_id)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    lock = threading.Lock()
    out = sys.stdout

    def emit(tag: str) -> Any:
        def on_sample(sample: Any) -> None:
            line = json.dumps(
                {
                    "tag": tag,
                    "key": str(sample.key_expr),
                    "payload": base64.b64encode(sample.payload.to_bytes()).decode(),
                    "alive": sample.kind != _delete(),
                }
            )
            with lock:
                out.write(line + "\n")
                out.flush()

        return on_sample

    session = open_session(Endpoints(connect=(endpoint,), mode="client"))
    entities: list[Any] = []
    try:
        subscribe, live = session.declare_subscriber, session.liveliness()
        entities.append(subscribe(keys.all_status, emit("status")))
        entities.append(subscribe(keys.world_state, emit("world")))
        entities.append(subscribe(f"{keys.prefix}/robot/*/odom", emit("odom")))
        entities.append(subscribe(keys.all_exchange_events, emit("exchange")))
        entities.append(live.declare_subscriber(keys.alive_agents, emit("agent"), history=True))
        entities.append(live.declare_subscriber(keys.alive_sim, emit("sim"), history=True))
        entities.append(live.declare_token(keys.alive_observer(name)))
        with lock:
            out.write(json.dumps({"tag": "ready"}) + "\n")
            out.flush()
        while not stop.wait(1.0):
            pass
    finally:
        close_session(session, entities)
    return 0


def _delete() -> Any:
    import zenoh

    return zenoh.SampleKind.DELETE


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "relay":
        sys.exit(relay(*sys.argv[2:5]))
    sys.exit("usage: python -m tests.netns relay ENDPOINT WORLD_ID OBSERVER_NAME")

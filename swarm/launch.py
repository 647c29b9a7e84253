"""``swarm launch MANIFEST --host NAME``: start one host's processes and supervise them.

A manifest (TOML) names the hosts of a deployment and what runs on each:

    [deployment]
    world_id = "lab"
    seed = 1
    world = "paper"
    connect = ["tcp/ROUTER_ADDRESS:7447"]  # where clients find the router
    zenoh_config = "deploy/client.json5"   # for every process but the router

    [[hosts]]
    name = "base"
    [[hosts.processes]]
    kind = "router"                        # router, sim, agent, record
    listen = ["tcp/ROUTER_ADDRESS:7447"]
    [[hosts.processes]]
    kind = "sim"
    args = ["--duration", "7200"]

    [[hosts]]
    name = "pioneer1"
    [[hosts.processes]]
    kind = "agent"
    robot = "r0"
    mode = "hybrid"

A process that crashes (non-zero exit) is started again after a back-off that doubles
from 1 s up to 30 s; one that exits 0 (its world ended) is not. Each logs to its own file.
"""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import threading
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

from swarm.config import ConfigError
from swarm.signals import on_stop_signal

log = logging.getLogger("swarm.launch")

KINDS = ("router", "sim", "agent", "record")
BACKOFF_START_S = 1.0
BACKOFF_MAX_S = 30.0


@dataclass
class ProcessSpec:
    name: str
    kind: str
    args: list[str]


@dataclass
class Supervised:
    spec: ProcessSpec
    log_path: Path
    process: subprocess.Popen[bytes] | None = None
    starts: int = 0
    backoff: float = BACKOFF_START_S
    restart_at: float | None = None
    finished: bool = False


def load_manifest(path: Path, host: str) -> list[ProcessSpec]:
    """The processes of ``host``, as ``swarm`` command lines; ConfigError when unusable."""
    if not path.is_file():
        raise ConfigError(f"no manifest {str(path)!r}")
    try:
        table = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    dep = table.get("deployment", {})
    hosts = {h.get("name"): h for h in table.get("hosts", []) if isinstance(h, dict)}
    if host not in hosts:
        raise ConfigError(f"{path}: no host {host!r} (hosts: {', '.join(map(str, hosts))})")
    common = ["--world-id", str(dep.get("world_id", "default"))]
    connect = [a for ep in dep.get("connect", []) for a in ("--connect", str(ep))]
    zcfg = ["--zenoh-config", str(dep["zenoh_config"])] if dep.get("zenoh_config") else []
    specs = []
    for k, proc in enumerate(hosts[host].get("processes", [])):
        kind = proc.get("kind")
        if kind not in KINDS:
            raise ConfigError(f"{path}: host {host} process {k}: kind must be one of {KINDS}")
        args = [kind]
        listen = [a for ep in proc.get("listen", []) for a in ("--listen", str(ep))]
        if kind == "router":
            args += listen + [a for ep in proc.get("connect", []) for a in ("--connect", str(ep))]
            if proc.get("config"):
                args += ["--config", str(proc["config"])]
            name = proc.get("name", "router")
        else:
            args += common + zcfg + connect + listen
            if kind in ("sim", "agent"):
                args += [
                    "--world",
                    str(dep.get("world", "paper")),
                    "--seed",
                    str(dep.get("seed", 1)),
                ]
            if kind == "agent":
                if "robot" not in proc:
                    raise ConfigError(f"{path}: host {host} process {k}: an agent needs a robot")
                args += ["--robot", str(proc["robot"]), "--mode", str(proc.get("mode", "rl"))]
                name = proc.get("name", f"agent-{proc['robot']}")
            elif kind == "record":
                args += ["--out", str(proc.get("out", f"{host}-session.zlog"))]
                name = proc.get("name", "record")
            else:
                name = proc.get("name", kind)
        args += [str(a) for a in proc.get("args", [])]
        specs.append(ProcessSpec(str(name), kind, args))
    names = [s.name for s in specs]
    if len(set(names)) != len(names):
        raise ConfigError(f"{path}: host {host} has two processes of the same name")
    return specs


class Launcher:
    def __init__(self, specs: list[ProcessSpec], logs: Path) -> None:
        logs.mkdir(parents=True, exist_ok=True)
        self.items = [Supervised(s, logs / f"{s.name}.log") for s in specs]
        self.stop = threading.Event()

    def _start(self, item: Supervised) -> None:
        with item.log_path.open("ab") as fh:
            item.process = subprocess.Popen(
                [sys.executable, "-m", "swarm", *item.spec.args],
                stdout=fh,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                start_new_session=True,
                env={**os.environ, "SWARM_DIE_WITH_PARENT": "1", "PYTHONUNBUFFERED": "1"},
            )
        item.starts += 1
        item.restart_at = None
        print(f"started {item.spec.name} pid {item.process.pid} (start {item.starts})", flush=True)

    def run(self) -> int:
        for item in self.items:
            self._start(item)
        try:
            while not self.stop.is_set():
                now = time.monotonic()
                for item in self.items:
                    self._supervise(item, now)
                if all(i.finished for i in self.items):
                    return 0
                self.stop.wait(0.2)  # supervision period
        finally:
            self._stop_all()
        return 0

    def _supervise(self, item: Supervised, now: float) -> None:
        proc = item.process
        if item.finished:
            return
        if proc is not None and proc.poll() is not None:
            code = proc.returncode
            item.process = None
            if code == 0:
                item.finished = True
                print(f"{item.spec.name} finished", flush=True)
                return
            item.restart_at = now + item.backoff
            print(
                f"{item.spec.name} exited with {code}; restarting in {item.backoff:.0f} s",
                flush=True,
            )
            item.backoff = min(item.backoff * 2, BACKOFF_MAX_S)
        if item.process is None and item.restart_at is not None and now >= item.restart_at:
            self._start(item)

    def _stop_all(self) -> None:
        """SIGTERM every process, routers last: the world's end (or a recorder's last
        samples) must still reach the other hosts through this host's router."""
        for routers in (False, True):
            running = [
                i.process
                for i in self.items
                if i.process and i.process.poll() is None and (i.spec.kind == "router") == routers
            ]
            for proc in running:
                proc.send_signal(signal.SIGTERM)
            for proc in running:
                try:
                    proc.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()


def run_launch(manifest: Path, host: str, logs: Path) -> int:
    launcher = Launcher(load_manifest(manifest, host), logs)

    on_stop_signal(launcher.stop.set)
    return launcher.run()

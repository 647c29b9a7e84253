"""The null lockstep: the processes and messages of a 3-robot lockstep run, with no work.

``sim`` role: per tick, publish a pre-encoded sense frame of a real run's size to each
robot's sense key and wait, through the same Inbox, for every robot's cmd/vel. ``agent``
role: answer each sense frame with a pre-encoded command. ``pingpong`` roles measure the
raw pub/sub round trip between two processes. The benchmark (bench.py) runs them.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import zenoh

from swarm.keys import WorldKeys
from swarm.transport import Endpoints, Inbox, open_session


def sim(args: argparse.Namespace) -> None:
    keys = WorldKeys(args.world_id)
    names = [f"r{i}" for i in range(args.robots)]
    session = open_session(Endpoints(listen=(args.endpoint,)))
    inbox = Inbox()
    block = zenoh.CongestionControl.BLOCK
    sub = session.declare_subscriber(keys.all_commands, inbox.callback("cmd"))
    pubs = [
        session.declare_publisher(keys.robot(n).sense, congestion_control=block, express=True)
        for n in names
    ]
    ready = session.liveliness().declare_subscriber(
        keys.alive_agents, inbox.callback("agent"), history=True
    )
    live: set[str] = set()
    while len(live) < len(names):
        item = inbox.get(timeout=30)
        if item is None:
            raise SystemExit("agents did not come")
        if item.tag == "agent" and item.alive:
            live.add(item.key.rsplit("/", 1)[-1])
    frame = b"\x00" * args.frame_bytes
    periods = []
    for tick in range(args.ticks + args.warmup):
        t0 = time.perf_counter()
        payload = tick.to_bytes(4, "little") + frame
        for pub in pubs:
            pub.put(payload)
        waiting = len(names)
        while waiting:
            item = inbox.get()
            if item is not None and item.tag == "cmd":
                waiting -= 1
        if tick >= args.warmup:
            periods.append(time.perf_counter() - t0)
    for pub in pubs:
        pub.put(b"")
    periods.sort()
    print(
        json.dumps({"median_s": periods[len(periods) // 2], "mean_s": sum(periods) / len(periods)})
    )
    sys.stdout.flush()
    ready.undeclare()
    sub.undeclare()
    for pub in pubs:
        pub.undeclare()
    session.close()


def agent(args: argparse.Namespace) -> None:
    keys = WorldKeys(args.world_id)
    rk = keys.robot(args.robot)
    session = open_session(Endpoints(connect=(args.endpoint,)))
    inbox = Inbox()
    sub = session.declare_subscriber(rk.sense, inbox.callback("sense"))
    pub = session.declare_publisher(
        rk.cmd_vel, congestion_control=zenoh.CongestionControl.BLOCK, express=True
    )
    token = session.liveliness().declare_token(rk.alive_agent)
    command = b"\x00" * args.command_bytes
    while True:
        item = inbox.get()
        if item is None or not item.payload:
            break
        pub.put(command)
    token.undeclare()
    sub.undeclare()
    pub.undeclare()
    session.close()


def ping(args: argparse.Namespace) -> None:
    session = open_session(Endpoints(listen=(args.endpoint,)))
    inbox = Inbox()
    sub = session.declare_subscriber("bench/pong", inbox.callback("pong"))
    pub = session.declare_publisher("bench/ping", express=True)
    ready = session.liveliness().declare_subscriber(
        "bench/alive", inbox.callback("alive"), history=True
    )
    while (item := inbox.get(timeout=30)) is not None and item.tag != "alive":
        pass
    payload = b"\x00" * 64
    times = []
    for i in range(args.ticks + args.warmup):
        t0 = time.perf_counter()
        pub.put(payload)
        while (item := inbox.get()) is not None and item.tag != "pong":
            pass
        if i >= args.warmup:
            times.append(time.perf_counter() - t0)
    pub.put(b"")
    times.sort()
    print(json.dumps({"median_s": times[len(times) // 2], "mean_s": sum(times) / len(times)}))
    sys.stdout.flush()
    ready.undeclare()
    sub.undeclare()
    pub.undeclare()
    session.close()


def pong(args: argparse.Namespace) -> None:
    session = open_session(Endpoints(connect=(args.endpoint,)))
    inbox = Inbox()
    sub = session.declare_subscriber("bench/ping", inbox.callback("ping"))
    pub = session.declare_publisher("bench/pong", express=True)
    token = session.liveliness().declare_token("bench/alive")
    while (item := inbox.get()) is not None and item.payload:
        pub.put(item.payload)
    token.undeclare()
    sub.undeclare()
    pub.undeclare()
    session.close()


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("role", choices=["sim", "agent", "ping", "pong"])
    parser.add_argument("--endpoint", required=True)
    parser.add_argument("--world-id", default="null")
    parser.add_argument("--robots", type=int, default=3)
    parser.add_argument("--robot", default="r0")
    parser.add_argument("--ticks", type=int, default=3000)
    parser.add_argument("--warmup", type=int, default=200)
    parser.add_argument("--frame-bytes", type=int, default=700)
    parser.add_argument("--command-bytes", type=int, default=40)
    args = parser.parse_args()
    {"sim": sim, "agent": agent, "ping": ping, "pong": pong}[args.role](args)


if __name__ == "__main__":
    main()

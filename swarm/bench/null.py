"""The null lockstep: the processes and messages of a lockstep run, with no work.

``sim`` role: per tick, publish a pre-encoded sense frame of a real run's size to each
robot's sense key (or, with ``--batch``, one batch of them all) and wait, through the
same Inbox, for every robot's cmd/vel (or the one command batch). ``agent`` role: answer
each frame with a pre-encoded command; ``--robot`` repeated hosts several robots in one
process, as ``swarm agent`` does. ``ping``/``pong`` measure the raw pub/sub round trip
between two processes. ``swarm bench`` runs them: ``python -m swarm.bench.null ROLE``,
the hosted null lockstep with ``--low-latency`` (Zenoh's low-latency transport, which
``swarm run``'s simulator and single host take for samples this small), the others
without.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import zenoh

from swarm.bus import ZenohBus
from swarm.inbox import Inbox
from swarm.keys import WorldKeys
from swarm.transport import Endpoints, open_session


def sim(args: argparse.Namespace) -> None:
    keys = WorldKeys(args.world_id)
    names = [f"r{i}" for i in range(args.robots)]
    session = open_session(Endpoints(listen=(args.endpoint,), low_latency=args.low_latency))
    inbox = Inbox()
    block = zenoh.CongestionControl.BLOCK
    commands = keys.all_cmd_batches if args.batch else keys.all_commands
    # The one subscription the agents answer through is the inbox's channel, as in a run.
    sub = ZenohBus(session).subscribe(commands, inbox, "cmd", channel=True)
    sense_keys = [keys.sense_batch] if args.batch else [keys.robot(n).sense for n in names]
    pubs = [
        session.declare_publisher(key, congestion_control=block, express=True) for key in sense_keys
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
    frame = b"\x00" * (args.frame_bytes * (len(names) if args.batch else 1))
    periods = []
    for tick in range(args.ticks + args.warmup):
        t0 = time.perf_counter()
        payload = tick.to_bytes(4, "little") + frame
        for pub in pubs:
            pub.put(payload)
        waiting = 1 if args.batch else len(names)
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
    robots = [keys.robot(name) for name in args.robot or ["r0"]]
    session = open_session(Endpoints(connect=(args.endpoint,), low_latency=args.low_latency))
    inbox = Inbox()
    block = zenoh.CongestionControl.BLOCK
    entities: list = []
    bus = ZenohBus(session)
    if args.batch:
        entities.append(bus.subscribe(keys.sense_batch, inbox, "sense", channel=True))
        key = keys.cmd_batch(f"host-{robots[0].name}")
        pubs = {"": session.declare_publisher(key, congestion_control=block, express=True)}
    else:
        for rk in robots:
            one = len(robots) == 1  # as a host: a single robot's frames are its channel
            entities.append(bus.subscribe(rk.sense, inbox, "sense", channel=one))
        pubs = {
            rk.sense: session.declare_publisher(rk.cmd_vel, congestion_control=block, express=True)
            for rk in robots
        }
    entities += list(pubs.values())
    entities += [session.liveliness().declare_token(rk.alive_agent) for rk in robots]
    command = b"\x00" * args.command_bytes * (len(robots) if args.batch else 1)
    while True:
        item = inbox.get()
        if item is None or not item.payload:
            break
        pubs["" if args.batch else item.key].put(command)
    for entity in reversed(entities):
        entity.undeclare()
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
    parser.add_argument("--robot", action="append", help="a robot to host (repeatable)")
    parser.add_argument("--batch", action="store_true", help="one sample per tick each way")
    parser.add_argument(
        "--low-latency", action="store_true", help="Zenoh's low-latency transport, as swarm run"
    )
    parser.add_argument("--ticks", type=int, default=3000)
    parser.add_argument("--warmup", type=int, default=200)
    parser.add_argument("--frame-bytes", type=int, default=700)
    parser.add_argument("--command-bytes", type=int, default=40)
    args = parser.parse_args()
    {"sim": sim, "agent": agent, "ping": ping, "pong": pong}[args.role](args)


if __name__ == "__main__":
    main()

"""How many messages one knowledge exchange costs, with 3 and with 100 agents.

Every agent is a real KnowledgeExchange on its own Zenoh session (clients of one router on
loopback, in this process); agents stand at random points of the arena. Each agent asks
once; we count the queries that reached an agent's queryable and the answers that came
back, for the grid-cell discovery the agents use and, as the baseline, for a query to
every agent (``exchange/all``, what a design without the first cut by range would send).

Usage: python benchmarks/exchange_messages.py [--agents 3 100] [--seed 1]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import random
import statistics
from typing import Any

import zenoh

from agents.exchange import KnowledgeExchange, Snapshot
from swarm.bus import ZenohBus
from swarm.config import load_config
from swarm.drops import DropCounter
from swarm.keys import WorldKeys
from swarm.transport import free_port, loopback_endpoint


class CountingExchange(KnowledgeExchange):
    queries_seen = 0

    def _answer_query(self, *args: Any, **kwargs: Any) -> Any:
        type(self).queries_seen += 1
        return super()._answer_query(*args, **kwargs)


def session(mode: str, **endpoints: list[str]) -> zenoh.Session:
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(mode))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("listen/endpoints", json.dumps(endpoints.get("listen", [])))
    cfg.insert_json5("connect/endpoints", json.dumps(endpoints.get("connect", [])))
    return zenoh.open(cfg)


def measure(n: int, seed: int, arena: tuple[float, float]) -> dict[str, float]:
    cfg = load_config("paper")
    world = dataclasses.replace(cfg.world, width=arena[0], height=arena[1])
    cfg = dataclasses.replace(cfg, world=world)
    keys = WorldKeys("bench")
    ep = loopback_endpoint(free_port())
    router = session("router", listen=[ep])
    rng = random.Random(seed)
    sessions, exchanges = [], []
    import logging

    drops = DropCounter(logging.getLogger("bench"))
    try:
        for i in range(n):
            s = session("client", connect=[ep])
            sessions.append(s)
            ex = CountingExchange(
                ZenohBus(s),
                keys,
                keys.robot(f"r{i}"),
                cfg,
                lambda stream, i=i: random.Random(f"{seed}:{i}:{stream}"),
                drops,
            )
            x, y = rng.uniform(0.3, arena[0] - 0.3), rng.uniform(0.3, arena[1] - 0.3)
            ex.snapshots[0] = Snapshot(0, (0.5, 0.5), 10.0, x, y)
            ex._move_to(x, y)
            exchanges.append(ex)
        results = {}
        for scope in ("range", "all"):
            per_ask, answers = [], []
            for ex in exchanges:
                CountingExchange.queries_seen = 0
                offers, _ = ex._ask(scope, ex.snapshots[0])
                with ex.lock:
                    ex.pending.clear()
                per_ask.append(CountingExchange.queries_seen)
                answers.append(len(offers))
            results[f"{scope}_sent"] = 9 if scope == "range" else 1
            results[f"{scope}_delivered"] = statistics.mean(per_ask)
            results[f"{scope}_answers"] = statistics.mean(answers)
        return results
    finally:
        for ex in exchanges:
            ex.undeclare()
        for s in sessions:
            s.close()
        router.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, nargs="+", default=[3, 100])
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    print("per exchange: queries sent by the asker / delivered to agents / answers")
    print(f"{'agents':>6} {'arena':>9} {'grid cells (ours)':>24} {'to every agent':>24}")
    for n in args.agents:
        for arena in ((8.0, 6.0), (80.0, 60.0)) if n > 3 else ((8.0, 6.0),):
            r = measure(n, args.seed, arena)
            cells = f"{r['range_sent']} / {r['range_delivered']:.1f} / {r['range_answers']:.1f}"
            every = f"{r['all_sent']} / {r['all_delivered']:.1f} / {r['all_answers']:.1f}"
            print(f"{n:>6} {f'{arena[0]:.0f}x{arena[1]:.0f}':>9} {cells:>24} {every:>24}")


if __name__ == "__main__":
    main()

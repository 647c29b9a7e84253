"""The engine alone, for ``swarm bench``: physics and every robot's sensors, no I/O.

``python -m simulator.bench --robots 30 --world FILE`` steps the world with random
commands (given for all robots at once, as a batched host gives them) and prints one
JSON line: the best tick period over repeats, and its median and worst.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

from simulator.engine import Engine
from swarm.config import load_config


def measure(world: str, robots: int | None, ticks: int, repeats: int, seed: int) -> dict:
    cfg = load_config(world, robots=robots)
    engine = Engine(cfg.world, seed)
    n = len(engine.names)
    rng = np.random.default_rng(seed)
    everyone = np.arange(n)
    periods = []
    for _ in range(repeats):
        v, w = rng.uniform(-0.1, 0.5, (ticks, n)), rng.uniform(-1.0, 1.0, (ticks, n))
        t0 = time.perf_counter()
        for k in range(ticks):
            engine.sense_arrays()
            engine.commands(everyone, v[k], w[k])
            engine.step()
        periods.append((time.perf_counter() - t0) / ticks)
    return {
        "robots": n,
        "min_s": min(periods),
        "median_s": statistics.median(periods),
        "max_s": max(periods),
        "dt": cfg.world.dt,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world", default="paper")
    parser.add_argument("--robots", type=int, default=None)
    parser.add_argument("--ticks", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    print(json.dumps(measure(args.world, args.robots, args.ticks, args.repeats, args.seed)))


if __name__ == "__main__":
    main()

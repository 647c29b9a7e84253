"""Speed of the lockstep, measured in one run on this machine, printed as ratios.

1. raw: the Zenoh pub/sub round trip between two processes (64 bytes);
2. null: the null lockstep, the processes and messages of a 3-robot run doing no work;
3. run: a real 3-robot lockstep ``swarm run`` of the paper world.

Usage: python benchmarks/bench.py [--duration 600] [--ticks 3000]
Figures are medians per tick; the ratios are what to compare across machines.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from swarm.transport import free_port, loopback_endpoint

HERE = Path(__file__).resolve().parent
NULL = str(HERE / "null_lockstep.py")


def _run_pair(server: list[str], clients: list[list[str]], timeout: float = 300) -> dict:
    procs = [subprocess.Popen(c, stdout=subprocess.DEVNULL) for c in clients]
    try:
        out = subprocess.run(server, capture_output=True, text=True, timeout=timeout, check=True)
        return json.loads(out.stdout.strip().splitlines()[-1])
    finally:
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def raw_round_trip(ticks: int) -> float:
    ep = loopback_endpoint(free_port())
    common = ["--endpoint", ep, "--ticks", str(ticks)]
    result = _run_pair(
        [sys.executable, NULL, "ping", *common], [[sys.executable, NULL, "pong", *common]]
    )
    return result["median_s"]


def null_lockstep(ticks: int, robots: int) -> float:
    ep = loopback_endpoint(free_port())
    common = ["--endpoint", ep, "--ticks", str(ticks), "--robots", str(robots)]
    agents = [[sys.executable, NULL, "agent", *common, "--robot", f"r{i}"] for i in range(robots)]
    result = _run_pair([sys.executable, NULL, "sim", *common], agents)
    return result["median_s"]


def swarm_run(duration: float, robots: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        subprocess.run(
            [
                sys.executable,
                "-m",
                "swarm",
                "run",
                "--robots",
                str(robots),
                "--duration",
                str(duration),
                "--out",
                str(out),
                "--no-progress",
                "--no-plots",
                "--seed",
                "1",
            ],
            check=True,
            stdout=subprocess.DEVNULL,
            timeout=3600,
        )
        return json.loads((out / "summary.json").read_text())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=600.0, help="simulated s of the run")
    parser.add_argument("--ticks", type=int, default=3000, help="ticks of the raw and null tests")
    parser.add_argument("--robots", type=int, default=3)
    args = parser.parse_args()

    raw = raw_round_trip(args.ticks)
    null = null_lockstep(args.ticks, args.robots)
    summary = swarm_run(args.duration, args.robots)
    dt = summary["config"]["world"]["dt"]
    ticks = summary["duration_s"] / dt
    tick = summary["wall_s"] / ticks
    rtf = summary["real_time_factor"]
    null_rtf = dt / null

    print(f"{'measure':44s} {'per tick':>12s} {'x real time':>12s}")
    print(f"{'raw Zenoh pub/sub round trip (2 processes)':44s} {raw * 1e6:10.0f} us {'':>12s}")
    print(
        f"{f'null lockstep ({args.robots} agent processes)':44s} {null * 1e6:10.0f} us "
        f"{null_rtf:11.0f}x"
    )
    print(f"{f'swarm run, {args.robots} robots, lockstep':44s} {tick * 1e6:10.0f} us {rtf:11.0f}x")
    print()
    print(f"null lockstep / raw round trip : {null / raw:6.2f}")
    print(
        f"swarm run / null lockstep      : {tick / null:6.2f}  (our code's overhead over Zenoh's)"
    )
    print(
        f"swarm run real-time factor     : {rtf:6.0f}x  (target >= 200x; "
        f"a 2-hour trial in {7200 / rtf:.0f} s)"
    )


if __name__ == "__main__":
    main()

"""Does Q-learning (rl) earn more task points than random action choice? Seeded swarm runs.

Usage: python benchmarks/rl_vs_random.py [--seeds 5] [--duration 7200] [--out runs/modes]
Runs ``swarm run`` for each seed and mode (skipping runs whose summary.json exists) and
prints per-mode means, the per-seed difference, and Welch's t statistic.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
from pathlib import Path

MODES = ("random", "rl")


def run(out: Path, mode: str, seed: int, duration: float) -> dict:
    summary = out / "summary.json"
    if not summary.exists():
        subprocess.run(
            [
                sys.executable,
                "-m",
                "swarm",
                "run",
                "--mode",
                mode,
                "--seed",
                str(seed),
                "--duration",
                str(duration),
                "--out",
                str(out),
                "--no-progress",
            ],
            check=True,
            stdout=subprocess.DEVNULL,
        )
    return json.loads(summary.read_text())


def welch_t(a: list[float], b: list[float]) -> float:
    va, vb = statistics.variance(a) / len(a), statistics.variance(b) / len(b)
    return (statistics.mean(a) - statistics.mean(b)) / math.sqrt(va + vb)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--duration", type=float, default=7200.0)
    parser.add_argument("--out", type=Path, default=Path("runs/modes"))
    args = parser.parse_args()

    results: dict[str, list[dict]] = {m: [] for m in MODES}
    for seed in range(1, args.seeds + 1):
        for mode in MODES:
            results[mode].append(run(args.out / f"{mode}-s{seed}", mode, seed, args.duration))

    def per_run(summary: dict, key: str) -> float:
        if key == "mean_lifetime_s":
            return statistics.mean(r[key] for r in summary["robots"])
        return summary["totals"][key]

    print(f"{args.seeds} seeds x {args.duration:.0f} simulated s, 3 robots")
    print(
        f"{'seed':>4} "
        + " ".join(f"{m + ' ' + k:>22}" for m in MODES for k in ("points", "deaths"))
    )
    for i in range(args.seeds):
        cells = [
            f"{per_run(results[m][i], k):22.1f}" for m in MODES for k in ("task_points", "deaths")
        ]
        print(f"{i + 1:>4} " + " ".join(cells))
    for key in ("task_points", "deaths", "mean_lifetime_s"):
        values = {m: [per_run(s, key) for s in results[m]] for m in MODES}
        means = {m: statistics.mean(v) for m, v in values.items()}
        line = ", ".join(
            f"{m} {means[m]:.1f} (sd {statistics.stdev(values[m]):.1f})" for m in MODES
        )
        print(
            f"mean {key}: {line}; rl / random = {means['rl'] / means['random']:.3f}; "
            f"Welch t = {welch_t(values['rl'], values['random']):.2f}"
        )


if __name__ == "__main__":
    main()

"""Soak: 10 robots for 4 simulated hours in lockstep with a recorder.

Prints the resident memory of every process after the first simulated hour and at the
end (target: no growth beyond 10 %), the drops every process counted, and whether the
recording holds every valid message (every robot's sense frame and command of every
tick: target zero lost).

Usage: python benchmarks/soak.py [--robots 10] [--hours 4] [--out /tmp/soak]
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

from swarm.bench.main import _descendants
from swarm.messages import Telemetry, WorldState, decode
from swarm.recording.info import log_info
from swarm.recording.logfile import LogReader

SIMULATED = re.compile(r"simulated (\d+) s")


def rss_mib(pid: int) -> tuple[str, float] | None:
    try:
        status = Path(f"/proc/{pid}/status").read_text()
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return None
    words = [a.decode() for a in argv if a]
    if len(words) < 4 or words[2] != "swarm":
        return None
    role = words[3] + ("-" + words[words.index("--robot") + 1] if "--robot" in words else "")
    for line in status.splitlines():
        if line.startswith("VmRSS:"):
            return role, int(line.split()[1]) / 1024
    return None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=10)
    parser.add_argument("--hours", type=float, default=4.0)
    parser.add_argument("--out", type=Path, default=Path("/tmp/soak"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    log = args.out / "session.zlog"
    if log.exists():
        log.unlink()
    duration = args.hours * 3600
    cmd = [sys.executable, "-m", "swarm", "run", "--robots", str(args.robots), "--duration"]
    cmd += [str(duration), "--record", str(log), "--out", str(args.out / "run")]
    cmd += ["--no-progress", "--no-plots", "--log-level", "info"]
    wall0 = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    sim_time = [0.0]
    samples: list[tuple[float, dict[str, float]]] = []  # (simulated s, role -> MiB)

    def watch() -> None:
        while proc.poll() is None:
            found = {}
            for pid in _descendants(proc.pid):
                got = rss_mib(pid)
                if got is not None:
                    found[got[0]] = got[1]
            samples.append((sim_time[0], found))
            time.sleep(2.0)  # a sampling period, not a wait for correctness

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    assert proc.stdout is not None
    for line in proc.stdout:
        if match := SIMULATED.search(line):
            sim_time[0] = float(match.group(1))
    code = proc.wait()
    watcher.join()
    wall = time.monotonic() - wall0
    print(f"swarm run exited {code} after {wall:.0f} s of wall time ({duration / wall:.1f}x)")

    hour = min(3600.0, duration / 4)
    after_hour: dict[str, float] = {}
    end: dict[str, float] = {}
    for t, found in samples:
        for role, mib in found.items():
            if t >= hour:
                after_hour.setdefault(role, mib)
            end[role] = mib  # the last value seen while the process lived
    print(f"\n{'process':14s} {'after 1 h (MiB)':>16s} {'at the end (MiB)':>17s} {'growth':>8s}")
    worst = 0.0
    for role in sorted(after_hour):
        a, b = after_hour[role], end[role]
        growth = (b - a) / a * 100
        worst = max(worst, growth)
        print(f"{role:14s} {a:16.1f} {b:17.1f} {growth:7.1f}%")
    print(f"largest growth after the first hour: {worst:.1f}% (target <= 10%)")

    summary = json.loads((args.out / "run" / "summary.json").read_text())
    info = log_info(log)
    ticks = round(duration / summary["config"]["world"]["dt"])
    robots = [r["name"] for r in summary["robots"]]
    lost = {}
    for r in robots:
        for stream in ("sense", "cmd/vel"):
            got = info.counts.get(f"swarm/run/robot/{r}/{stream}", 0)
            if got != ticks:
                lost[f"{r}/{stream}"] = ticks - got
    sim_drops, agent_drops = None, {}
    for s in LogReader.open(log).samples():
        if s.key.endswith("/world/state"):
            state = decode(WorldState, s.payload)
            if state.state == "ended":
                sim_drops = state.info.get("dropped")
        elif s.key.endswith("/telemetry"):
            tel = decode(Telemetry, s.payload)
            if tel.final:
                agent_drops[s.key.split("/")[3]] = tel.dropped
    print(
        f"\nrecording: {info.samples} samples, {log.stat().st_size / 2**20:.0f} MiB, damage: "
        f"{info.issues or 'none'}"
    )
    print(f"valid messages lost (sense frames and commands of every tick): {lost or 0}")
    print(
        f"drops counted: monitor {summary['dropped_samples'] or 0}, simulator "
        f"{sim_drops or 0}, agents {agent_drops}"
    )


if __name__ == "__main__":
    main()

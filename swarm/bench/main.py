"""``swarm bench``: the speed of every layout, measured in one run, printed with ratios.

Figures, each as min / median / max over ``repeats`` runs:
- the raw Zenoh pub/sub round trip between two processes;
- the null lockstep (the processes and messages of a run, no work), per layout;
- real lockstep runs (``swarm run``) with 3, 10, 30 and 100 robots: one process per
  agent, hosted in one process, hosted as ``swarm run`` lays them out by default
  (swarm.run.default_agents_per_process; where that is one host, the figure is the one
  host's), over Zenoh, and in process;
- the engine alone (physics and sensors, no I/O) with 3, 30, 300 and 1000 robots;
- the peak resident memory of each process of each run.

Worlds with more than 3 robots are the paper's arena scaled up so that the density of
robots stays the paper's. Every part runs as a subprocess (``python -m ...``), so this
module imports neither the simulator nor the agents. The ratios, not the absolute
figures, are what to compare across machines: the machine is shared and noisy.
"""

from __future__ import annotations

import json
import math
import operator
import os
import statistics
import subprocess
import sys
import tempfile
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from swarm.cores import pin, placement, relay_env
from swarm.run import default_agents_per_process
from swarm.transport import free_port, loopback_endpoint

PAPER_ROBOTS = 3
DT = 0.1
_LAYOUT_NAMES = {"hosted": "hosted (one host)", "hosts": "hosted (default hosts)"}


@dataclass
class Figure:
    name: str
    periods: list[float] = field(default_factory=list)  # s per tick, one per repeat
    memory_mib: dict[str, float] = field(default_factory=dict)  # peak RSS per process

    @property
    def median(self) -> float:
        return statistics.median(self.periods)

    def row(self, baseline: Figure | None = None) -> str:
        lo, mid, hi = min(self.periods), self.median, max(self.periods)
        ratio = f"{mid / baseline.median:8.2f}" if baseline is not None else f"{'':8s}"
        return (
            f"{self.name:46s} {lo * 1e6:9.0f} {mid * 1e6:9.0f} {hi * 1e6:9.0f} us"
            f" {DT / mid:9.1f}x {ratio}"
        )


# ---- worlds ----------------------------------------------------------------------------


def scaled_world(robots: int) -> str:
    """The paper world, or for more robots its arena scaled to the same density (the
    built-in ``paper-xN``, :func:`swarm.config.scaled`)."""
    return "paper" if robots <= PAPER_ROBOTS else f"paper-x{robots}"


# ---- memory ----------------------------------------------------------------------------


def _descendants(pid: int) -> list[int]:
    found, todo = [], [pid]
    while todo:
        p = todo.pop()
        found.append(p)
        try:
            for task in Path(f"/proc/{p}/task").iterdir():
                todo += [int(c) for c in (task / "children").read_text().split()]
        except OSError:
            continue
    return found


def _peak_mib(pid: int) -> tuple[str, float] | None:
    try:
        status = Path(f"/proc/{pid}/status").read_text()
        args = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return None
    words = [a.decode(errors="replace") for a in args if a]
    if len(words) < 4 or words[1] != "-m":
        return None  # gone, or not one of ours
    role = words[3] if words[2] == "swarm" else words[2]
    if "--robot" in words[:-1]:
        role += " " + words[words.index("--robot") + 1]
    for line in status.splitlines():
        if line.startswith("VmHWM:"):
            return f"{role} [{pid}]", int(line.split()[1]) / 1024
    return None


class MemoryWatch:
    """Samples the peak resident memory (VmHWM) of a process tree while it runs."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.peaks: dict[str, float] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, daemon=True)
        self._thread.start()

    def _watch(self) -> None:
        while not self._stop.wait(0.2):
            for pid in _descendants(self.pid):
                found = _peak_mib(pid)
                if found is not None:
                    self.peaks[found[0]] = max(self.peaks.get(found[0], 0.0), found[1])

    def stop(self) -> dict[str, float]:
        self._stop.set()
        self._thread.join()
        return self.peaks


# ---- the measures ----------------------------------------------------------------------


def _python(*args: str) -> list[str]:
    return [sys.executable, "-m", *args]


def _run_pair(server: list[str], clients: list[list[str]], timeout: float = 600) -> dict:
    """Run a null measure: the server as the simulator, the clients as agent processes,
    on the cores and under the policy ``swarm run`` gives those in lockstep
    (swarm.cores), so that the baselines are measured as the runs they are the baselines
    of."""
    server_cores, client_cores = placement(len(clients))
    procs = []
    env = relay_env(dict(os.environ)) if server_cores is not None else None
    for command, cores in zip(clients, client_cores):
        procs.append(subprocess.Popen(command, stdout=subprocess.DEVNULL, env=env))
        pin(procs[-1].pid, cores, batch=True)
    try:
        main = subprocess.Popen(server, stdout=subprocess.PIPE, text=True, env=env)
        pin(main.pid, server_cores, batch=True)
        try:
            stdout, _ = main.communicate(timeout=timeout)
        finally:
            if main.poll() is None:
                main.kill()
                main.wait()
        if main.returncode != 0:
            raise RuntimeError(f"{' '.join(server)} exited with {main.returncode}")
        return json.loads(stdout.strip().splitlines()[-1])
    finally:
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def raw_round_trip(ticks: int) -> float:
    common = ["--endpoint", loopback_endpoint(free_port()), "--ticks", str(ticks)]
    null = "swarm.bench.null"
    return _run_pair(_python(null, "ping", *common), [_python(null, "pong", *common)])["median_s"]


def null_lockstep(robots: int, hosted: bool, ticks: int) -> float:
    ep = loopback_endpoint(free_port())
    common = ["--endpoint", ep, "--ticks", str(ticks), "--robots", str(robots)]
    if hosted:  # as swarm run's relay of the simulator and one host (swarm.run)
        common.append("--low-latency")
    null = "swarm.bench.null"
    if hosted:
        hosts = [[arg for i in range(robots) for arg in ("--robot", f"r{i}")] + ["--batch"]]
        common_sim = [*common, "--batch"]
    else:
        hosts = [["--robot", f"r{i}"] for i in range(robots)]
        common_sim = common
    agents = [_python(null, "agent", *common, *h) for h in hosts]
    return _run_pair(_python(null, "sim", *common_sim), agents)["median_s"]


def lockstep_run(
    robots: int, layout: str, duration: float, world: str
) -> tuple[float, dict[str, float]]:
    """One seeded ``swarm run``: its tick period and the peak memory of its processes."""
    per_process = {"processes": "1", "hosts": str(default_agents_per_process(robots))}.get(
        layout, str(robots)
    )
    transport = "inproc" if layout == "inproc" else "zenoh"
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        args = ["run", "--world", world, "--robots", str(robots), "--duration", str(duration)]
        args += ["--out", str(out), "--no-progress", "--no-plots", "--seed", "1"]
        args += ["--transport", transport, "--agents-per-process", per_process]
        proc = subprocess.Popen(_python("swarm", *args), stdout=subprocess.DEVNULL)
        watch = MemoryWatch(proc.pid)
        try:
            code = proc.wait(timeout=3600)
        finally:
            peaks = watch.stop()
        if code != 0:
            raise RuntimeError(f"swarm run {' '.join(args)} exited with {code}")
        summary = json.loads((out / "summary.json").read_text())
    ticks = summary["duration_s"] / summary["config"]["world"]["dt"]
    return summary["wall_s"] / ticks, peaks


def engine_alone(robots: int, world: str, ticks: int) -> float:
    args = ["simulator.bench", "--world", world, "--robots", str(robots), "--ticks", str(ticks)]
    out = subprocess.run(_python(*args), capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])["median_s"]


# ---- the benchmark ---------------------------------------------------------------------


@dataclass(frozen=True)
class BenchPlan:
    repeats: int = 3
    ticks: int = 3000  # of the raw and null measures
    run_ticks: int = 3000  # of a 3-robot run; fewer for more robots
    run_robots: tuple[int, ...] = (3, 10, 30, 100)
    process_max: int = 30  # one process per agent up to this many robots
    engine_robots: tuple[int, ...] = (3, 30, 300, 1000)


def _repeat(figure: Figure, repeats: int, measure: Callable[[], float]) -> Figure:
    for _ in range(repeats):
        figure.periods.append(measure())
    return figure


def run_bench(plan: BenchPlan, say: Callable[[str], None] = print) -> dict[str, Figure]:
    figures: dict[str, Figure] = {}

    def add(key: str, figure: Figure, baseline: str | None = None) -> None:
        figures[key] = figure
        say(figure.row(figures.get(baseline) if baseline else None))

    say(f"{'figure':46s} {'min':>9s} {'median':>9s} {'max':>9s}    {'x real':>9s} {'ratio':>8s}")
    r = plan.repeats
    add(
        "raw",
        _repeat(Figure("raw Zenoh round trip, 2 processes"), r, lambda: raw_round_trip(plan.ticks)),
    )
    for hosted in (False, True):
        key = f"null-{'hosted' if hosted else 'processes'}"
        name = f"null lockstep, 3 robots, {'hosted (batched)' if hosted else 'one process each'}"
        add(key, _repeat(Figure(name), r, lambda h=hosted: null_lockstep(3, h, plan.ticks)), "raw")
    for robots in plan.run_robots:
        world = scaled_world(robots)
        duration = max(10.0, round(plan.run_ticks * PAPER_ROBOTS / robots) * DT)
        for layout in ("processes", "hosted", "hosts", "inproc"):
            if layout == "processes" and robots > plan.process_max:
                continue
            if layout == "hosts" and default_agents_per_process(robots) in (1, robots):
                continue  # swarm run lays them out as "processes", or as "hosted"
            figure = Figure(f"run, {robots} robots, {_LAYOUT_NAMES.get(layout, layout)}")
            for _ in range(r):
                period, peaks = lockstep_run(robots, layout, duration, world)
                figure.periods.append(period)
                for role, mib in peaks.items():
                    figure.memory_mib[role.split(" [")[0]] = max(
                        figure.memory_mib.get(role.split(" [")[0], 0.0), mib
                    )
            base = f"null-{'hosted' if layout == 'hosted' else 'processes'}"
            add(f"run-{robots}-{layout}", figure, base if robots == 3 else None)
    for robots in plan.engine_robots:
        world = scaled_world(robots)
        # At least 60 ticks: with 20, the 1000-robot figure ranged over half its median.
        ticks = max(60, 3000 // robots)
        figure = _repeat(
            Figure(f"engine alone, {robots} robots"),
            r,
            lambda n=robots, w=world, t=ticks: engine_alone(n, w, t),
        )
        add(f"engine-{robots}", figure)
    return figures


def target_met(value: float, target: str) -> bool:
    """Whether ``value`` meets a target written as ``"<= 1.3"`` or ``"> 1330 (Stage)"``."""
    op, bound = target.split()[:2]
    compare = {"<=": operator.le, ">=": operator.ge, "<": operator.lt, ">": operator.gt}
    return bool(compare[op](value, float(bound)))


def print_targets(figures: dict[str, Figure], say: Callable[[str], None] = print) -> None:
    def rtf(key: str) -> float:
        return DT / figures[key].median if key in figures else float("nan")

    def ratio(a: str, b: str) -> float:
        return figures[a].median / figures[b].median if a in figures and b in figures else math.nan

    def per_robot(n: int) -> float:
        return figures[f"engine-{n}"].median / n if f"engine-{n}" in figures else math.nan

    say("")
    say("targets (issue 8; 0.1 s ticks, paper world, this machine):")
    rows = [
        (
            "3 robots, one process each / null of that layout",
            ratio("run-3-processes", "null-processes"),
            "<= 1.3",
        ),
        ("3 robots hosted over Zenoh, x real time", rtf("run-3-hosted"), ">= 400"),
        ("3 robots in process, x real time", rtf("run-3-inproc"), "> 1330 (Stage)"),
        ("30 robots hosted over Zenoh, x real time", rtf("run-30-hosted"), "> 78 (Stage)"),
        (
            "  the same as swarm run lays them out by default",
            rtf("run-30-hosts" if "run-30-hosts" in figures else "run-30-hosted"),
            "> 78 (Stage)",
        ),
        ("100 robots hosted over Zenoh, x real time", rtf("run-100-hosted"), ">= 10"),
        ("engine alone, 1000 robots, x real time", rtf("engine-1000"), ">= 20"),
        ("engine: per robot-step at 1000 / at 30", per_robot(1000) / per_robot(30), "<= 2"),
    ]
    for name, value, target in rows:
        if math.isnan(value):  # a figure this plan leaves out (--quick)
            say(f"  {name:52s} {'-':>9s}   target {target:16s} not measured")
        else:
            # Judged as printed, so that the line reads true to the digit.
            verdict = "met" if target_met(round(value, 2), target) else "not met"
            say(f"  {name:52s} {value:9.2f}   target {target:16s} {verdict}")
    say("")
    say("peak resident memory (MiB) per process, largest of the repeats:")
    for figure in figures.values():
        if figure.memory_mib:
            parts = ", ".join(
                f"{role} {mib:.0f}" for role, mib in sorted(figure.memory_mib.items())
            )
            say(f"  {figure.name:40s} {parts}")

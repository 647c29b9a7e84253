"""``swarm bench --quick`` as a user runs it: real processes over Zenoh and in process,
every figure of its plan printed with consistent statistics, ratios and targets."""

from __future__ import annotations

import contextlib
import math
import os
import re
import signal
import subprocess
import sys

from tests.procs import descendants

ROW = re.compile(
    r"^(?P<name>\S.*?)\s+(?P<min>\d+)\s+(?P<median>\d+)\s+(?P<max>\d+) us\s+"
    r"(?P<rtf>[\d.]+)x(?:\s+(?P<ratio>[\d.]+))?\s*$"
)
# The quick plan: one repeat, 3 and 30 robots, one process per agent up to 3, the engine
# up to 300 robots; the figure each ratio is against.
FIGURES = {
    "raw Zenoh round trip, 2 processes": None,
    "null lockstep, 3 robots, one process each": "raw Zenoh round trip, 2 processes",
    "null lockstep, 3 robots, hosted (batched)": "raw Zenoh round trip, 2 processes",
    "run, 3 robots, processes": "null lockstep, 3 robots, one process each",
    "run, 3 robots, hosted (one host)": "null lockstep, 3 robots, hosted (batched)",
    "run, 3 robots, inproc": "null lockstep, 3 robots, one process each",
    "run, 30 robots, hosted (one host)": None,
    "run, 30 robots, inproc": None,
    "engine alone, 3 robots": None,
    "engine alone, 30 robots": None,
    "engine alone, 300 robots": None,
}
UNMEASURED = {  # targets whose figures the quick plan leaves out
    "100 robots hosted over Zenoh, x real time",
    "engine alone, 1000 robots, x real time",
    "engine: per robot-step at 1000 / at 30",
}


def within(
    printed: float, top: tuple[float, float], bottom: tuple[float, float], step: float
) -> bool:
    """Whether ``printed``, rounded to ``step``, can be a quotient of a number in ``top``
    by one in ``bottom`` (the ranges that rounded figures stand for)."""
    return top[0] / bottom[1] - step / 2 <= printed <= top[1] / bottom[0] + step / 2


def rounded_us(us: int) -> tuple[float, float]:
    """The seconds that a figure printed as ``us`` whole microseconds stands for."""
    return (us - 0.5) * 1e-6, (us + 0.5) * 1e-6


def run_quick_bench() -> str:
    proc = subprocess.Popen(
        [sys.executable, "-m", "swarm", "bench", "--quick"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        out = proc.communicate(timeout=280)[0]
    finally:
        if proc.poll() is None:
            for pid in [*descendants(proc.pid), proc.pid]:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
            proc.communicate()
    assert proc.returncode == 0, out
    return out


def test_the_quick_bench_prints_every_figure_ratio_target_and_peak_memory():
    out = run_quick_bench()
    lines = out.splitlines()
    rows = {m["name"]: m for m in map(ROW.match, lines) if m is not None}
    assert sorted(rows) == sorted(FIGURES), out
    for name, row in rows.items():
        low, median, high = int(row["min"]), int(row["median"]), int(row["max"])
        assert 0 < low <= median <= high, row.group(0)
        # x real time: the 0.1 s tick over the median, which is printed rounded
        assert within(float(row["rtf"]), (0.1, 0.1), rounded_us(median), 0.1), row.group(0)
        baseline = FIGURES[name]
        if baseline is None:
            assert row["ratio"] is None, row.group(0)
        else:
            base = int(rows[baseline]["median"])
            ratio = float(row["ratio"])
            assert within(ratio, rounded_us(median), rounded_us(base), 0.01), row.group(0)

    targets = lines[lines.index("targets (issue 8; 0.1 s ticks, paper world, this machine):") + 1 :]
    values = {}
    for line in targets[:8]:
        m = re.match(
            r"^\s+(?P<name>\S.*?)\s+(?P<value>-|[\d.]+)\s+target (?P<op>[<>]=?) (?P<bound>[\d.]+)"
            r"(?: \(Stage\))?\s+(?P<verdict>met|not met|not measured)$",
            line,
        )
        assert m is not None, line
        value = math.nan if m["value"] == "-" else float(m["value"])
        values[m["name"]] = value
        if math.isnan(value):
            assert m["verdict"] == "not measured", line
        else:  # the verdict is the printed figure's against the printed target
            ops = {"<=": float.__le__, ">=": float.__ge__, "<": float.__lt__, ">": float.__gt__}
            met = ops[m["op"]](value, float(m["bound"]))
            assert m["verdict"] == ("met" if met else "not met"), line
    assert len(values) == 8, targets
    assert {name for name, value in values.items() if math.isnan(value)} == UNMEASURED
    hosted = int(rows["run, 3 robots, hosted (one host)"]["median"])
    hosted_rtf = values["3 robots hosted over Zenoh, x real time"]
    assert within(hosted_rtf, (0.1, 0.1), rounded_us(hosted), 0.01)

    memory = lines[lines.index("peak resident memory (MiB) per process, largest of the repeats:") :]
    by_run = {}
    for line in memory[1:]:
        name, _, parts = line.strip().partition("  ")
        by_run[name.strip()] = dict(p.strip().rsplit(" ", 1) for p in parts.split(","))
    assert sorted(by_run) == sorted(n for n in FIGURES if n.startswith("run,")), memory
    assert sorted(by_run["run, 3 robots, processes"]) == [
        "agent r0",
        "agent r1",
        "agent r2",
        "run",
        "sim",
    ]
    assert sorted(by_run["run, 3 robots, hosted (one host)"]) == ["agent r0", "run", "sim"]
    assert sorted(by_run["run, 3 robots, inproc"]) == ["run"]
    for parts in by_run.values():
        assert all(20 < float(mib) < 2000 for mib in parts.values()), parts

"""A host that answers whole sense batches in one compiled call (agents.host's batched
ticks) gives the results of agents that answer one by one: ten robots in rl mode, hosted
over Zenoh (the batch's bytes), in process in one host and in two hosts of five (the
batch laid out, swarm.carried.LaidOutBatch), and over Zenoh one process per agent (each
agent alone, its robot's own frames)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests.test_integration_run import swarm_run
from tests.test_integration_transports import _comparable

TICKS = 1500  # 150 s of 0.1 s ticks
LAYOUTS = {
    "zenoh, ten agents hosted": ("--transport", "zenoh", "--agents-per-process", "10"),
    "inproc, ten agents in one host": ("--transport", "inproc"),
    "inproc, two hosts of five": ("--transport", "inproc", "--agents-per-process", "5"),
    "zenoh, one process per agent": ("--transport", "zenoh", "--agents-per-process", "1"),
}
HOSTS = {  # how many hosts answer in one call
    "zenoh, ten agents hosted": 1,
    "inproc, ten agents in one host": 1,
    "inproc, two hosts of five": 2,
    "zenoh, one process per agent": 0,
}


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("batched")
    outs = {}
    for i, (name, args) in enumerate(LAYOUTS.items()):
        out = base / str(i)
        done = swarm_run(
            out,
            *("--world", "paper-x10", "--robots", "10", "--mode", "rl", "--seed", "5"),
            *("--duration", str(TICKS / 10), "--no-plots", *args),
        )
        assert done.returncode == 0, f"{name}: {done.stderr}"
        outs[name] = out
    return outs


def _batched_ticks(out: Path) -> list[int]:
    """What each host's end log says it answered in one call."""
    found = []
    for log in (out / "logs").glob("*.log"):
        found += [int(n) for n in re.findall(r"(\d+) ticks answered in one call", log.read_text())]
    return found


def test_batched_and_unbatched_hosts_give_the_same_results(runs):
    first, *_ = runs.values()
    reference = _comparable(first)
    assert reference["totals"]["task_points"] > 0
    for name, out in runs.items():
        assert _comparable(out) == reference, name
        assert (out / "metrics.csv").read_text() == (first / "metrics.csv").read_text(), name


def test_the_batched_hosts_answered_most_ticks_in_one_call(runs):
    for name, out in runs.items():
        counts = _batched_ticks(out)
        # Not the first tick, nor the ticks of a death: nearly all.
        assert len(counts) == HOSTS[name], (name, counts)
        assert all(0.95 * TICKS < count < TICKS for count in counts), (name, counts)

"""One seeded lockstep run, six layouts, the same results: one process per agent over
Zenoh, three agents hosted in one process over Zenoh (batched samples), two hosted and
one alone over Zenoh, and everything in one process on the in-memory bus, in one host
or several. So experiment results
computed in process are the distributed system's results."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from swarm.inproc import VERIFY_ENV
from tests.test_integration_run import numbers, swarm_run

LAYOUTS = {
    "zenoh, one agent per process": ("--transport", "zenoh"),
    "zenoh, three agents hosted": ("--transport", "zenoh", "--agents-per-process", "3"),
    "zenoh, two agents hosted and one alone": ("--transport", "zenoh", "--agents-per-process", "2"),
    "inproc, one host for all agents (the default)": ("--transport", "inproc"),
    "inproc, one host per agent": ("--transport", "inproc", "--agents-per-process", "1"),
    "inproc, two agents hosted": ("--transport", "inproc", "--agents-per-process", "2"),
}
UNCHECKED = "inproc, one host for all agents (the default)"


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    """In process, every object handed along with a payload (swarm.carried) is checked
    against the payload as well, a mismatch ending the run; but for one layout, which
    runs as users run it, with no bytes made where only carried objects are taken."""
    base = tmp_path_factory.mktemp("layouts")
    outs = {}
    with pytest.MonkeyPatch.context() as patch:
        for i, (name, args) in enumerate(LAYOUTS.items()):
            patch.setenv(VERIFY_ENV, "0" if name == UNCHECKED else "1")
            out = base / str(i)
            done = swarm_run(
                out, "--mode", "hybrid", "--duration", "300", "--seed", "3", "--no-plots", *args
            )
            assert done.returncode == 0, f"{name}: {done.stderr}"
            outs[name] = out
    return outs


def _comparable(out: Path) -> dict:
    summary = numbers(json.loads((out / "summary.json").read_text()))
    for key in ("transport", "agents_per_process"):
        summary.pop(key)
    return summary


def test_every_layout_gives_the_same_summary_metrics_and_exchanges(runs):
    first, *others = runs.values()
    reference = _comparable(first)
    # The run did something worth comparing: deaths, task points and exchanges.
    assert reference["totals"]["deaths"] > 0 and reference["totals"]["task_points"] > 0
    assert all(n > 0 for n in reference["totals"]["exchanges"].values())
    for name, out in runs.items():
        assert _comparable(out) == reference, name
        for table in ("metrics.csv", "exchanges.csv"):
            assert (out / table).read_text() == (first / table).read_text(), (name, table)


def test_the_summary_says_which_layout_ran(runs):
    seen = {
        (s["transport"], s["agents_per_process"])
        for s in (json.loads((out / "summary.json").read_text()) for out in runs.values())
    }
    assert seen == {
        ("zenoh", 1),
        ("zenoh", 3),
        ("zenoh", 2),
        ("inproc", 3),
        ("inproc", 1),
        ("inproc", 2),
    }


def test_the_simulator_takes_what_the_agents_answer_through_from_a_channel(runs):
    """swarm.inbox: the subscription of the agents' answers is the simulator's channel
    where they all answer through one kind, and none is where they mix."""
    expected = {
        "zenoh, one agent per process": "the robots' commands are the inbox's channel",
        "zenoh, three agents hosted": "the command batches are the inbox's channel",
        "zenoh, two agents hosted and one alone": "robots' frames and batches: the inbox has no",
    }
    ticks = 3000  # 300 s of 0.1 s ticks: at least one sample of each tick came that way
    for name, line in expected.items():
        logs = runs[name] / "logs"
        sim_log = (logs / "sim.log").read_text()
        assert line in sim_log, name
        assert (_channel_items(sim_log) >= ticks) == (
            name != "zenoh, two agents hosted and one alone"
        )
        hosts = [p for p in logs.glob("*.log") if p.name != "sim.log"]
        assert hosts, name
        for host in hosts:  # every host, batched or alone, takes its frames from a channel
            assert _channel_items(host.read_text()) >= ticks, (name, host.name)


def _channel_items(log: str) -> int:
    """What a part's end log says came through its inbox's channel (0 if it had none)."""
    found = re.search(r"(\d+) samples came through the inbox's channel", log)
    return int(found.group(1)) if found else 0


def test_hosted_agents_run_in_one_process_and_log_it(runs):
    logs = runs["zenoh, three agents hosted"] / "logs"
    assert sorted(p.name for p in logs.glob("*.log")) == ["agents-r0.log", "sim.log"]
    assert "3 agents for r0, r1, r2 are live" in (logs / "agents-r0.log").read_text()
    inproc_log = (runs["inproc, two agents hosted"] / "logs" / "inproc.log").read_text()
    assert "2 agents for r0, r1 are live" in inproc_log
    assert "agent for r2 is live" in inproc_log


def test_the_in_process_runs_checked_what_their_samples_carried(runs):
    checking = f"every carried object is checked against its payload ({VERIFY_ENV})"
    for name, out in runs.items():
        if name.startswith("inproc"):
            log = (out / "logs" / "inproc.log").read_text()
            assert (checking in log) == (name != UNCHECKED), name


def test_the_recorder_needs_zenoh(tmp_path):
    done = swarm_run(tmp_path / "x", "--transport", "inproc", "--record", str(tmp_path / "x.log"))
    assert done.returncode == 2
    assert "--record needs --transport zenoh" in done.stderr


def test_an_unknown_transport_is_one_clear_line(tmp_path):
    done = swarm_run(tmp_path / "x", "--transport", "carrier-pigeon")
    assert done.returncode == 2
    assert "unknown transport 'carrier-pigeon'" in done.stderr
    assert "Traceback" not in done.stderr


def test_only_a_relay_of_the_simulator_and_one_host_takes_the_low_latency_transport(runs):
    """swarm.run: with one agent process, it and the simulator ask for Zenoh's
    low-latency transport and take it (their samples fit it); with more, none asks."""
    took = "Zenoh's low-latency transport:"
    for name in ("zenoh, one agent per process", "zenoh, two agents hosted and one alone"):
        for log in (runs[name] / "logs").glob("*.log"):
            assert took not in log.read_text(), (name, log.name)
    logs = runs["zenoh, three agents hosted"] / "logs"
    for part in ("sim.log", "agents-r0.log"):
        assert took in (logs / part).read_text(), part

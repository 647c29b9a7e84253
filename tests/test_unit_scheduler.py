"""The in-process scheduler: agent hosts' ticks run in the simulator's thread."""

from __future__ import annotations

import threading

import pytest

from agents.core import AgentCore
from agents.host import AgentHost
from swarm.cli import inproc_parts
from swarm.config import load_config
from swarm.run import RunOptions, SwarmRun


@pytest.mark.parametrize("per_host", [1, 3])
def test_in_process_ticks_run_in_the_simulators_thread(tmp_path, monkeypatch, per_host):
    """Every frame of the run is answered in the simulator's thread, with no thread
    handoff, and the run still completes with every robot's agent answering."""
    threads: list[str] = []
    on_view = AgentCore.on_view
    hosted_tick = AgentHost._hosted_tick

    def recording(self, frame):
        threads.append(threading.current_thread().name)
        return on_view(self, frame)

    def recording_all(self, *args):  # a batched tick: every agent's at once
        tick, deciding = hosted_tick(self, *args)
        if tick >= 0:
            threads.extend([threading.current_thread().name] * len(self.agents))
        return tick, deciding

    monkeypatch.setattr(AgentCore, "on_view", recording)
    monkeypatch.setattr(AgentHost, "_hosted_tick", recording_all)
    cfg = load_config("paper")
    options = RunOptions(
        robots=3,
        mode="hybrid",
        duration=20.0,
        out=tmp_path / "run",
        progress=False,
        plots=False,
        transport="inproc",
        agents_per_process=per_host,
        inproc=inproc_parts(cfg, "hybrid", 1, "sched", 20.0, None),
        world_id="sched",
    )
    summary = SwarmRun(cfg, options).run()
    assert summary["completed"]
    assert len(threads) == 3 * 200  # every robot's frame of every tick, answered once
    assert set(threads) == {"sim"}

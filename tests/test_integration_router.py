"""A Zenoh router from the Python package, and every process as its client."""

from __future__ import annotations

import signal
from pathlib import Path

from tests.procs import Observer, new_endpoint

CLIENT = str(Path(__file__).resolve().parents[1] / "deploy" / "client.json5")


def test_a_hybrid_world_runs_with_every_process_a_client_of_the_router(procs):
    ep, wid = new_endpoint(), "routed"
    procs.start("router", "router", "--listen", ep)
    client = ["--zenoh-config", CLIENT, "--connect", ep, "--world-id", wid, "--robots", "2"]
    procs.start("sim", "sim", *client, "--duration", "60", "--observer", "test")
    obs = Observer(ep, wid, mode="client")
    try:
        for r in ("r0", "r1"):
            procs.start(r, "agent", "--robot", r, "--mode", "hybrid", *client)
        obs.wait_for(lambda: obs.agents == {"r0", "r1"}, "both agents, through the router")
        obs.declare_observer_token()
        obs.wait_for(obs.ended, "the end of the world")
        assert obs.world_states[-1].time == 60.0
        assert all(any(s.commanded for s in obs.status[r]) for r in ("r0", "r1"))
        for name in ("sim", "r0", "r1"):
            assert procs.wait(name) == 0, procs.log(name)
        procs.procs["router"].send_signal(signal.SIGTERM)
        assert procs.wait("router") == 0
        assert "listening on" in procs.log("router")
    finally:
        obs.close()


def test_a_bad_router_config_is_one_clear_line(procs, tmp_path):
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: 'router', listen: { endpoints: 42 } }")
    procs.start("router", "router", "--config", str(bad))
    assert procs.wait("router") == 2
    assert "swarm: error:" in procs.log("router") and "Traceback" not in procs.log("router")

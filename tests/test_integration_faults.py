"""Faults with real processes: an agent SIGKILLed mid-run, and one that hangs (SIGSTOP)."""

from __future__ import annotations

import json
import signal
import time

from swarm.messages import Telemetry, decode
from tests.procs import Observer, new_endpoint


def _file_with(path, condition, what: str, obs: Observer, timeout: float = 120.0) -> dict:
    """Wait (taking the observer's samples meanwhile) until ``path`` holds JSON that meets
    ``condition``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            state = json.loads(path.read_text())
            if condition(state):
                return state
        except (OSError, ValueError):
            pass
        obs._take(0.2)
    raise AssertionError(f"timed out waiting for {what}")


def test_a_killed_agent_is_not_waited_for_and_resumes_from_its_checkpoint(procs, tmp_path):
    ep, wid = new_endpoint(), "faults"
    common = ["--world-id", wid, "--robots", "2", "--seed", "4"]
    procs.start("sim", "sim", *common, "--listen", ep, "--observer", "test")
    obs = Observer(ep, wid)
    telemetry: list[Telemetry] = []
    obs.entities.append(
        obs.session.declare_subscriber(
            obs.keys.robot("r0").telemetry,
            lambda s: telemetry.append(decode(Telemetry, s.payload.to_bytes())),
        )
    )
    agent = ["agent", "--robot", "r0", *common, "--connect", ep]
    agent += ["--checkpoint-dir", str(tmp_path / "ckpt"), "--checkpoint-every", "20"]
    try:
        procs.start("r0", *agent)
        procs.start("r1", "agent", "--robot", "r1", *common, "--connect", ep)
        obs.wait_for(lambda: obs.agents == {"r0", "r1"}, "both agents")
        obs.declare_observer_token()
        path = tmp_path / "ckpt" / f"{wid}-r0.checkpoint.json"
        saved = _file_with(
            path, lambda s: s["time"] >= 60 and s["updates"] > 0, "a checkpoint", obs
        )
        procs.procs["r0"].kill()
        procs.wait("r0")
        killed_at = time.monotonic()
        obs.wait_for(lambda: "r0" not in obs.agents, "r0's token to go")
        # The world goes on in lockstep without r0, driven by r1 alone.
        t_gone = obs.sim_time("r1")
        obs.wait_for(lambda: obs.sim_time("r1") >= t_gone + 2.0, "the world to go on")
        assert time.monotonic() - killed_at < 30.0
        # r0's robot is stopped by its watchdog: no longer commanded.
        obs.wait_for(lambda: not obs.status["r0"][-1].commanded, "r0 not commanded")
        at_kill = len(telemetry)
        procs.start("r0-again", *agent)
        obs.wait_for(lambda: "r0" in obs.agents, "r0 back")
        obs.wait_for(lambda: len(telemetry) > at_kill, "telemetry of the restarted agent")
        after = telemetry[at_kill]
        assert after.updates >= saved["updates"]  # nothing learnt before the checkpoint lost
        assert list(after.thresholds) == saved["thresholds"]
        assert "resumed from" in procs.log("r0-again")
        obs.wait_for(lambda: obs.status["r0"][-1].commanded, "r0 commanded again")
        procs.procs["sim"].send_signal(signal.SIGTERM)
        obs.wait_for(obs.ended, "the end of the world")
        assert procs.wait("r0-again") == 0 and procs.wait("sim") == 0
        final = json.loads(path.read_text())  # saved again at exit
        assert final["updates"] >= after.updates and final["time"] >= saved["time"]
    finally:
        obs.close()

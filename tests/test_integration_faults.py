"""Faults with real processes: an agent SIGKILLed mid-run, and one that hangs (SIGSTOP)."""

from __future__ import annotations

import json
import signal
import time
from datetime import datetime
from pathlib import Path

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
        killed_at = time.time()
        procs.wait("r0")
        obs.wait_for(lambda: "r0" not in obs.agents, "r0's token to go")

        # The simulator stops waiting for r0 within a second (its log says when)...
        def gone_line() -> str | None:
            lines = procs.log("sim").splitlines()
            return next((line for line in lines if "agent for r0 is gone" in line), None)

        obs.wait_for(lambda: gone_line() is not None, "the simulator to log r0's end")
        gone = gone_line() or ""
        stamp = datetime.strptime(gone[:23], "%Y-%m-%d %H:%M:%S,%f").timestamp()
        print(f"the simulator stopped waiting {stamp - killed_at:.3f} s after the kill")
        assert stamp - killed_at < 1.0
        # ...and the world goes on in lockstep without r0, driven by r1 alone.
        t_gone = obs.sim_time("r1")
        obs.wait_for(lambda: obs.sim_time("r1") >= t_gone + 2.0, "the world to go on")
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


def test_a_killed_simulator_resumes_its_world_and_the_agents_carry_on(procs, tmp_path):
    ep, wid = new_endpoint(), "simfault"
    common = ["--world-id", wid, "--robots", "2", "--seed", "6"]
    world_file = tmp_path / "world.ckpt"
    sim = ["sim", *common, "--listen", ep, "--observer", "test", "--duration", "400"]
    sim += ["--checkpoint", str(world_file), "--checkpoint-every", "30"]
    procs.start("sim", *sim)
    obs = Observer(ep, wid)
    try:
        for r in ("r0", "r1"):
            procs.start(r, "agent", "--robot", r, *common, "--connect", ep)
        obs.wait_for(lambda: obs.agents == {"r0", "r1"}, "both agents")
        obs.declare_observer_token()
        obs.wait_for(lambda: obs.sim_time("r0") >= 100.0, "100 simulated seconds")
        procs.procs["sim"].kill()
        procs.wait("sim")
        obs.wait_for(lambda: not obs.sim_alive, "the simulator's token to go")
        header = json.loads(world_file.read_bytes().split(b"\n", 1)[0])
        assert header["tick"] >= 900 and header["tick"] % 300 == 0
        # The agents stay up and wait, and say so once the simulator has been gone a while
        # (SIM_GONE_GRACE_S); a simulator started again before that would come back first.
        assert all(procs.procs[r].poll() is None for r in ("r0", "r1"))
        obs.wait_for(
            lambda: all("waits for it to come back" in procs.log(r) for r in ("r0", "r1")),
            "the agents' word that they wait",
        )
        obs.status.clear()
        procs.start("sim-again", *sim)
        obs.wait_for(lambda: obs.sim_alive, "a simulator again")
        obs.wait_for(lambda: len(obs.status.get("r0", [])) > 0, "the resumed world")
        assert obs.status["r0"][0].time == header["tick"] / 10  # resumed, not afresh
        assert "resumed the world from" in procs.log("sim-again")
        obs.wait_for(lambda: obs.sim_time("r0") >= header["tick"] / 10 + 20, "the world to go on")
        assert all(s.commanded for r in ("r0", "r1") for s in obs.status[r][-3:])
        obs.wait_for(obs.ended, "the end of the world", timeout=180)
        assert obs.world_states[-1].time == 400.0
        for name in ("sim-again", "r0", "r1"):
            assert procs.wait(name) == 0, procs.log(name)
    finally:
        obs.close()


def test_a_bad_world_checkpoint_is_one_clear_line_and_fresh_starts_anew(procs, tmp_path):
    bad = tmp_path / "world.ckpt"
    bad.write_bytes(b'{"magic": "something else"}\nxx')
    procs.start("sim", "sim", "--checkpoint", str(bad), "--duration", "1")
    assert procs.wait("sim") == 2
    assert "not a world checkpoint" in procs.log("sim") and "Traceback" not in procs.log("sim")
    ep = new_endpoint()
    args = ["sim", "--checkpoint", str(bad), "--fresh", "--duration", "5", "--listen", ep]
    procs.start("fresh", *args, "--no-wait-for-agents")
    assert procs.wait("fresh") == 0, procs.log("fresh")
    assert json.loads(bad.read_bytes().split(b"\n", 1)[0])["tick"] == 50  # saved at the end


LEASE_CONFIG = """{
  mode: "peer",
  scouting: { multicast: { enabled: false } },
  listen: { endpoints: ["tcp/127.0.0.1:0"] },
  // A hung process is noticed when its lease runs out.
  transport: { link: { tx: { lease: 2000, keep_alive: 4 } } },
}
"""


def test_a_hung_agent_is_noticed_within_the_lease_and_rejoins_after_sigcont(procs, tmp_path):
    config = tmp_path / "lease.json5"
    config.write_text(LEASE_CONFIG)
    ep, wid = new_endpoint(), "hung"
    common = ["--world-id", wid, "--robots", "2", "--seed", "5", "--zenoh-config", str(config)]
    procs.start("sim", "sim", *common, "--listen", ep, "--observer", "test")
    obs = Observer(ep, wid)
    try:
        for r in ("r0", "r1"):
            procs.start(r, "agent", "--robot", r, *common, "--connect", ep)
        obs.wait_for(lambda: obs.agents == {"r0", "r1"}, "both agents")
        obs.declare_observer_token()
        obs.wait_for(lambda: obs.sim_time("r1") >= 10.0, "the world to run")
        hung = procs.procs["r0"]
        hung.send_signal(signal.SIGSTOP)
        stopped_at = time.monotonic()
        try:
            obs.wait_for(lambda: "r0" not in obs.agents, "the hung agent's token to go", 30)
            noticed = time.monotonic() - stopped_at
            t = obs.sim_time("r1")
            obs.wait_for(lambda: obs.sim_time("r1") >= t + 5.0, "the world to go on without it")
            obs.wait_for(lambda: not obs.status["r0"][-1].commanded, "r0 stopped by the watchdog")
        finally:
            hung.send_signal(signal.SIGCONT)
        obs.wait_for(lambda: "r0" in obs.agents, "the agent back after SIGCONT", 60)
        obs.wait_for(lambda: obs.status["r0"][-1].commanded, "r0 commanded again", 60)
        print(f"hung agent noticed after {noticed:.2f} s")
        assert noticed < 2.0 * 2 + 1.0, f"noticed after {noticed:.1f} s with a 2 s lease"
        procs.procs["sim"].send_signal(signal.SIGTERM)
        obs.wait_for(obs.ended, "the end of the world")
        for name in ("sim", "r0", "r1"):
            assert procs.wait(name) == 0, procs.log(name)
    finally:
        obs.close()


CLIENT = Path(__file__).resolve().parents[1] / "deploy" / "client.json5"


def test_a_killed_router_restarted_on_its_address_gets_everyone_back(procs):
    ep, wid = new_endpoint(), "routerfault"
    procs.start("router", "router", "--listen", ep)
    client = ["--zenoh-config", str(CLIENT), "--connect", ep, "--world-id", wid, "--robots", "2"]
    procs.start("sim", "sim", *client, "--observer", "test")
    obs = Observer(ep, wid, mode="client", config_file=CLIENT)
    try:
        for r in ("r0", "r1"):
            procs.start(r, "agent", "--robot", r, *client)
        obs.wait_for(lambda: obs.agents == {"r0", "r1"}, "both agents, through the router")
        obs.declare_observer_token()
        obs.wait_for(lambda: obs.sim_time("r0") >= 10.0, "the world to run")
        procs.procs["router"].kill()
        procs.wait("router")
        obs.wait_for(lambda: not obs.sim_alive, "everyone to see the router gone")
        before = obs.sim_time("r0")
        procs.start("router-again", "router", "--listen", ep)
        obs.wait_for(lambda: obs.sim_alive and obs.agents == {"r0", "r1"}, "everyone back", 60)
        # Only statuses sent from now on: the last one from before the kill says
        # "commanded" too, and the world must not be stopped before the new router carries
        # it (its end would then reach nobody).
        obs.status.clear()
        obs.wait_for(
            lambda: all(obs.status.get(r) and obs.status[r][-1].commanded for r in ("r0", "r1")),
            "both robots commanded again, through the new router",
            60,
        )
        t = obs.sim_time("r0")
        obs.wait_for(lambda: obs.sim_time("r0") >= max(t, before) + 10.0, "the world to go on")
        for name in ("sim", "r0", "r1"):
            assert procs.procs[name].poll() is None, procs.log(name)  # nobody gave up
        procs.procs["sim"].send_signal(signal.SIGTERM)
        obs.wait_for(obs.ended, "the end of the world")
        for name in ("sim", "r0", "r1"):
            assert procs.wait(name) == 0, procs.log(name)
    finally:
        obs.close()

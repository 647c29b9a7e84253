"""``swarm launch``: one host's processes from a manifest, restarted when they crash."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

from tests.procs import Observer, new_endpoint

CLIENT = str(Path(__file__).resolve().parents[1] / "deploy" / "client.json5")


def manifest(tmp_path: Path, ep: str) -> Path:
    path = tmp_path / "lab.toml"
    path.write_text(f"""
[deployment]
world_id = "lab"
connect = ["{ep}"]
zenoh_config = "{CLIENT}"

[[hosts]]
name = "base"
[[hosts.processes]]
kind = "router"
listen = ["{ep}"]
[[hosts.processes]]
kind = "sim"
args = ["--robots", "2", "--observer", "test"]

[[hosts]]
name = "robots"
[[hosts.processes]]
kind = "agent"
robot = "r0"
args = ["--robots", "2"]
[[hosts.processes]]
kind = "agent"
robot = "r1"
args = ["--robots", "2"]
""")
    return path


def start_launch(path: Path, host: str, logs: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "swarm", "launch", str(path), "--host", host, "--logs", str(logs)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )


def read_until(proc: subprocess.Popen[str], text: str) -> str:
    assert proc.stdout is not None
    for line in proc.stdout:
        if text in line:
            return line
    raise AssertionError(f"the launcher ended before it printed {text!r}")


def test_launch_supervises_and_restarts_a_crashed_agent(tmp_path):
    ep = new_endpoint()
    path = manifest(tmp_path, ep)
    base = start_launch(path, "base", tmp_path / "logs-base")
    robots = start_launch(path, "robots", tmp_path / "logs-robots")
    obs = None
    try:
        read_until(base, "started sim")
        line = read_until(robots, "started agent-r0")
        pid = int(line.split(" pid ")[1].split()[0])
        obs = Observer(ep, "lab", mode="client")
        obs.wait_for(lambda: obs.agents == {"r0", "r1"}, "both agents")
        obs.declare_observer_token()
        obs.wait_for(lambda: obs.sim_time("r1") >= 10.0, "the world to run")
        os.kill(pid, signal.SIGKILL)
        read_until(robots, "agent-r0 exited with -9; restarting")
        again = read_until(robots, "started agent-r0")
        assert "(start 2)" in again
        obs.wait_for(lambda: "r0" in obs.agents and obs.sim_time("r1") >= 20.0, "r0 back")
        for launcher in (robots, base):
            launcher.send_signal(signal.SIGTERM)
            assert launcher.wait(timeout=60) == 0
        assert (tmp_path / "logs-robots" / "agent-r0.log").read_text().count("is live") == 2
    finally:
        if obs is not None:
            obs.close()
        for launcher in (robots, base):
            if launcher.poll() is None:
                launcher.kill()
                launcher.wait()


def test_a_bad_manifest_is_one_clear_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[[hosts]]\nname = 'a'\n[[hosts.processes]]\nkind = 'toaster'\n")
    for host in ("a", "nowhere"):
        done = subprocess.run(
            [sys.executable, "-m", "swarm", "launch", str(bad), "--host", host],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert done.returncode == 2 and "swarm: error:" in done.stderr
        assert "Traceback" not in done.stderr


def test_the_shipped_example_manifest_parses():
    from swarm.launch import load_manifest

    lab = Path(__file__).resolve().parents[1] / "deploy" / "lab.toml"
    laptop = load_manifest(lab, "laptop")
    assert [s.kind for s in laptop] == ["router", "sim", "record"]
    for host, robot in (("pioneer1", "r0"), ("pioneer2", "r1"), ("pioneer3", "r2")):
        (agent,) = load_manifest(lab, host)
        assert agent.kind == "agent" and agent.args[agent.args.index("--robot") + 1] == robot
        assert "--zenoh-config" in agent.args and "hybrid" in agent.args


def test_stopping_the_base_host_ends_the_world_for_every_agent(tmp_path):
    """The base launcher stops its router last, so the world's end reaches every agent
    and the robots' launcher finishes by itself."""
    ep = new_endpoint()
    path = manifest(tmp_path, ep)
    base = start_launch(path, "base", tmp_path / "logs-base")
    robots = start_launch(path, "robots", tmp_path / "logs-robots")
    obs = None
    try:
        read_until(robots, "started agent-r1")
        obs = Observer(ep, "lab", mode="client")
        obs.wait_for(lambda: obs.agents == {"r0", "r1"}, "both agents")
        obs.declare_observer_token()
        obs.wait_for(lambda: obs.sim_time("r1") >= 5.0, "the world to run")
        base.send_signal(signal.SIGTERM)
        assert base.wait(timeout=60) == 0
        assert robots.wait(timeout=60) == 0
        for r in ("r0", "r1"):
            log = (tmp_path / "logs-robots" / f"agent-{r}.log").read_text()
            assert "world lab ended" in log, log
    finally:
        if obs is not None:
            obs.close()
        for launcher in (robots, base):
            if launcher.poll() is None:
                launcher.kill()
                launcher.wait()

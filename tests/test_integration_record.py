"""Recording real sessions: swarm run --record, a recorder killed mid-run, swarm info."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

from swarm.messages import RobotStatus, Telemetry, WorldState, decode
from swarm.recording.info import log_info
from swarm.recording.logfile import LogReader
from tests.procs import Observer, new_endpoint


def swarm(*args: str, timeout: float = 240) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "swarm", *args], capture_output=True, text=True, timeout=timeout
    )


def test_run_with_record_logs_every_sample(tmp_path):
    log = tmp_path / "session.zlog"
    done = swarm(
        "run",
        "--duration",
        "30",
        "--out",
        str(tmp_path / "run"),
        "--no-progress",
        "--no-plots",
        "--record",
        str(log),
        "--seed",
        "2",
    )
    assert done.returncode == 0, done.stderr
    info = log_info(log)
    assert info.issues == []
    assert info.header["seed"] == 2 and info.header["config"]["world"]["robots"] == 3
    for r in ("r0", "r1", "r2"):
        for stream in ("sense", "odom", "sonar", "fiducials", "power", "task/state", "cmd/vel"):
            assert info.counts[f"swarm/run/robot/{r}/{stream}"] == 300, stream
        assert info.counts[f"swarm/run/robot/{r}/status"] == 31
    assert info.counts["swarm/run/clock"] == 300
    states = [
        decode(WorldState, s.payload)
        for s in LogReader.open(log).samples()
        if s.key == "swarm/run/world/state"
    ]
    assert [s.state for s in states] == ["running", "ended"]
    finals = [
        decode(Telemetry, s.payload)
        for s in LogReader.open(log).samples()
        if s.key.endswith("/telemetry")
    ]
    assert sum(t.final for t in finals) == 3  # what the agents said after the end too
    assert info.sim_start == 0.0 and info.sim_end == 30.0
    shown = swarm("info", str(log))
    assert shown.returncode == 0
    assert "swarm/run/robot/r0/sense" in shown.stdout and "300 msgs" in shown.stdout


def test_a_recorder_killed_mid_run_leaves_a_readable_log(procs, tmp_path):
    ep, wid = new_endpoint(), "killrec"
    log = tmp_path / "killed.zlog"
    procs.start(
        "sim",
        "sim",
        "--world-id",
        wid,
        "--listen",
        ep,
        "--robots",
        "1",
        "--observer",
        "recorder",
        "--observer",
        "test",
        "--rtf",
        "50",
    )
    obs = Observer(ep, wid)
    try:
        procs.start("rec", "record", "--world-id", wid, "--out", str(log), "--connect", ep)
        procs.start(
            "r0", "agent", "--robot", "r0", "--world-id", wid, "--connect", ep, "--robots", "1"
        )
        obs.wait_for(lambda: obs.agents == {"r0"}, "the agent")
        obs.declare_observer_token()
        obs.wait_for(lambda: obs.sim_time("r0") >= 60.0, "60 simulated seconds")
        procs.procs["rec"].send_signal(signal.SIGKILL)
        killed_wall = time.time()
        procs.wait("rec")
        status_at_kill = obs.status["r0"][-1]
    finally:
        obs.close()
    reader = LogReader.open(log)
    samples = list(reader.samples())
    assert all(i.what == "torn last frame" for i in reader.issues)
    assert samples, "the log must hold what was flushed"
    assert samples[-1].wall >= killed_wall - 1.0  # at most the last second is missing
    statuses = [
        decode(RobotStatus, s.payload) for s in samples if s.key.endswith("/robot/r0/status")
    ]
    assert statuses and statuses[-1].time >= status_at_kill.time - 1.0 * 50
    shown = swarm("info", str(log))
    assert shown.returncode == 0, shown.stderr
    # Started without --world: the configuration comes from the recorded world state.
    assert "configuration: world/state sample" in shown.stdout
    assert log_info(log).header["config"]["world"]["robots"] == 1
    exported = swarm("export", str(log), "--out", str(tmp_path / "bag"), "--no-progress")
    assert exported.returncode == 0, exported.stderr
    assert "wrote" in exported.stdout


def test_info_on_a_bad_file_is_one_clear_line(tmp_path):
    bad = tmp_path / "bad.zlog"
    bad.write_bytes(b"hello")
    for path in (bad, tmp_path / "missing.zlog"):
        done = swarm("info", str(path))
        assert done.returncode == 2
        assert "Traceback" not in done.stderr and "swarm: error:" in done.stderr


def test_a_replayed_log_recorded_again_gives_the_same_samples_in_the_same_order(procs, tmp_path):
    first = tmp_path / "first.zlog"
    done = swarm(
        "run",
        "--duration",
        "20",
        "--out",
        str(tmp_path / "run"),
        "--no-progress",
        "--no-plots",
        "--record",
        str(first),
    )
    assert done.returncode == 0, done.stderr
    ep = new_endpoint()
    second = tmp_path / "second.zlog"
    procs.start("rec", "record", "--world-id", "again", "--out", str(second), "--listen", ep)
    replayed = swarm(
        "replay",
        str(first),
        "--rate",
        "max",
        "--world",
        "again",
        "--connect",
        ep,
        "--observer",
        "recorder",
    )
    assert replayed.returncode == 0, replayed.stderr
    assert procs.wait("rec") == 0  # it stops by itself once the replayed world ended
    original = [
        (s.key.replace("swarm/run/", "swarm/again/", 1), s.payload)
        for s in LogReader.open(first).samples()
    ]
    again = [(s.key, s.payload) for s in LogReader.open(second).samples()]
    assert len(original) > 4000
    assert again == original


def test_replay_keeps_the_recorded_timing(procs, tmp_path):
    first = tmp_path / "first.zlog"
    done = swarm(
        "run",
        "--duration",
        "30",
        "--out",
        str(tmp_path / "run"),
        "--no-progress",
        "--no-plots",
        "--record",
        str(first),
        "--rtf",
        "20",
    )  # 1.5 s of wall time
    assert done.returncode == 0, done.stderr
    ep = new_endpoint()
    second = tmp_path / "second.zlog"
    procs.start("rec", "record", "--world-id", "timed", "--out", str(second), "--listen", ep)
    started = time.monotonic()
    replayed = swarm(
        "replay",
        str(first),
        "--rate",
        "2",
        "--world",
        "timed",
        "--connect",
        ep,
        "--observer",
        "recorder",
    )
    took = time.monotonic() - started
    assert replayed.returncode == 0, replayed.stderr
    assert procs.wait("rec") == 0
    recorded = list(LogReader.open(first).samples())
    span = recorded[-1].wall - recorded[0].wall
    assert span > 1.0
    assert took >= span / 2 * 0.9  # it cannot go faster than rate 2 allows
    again = list(LogReader.open(second).samples())
    assert len(again) == len(recorded)

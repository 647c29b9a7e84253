"""Bad configuration, for every command: one clear line naming the problem, exit code 2,
never a traceback, and never a process left waiting for something that cannot come."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import pytest

from swarm.recording.logfile import LogWriter


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("bad")
    (d / "syntax.toml").write_text("[world\nwidth = 3")
    (d / "value.toml").write_text('[world]\nwidth = "wide"\n')
    (d / "unknown.toml").write_text("[world]\nwidht = 3.0\n")
    (d / "manifest.toml").write_text("[hosts.a]\nprocesses = 'none'\n")
    (d / "exists.zlog").write_text("")
    (d / "norobots.toml").write_text("[world]\nrobots = 0\n")
    LogWriter(d / "empty.zlog", {}).close()  # a log of no samples
    return d


@pytest.fixture(scope="module")
def busy_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        yield s.getsockname()[1]


CASES = {
    "TOML syntax": (["sim", "--world", "{d}/syntax.toml"], "not valid TOML"),
    "TOML value": (["run", "--world", "{d}/value.toml"], "world.width"),
    "TOML unknown key": (["sim", "--world", "{d}/unknown.toml"], "widht"),
    "unknown world": (["sim", "--world", "mars"], "no world file 'mars'"),
    "missing world file": (["agent", "--robot", "r0", "--world", "{d}/nope.toml"], "no world"),
    "unknown robot": (["agent", "--robot", "r9", "--robots", "3"], "no robot 'r9'"),
    "robot name with a slash": (["agent", "--robot", "r/0"], "no robot 'r/0'"),
    "port in use (sim)": (["sim", "--listen", "tcp/127.0.0.1:{port}"], "cannot open a Zenoh"),
    "port in use (router)": (["router", "--listen", "tcp/127.0.0.1:{port}"], "cannot open"),
    "endpoint without protocol": (["sim", "--listen", "nonsense"], "not of the form"),
    "endpoint with a bad port": (["agent", "--robot", "r0", "--connect", "tcp/a:x"], "1..65535"),
    "endpoint with a bad address": (
        ["record", "--out", "{d}/x.zlog", "--connect", "tcp/999.1.1.1:7447"],
        "not an IPv4",
    ),
    "unknown protocol": (["sim", "--connect", "carrier/127.0.0.1:1"], "unknown protocol"),
    "missing Zenoh config": (["sim", "--zenoh-config", "{d}/nope.json5"], "no Zenoh config"),
    "log exists": (["record", "--out", "{d}/exists.zlog"], "never overwrites"),
    "missing log (export)": (["export", "{d}/nope.zlog", "--out", "{d}/b"], "no log file"),
    "missing log (info)": (["info", "{d}/nope.zlog"], "no log file"),
    "missing log (replay)": (["replay", "{d}/nope.zlog"], "no log file"),
    "missing manifest": (["launch", "{d}/nope.toml", "--host", "a"], "no manifest"),
    "bad manifest": (["launch", "{d}/manifest.toml", "--host", "a"], "manifest"),
    "bad clock": (["sim", "--rtf", "-3"], "--rtf"),
    "bad mode": (["run", "--mode", "smart"], "unknown mode 'smart'"),
    "bad world id": (["sim", "--world-id", "a/b"], "cannot be part of a key"),
    "bad trial count": (["experiment", "paper", "--trials", "0"], "--trials"),
    "bad checkpoint period": (["agent", "--robot", "r0", "--checkpoint-every", "nan"], "positive"),
    "no robot to run": (["run", "--robots", "0"], "at least one robot"),
    "no robot to experiment with": (
        ["experiment", "quick", "--world", "{d}/norobots.toml", "--out", "{d}/e"],
        "at least one robot",
    ),
    # A folder that cannot be made (under a file): said before anything starts.
    "unwritable results (run)": (["run", "--out", "{d}/exists.zlog/out"], "the run's results"),
    "unwritable recording (run)": (
        ["run", "--record", "{d}/exists.zlog/x.zlog", "--out", "{d}/run"],
        "cannot write the recording",
    ),
    "unwritable results (experiment)": (
        ["experiment", "quick", "--out", "{d}/exists.zlog/e"],
        "cannot write the experiment",
    ),
    "unwritable log (record)": (["record", "--out", "{d}/exists.zlog/x.zlog"], "cannot write"),
    "unwritable bag (export)": (
        ["export", "{d}/empty.zlog", "--out", "{d}/exists.zlog/b"],
        "cannot write the bag",
    ),
    "unwritable credentials (certs)": (["certs", "{d}/exists.zlog/c"], "the credentials"),
    "bad replay rate": (["replay", "{d}/empty.zlog", "--rate", "0"], "--rate must be"),
    "unknown bag format": (
        ["export", "{d}/empty.zlog", "--out", "{d}/b", "--format", "rosbag3"],
        "unknown format",
    ),
    "bad log (export)": (["export", "{d}/exists.zlog", "--out", "{d}/b"], "bad magic"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_configuration_is_one_clear_line_and_exit_code_2(case, files, busy_port):
    args, expected = CASES[case]
    argv = [a.format(d=files, port=busy_port) for a in args]
    done = subprocess.run(
        [sys.executable, "-m", "swarm", *argv], capture_output=True, text=True, timeout=60
    )
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2, (done.stdout, done.stderr)
    assert "Traceback" not in done.stderr and "Traceback" not in done.stdout
    assert len(lines) == 1 and lines[0].startswith("swarm: error:"), done.stderr
    assert done.stdout == "", "nothing but the error, not even an empty line"
    assert expected in lines[0]


def test_a_bad_option_leaves_no_results_folder_behind(tmp_path):
    out = tmp_path / "out"
    done = subprocess.run(
        [sys.executable, "-m", "swarm", "run", "--rtf", "bogus", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2 and "--rtf" in done.stderr
    assert not out.exists()

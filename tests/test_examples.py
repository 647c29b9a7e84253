"""The examples run against a real simulator, so that they do not rot."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from tests.procs import new_endpoint

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_wander_drives_a_robot_through_a_whole_world(procs):
    ep = new_endpoint()
    procs.start(
        "sim", "sim", "--robots", "1", "--duration", "30", "--listen", ep, "--world-id", "wander"
    )
    done = subprocess.run(
        [
            sys.executable,
            str(EXAMPLES / "wander.py"),
            "--robot",
            "r0",
            "--connect",
            ep,
            "--world-id",
            "wander",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert "answered 300 sense frames" in done.stdout
    assert procs.wait("sim") == 0

"""swarm.deadline: a process asked by a signal to stop, and stuck, still exits."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

from tests.procs import exited_within

STUCK = """
import threading
from swarm.transport import StopOnSignal
from swarm.inbox import Inbox

class Part(StopOnSignal):
    def __init__(self):
        self.inbox = Inbox()

part = Part()
part.install_signal_handlers()
print("ready", flush=True)
while part.inbox.get(timeout=None).tag != "stop":
    pass
print("stopping", flush=True)
threading.Event().wait()  # a close that never returns
"""


def _run(code: str, deadline: str) -> subprocess.Popen[str]:
    env = {**os.environ, "SWARM_STOP_DEADLINE_S": deadline}
    proc = subprocess.Popen(
        [sys.executable, "-c", code],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    assert proc.stdout is not None and proc.stdout.readline() == "ready\n"
    return proc


def _terminated(proc: subprocess.Popen[str]) -> tuple[str, str]:
    """SIGTERM, then the output of a process that must exit within a minute."""
    try:
        proc.send_signal(signal.SIGTERM)
        assert exited_within(proc, 60)
        return proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_a_part_stuck_after_sigterm_exits_with_its_stacks_in_the_log():
    out, err = _terminated(proc := _run(STUCK, "0.5"))
    assert out == "stopping\n"
    assert proc.returncode == 1
    assert "stuck; exiting" in err and "most recent call first" in err  # the stacks


def test_a_part_stuck_holding_the_interpreter_lock_still_exits():
    """A native call that holds the lock (here a regular expression that backtracks for
    ever) starves the deadline's thread: the native watchdog exits in its place."""
    code = STUCK.replace(
        "threading.Event().wait()", "import re; re.match(r'(a+)+$', 'a' * 64 + 'b')"
    )
    out, err = _terminated(proc := _run(code, "2"))  # time to reach the regex, under load
    assert out == "stopping\n"
    assert proc.returncode == 1
    assert "stuck; exiting" not in err  # the deadline's thread never ran
    assert "Timeout" in err and "most recent call first" in err  # the watchdog's stacks


def test_a_part_that_stops_in_time_exits_as_usual():
    code = STUCK.replace("threading.Event().wait()", "raise SystemExit(0)")
    proc = _run(code, "30")
    try:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert (out, proc.returncode) == ("stopping\n", 0)
    assert "stuck" not in err

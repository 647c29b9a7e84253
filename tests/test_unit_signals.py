"""swarm.signals: a stop signal is handled whichever thread of the process takes it."""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys

import pytest

from tests.procs import exited_within, gone
from tests.test_unit_deadline import STUCK

# The deadline test's part, with a real Zenoh session (its native threads): its main
# thread waits for the next item of its inbox without a timeout, as an agent waits for
# its next frame.
WAITING = (
    STUCK.replace(
        "class Part",
        """from swarm.transport import Endpoints, free_port, loopback_endpoint, open_session
session = open_session(Endpoints(listen=(loopback_endpoint(free_port()),)))

class Part""",
    )
    .replace(
        "threading.Event().wait()  # a close that never returns",
        "import os; os._exit(0)  # a Zenoh session's own close is not what this is about",
    )
    .replace(
        'print("ready", flush=True)',
        'print("ready", flush=True)\n'
        "print(*[t.native_id for t in threading.enumerate()], flush=True)",
    )
)

# Counts the handler's calls, one line each, and exits at the third.
COUNTING = """
import os, threading
from swarm.signals import on_stop_signal

calls = []
done = threading.Event()

def handler():
    calls.append(threading.current_thread().name)
    print("call", len(calls), calls[-1], flush=True)
    if len(calls) == 3:
        done.set()

on_stop_signal(handler)
print("ready", flush=True)
done.wait()
"""


def _start(code: str) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None and proc.stdout.readline() == "ready\n"
    return proc


def _finish(proc: subprocess.Popen[str]) -> tuple[str, str]:
    try:
        assert exited_within(proc, 60), "the process did not stop"
        return proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def _threads(pid: int) -> list[int]:
    return sorted(int(tid) for tid in os.listdir(f"/proc/{pid}/task"))


def _signal_thread(pid: int, tid: int, signum: int) -> None:
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.tgkill(pid, tid, signum) != 0:
        raise OSError(ctypes.get_errno(), f"tgkill {pid} {tid}")


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_taken_by_a_zenoh_thread_stops_a_main_thread_that_waits(signum):
    """The kernel may hand a process's signal to any thread; Python's own handling then
    waits for the main thread's wait to end, which here is never."""
    proc = _start(WAITING)
    assert proc.stdout is not None
    python_threads = {int(tid) for tid in proc.stdout.readline().split()}
    zenoh_threads = [tid for tid in _threads(proc.pid) if tid not in python_threads]
    assert zenoh_threads, "a Zenoh session has native threads"
    _signal_thread(proc.pid, zenoh_threads[0], signum)
    out, err = _finish(proc)
    assert (out, proc.returncode) == ("stopping\n", 0), err


def test_each_signal_calls_the_handler_once_from_the_watching_thread():
    proc = _start(COUNTING)
    assert proc.stdout is not None
    lines = []
    for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGINT):
        proc.send_signal(signum)
        lines.append(proc.stdout.readline())
    out, err = _finish(proc)
    assert lines == [f"call {n} swarm-signals\n" for n in (1, 2, 3)], err
    assert (out, proc.returncode) == ("", 0), err


def test_a_forked_child_handles_its_own_signals_in_its_main_thread():
    """The child shares its parent's wakeup pipe but not its watching thread: its signals
    must neither reach the parent's handler nor be lost."""
    code = COUNTING.replace(
        'print("ready", flush=True)\ndone.wait()',
        """child = os.fork()
if child == 0:
    print("ready", os.getpid(), flush=True)
    done.wait()
    os._exit(0)
_, status = os.waitpid(child, 0)
print("child exited", os.waitstatus_to_exitcode(status), "parent calls", len(calls))""",
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None
    ready, child = proc.stdout.readline().split()
    lines = []
    try:
        assert ready == "ready"
        for _ in range(3):
            os.kill(int(child), signal.SIGTERM)
            lines.append(proc.stdout.readline())
        parent_out = _finish(proc)
    except BaseException:
        if not gone(int(child)):
            os.kill(int(child), signal.SIGKILL)  # a failure leaves no fork behind
        raise
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    out, err = parent_out
    assert lines == [f"call {n} MainThread\n" for n in (1, 2, 3)], err
    assert (out, proc.returncode) == ("child exited 0 parent calls 0\n", 0), err

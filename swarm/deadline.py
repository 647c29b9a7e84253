"""The last resort of a process asked by a signal to stop: if it is still there
``SWARM_STOP_DEADLINE_S`` seconds later (30 by default), it is stuck (a Zenoh session
that does not close, for one), so its threads' stacks go to its log and it exits with
status 1. Without it, a child of a ``swarm run`` killed with SIGKILL, whose SIGTERM
(from the dying parent) found it stuck, would be left behind; ``swarm run`` itself
kills a child that has not stopped 15 s after its SIGTERM.

The deadline is a Python thread, which needs the interpreter's lock: a process stuck in
a native call that holds the lock, or in the interpreter's finalization (which stops
such threads), would never see it. So :data:`BACKSTOP_S` later, faulthandler's own
native watchdog, which needs no lock, dumps the stacks and exits with status 1 in its
place. Both are armed from the handler's own thread (swarm.signals), before the part
is woken to stop; that thread too needs the lock, so a signal that comes while a native
call holds it arms them only once the call lets go.
"""

from __future__ import annotations

import faulthandler
import logging
import os
import sys
import threading

log = logging.getLogger("swarm")

STOP_DEADLINE_S = 30.0
BACKSTOP_S = 5.0  # after the deadline, the native watchdog
_armed = threading.Lock()


def stop_deadline_s() -> float:
    try:
        seconds = float(os.environ.get("SWARM_STOP_DEADLINE_S", STOP_DEADLINE_S))
    except ValueError:
        return STOP_DEADLINE_S
    return seconds if seconds > 0 else STOP_DEADLINE_S


def exit_if_stuck() -> None:
    """Start the deadline (once per process; later calls do nothing)."""
    if not _armed.acquire(blocking=False):
        return
    seconds = stop_deadline_s()

    def give_up() -> None:
        log.error("still running %.0f s after the request to stop: stuck; exiting", seconds)
        faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
        sys.stderr.flush()
        os._exit(1)

    # The native watchdog first: starting the thread waits for it to run, which a main
    # thread that took the interpreter's lock meanwhile and never lets go of it forbids.
    faulthandler.dump_traceback_later(seconds + BACKSTOP_S, exit=True, file=sys.stderr)
    timer = threading.Timer(seconds, give_up)
    timer.daemon = True  # a process that stops in time exits as if it were not there
    timer.start()

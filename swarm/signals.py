"""Stop signals that reach a process whichever of its threads the kernel hands them to.

Python runs a signal's handler in the main thread, between two bytecodes. The kernel
hands a signal sent to a process to any of its threads that does not block it, and a
process with a Zenoh session has several native threads. When one of them takes it,
Python only notes that the signal came: a main thread blocked without a timeout (an
inbox waiting for its next sample) does not wake, and the handler runs when the wait
ends, or never. That is how an agent of a SIGKILLed ``swarm run`` can outlive it for
good, the death signal its parent left it (``PR_SET_PDEATHSIG``) noted and never
handled: a test caught such an agent twice, and a signal sent to a Zenoh thread does it
every time (tests/test_unit_signals.py).

So the handler runs in a thread of its own instead, which waits for the byte that
Python's native handler writes for each signal (``signal.set_wakeup_fd``), whichever
thread took it: once per signal, at once, whatever the main thread is doing. It must be
thread-safe (setting a flag, waking an inbox or an event).
"""

from __future__ import annotations

import logging
import os
import signal
import threading
from collections.abc import Callable
from types import FrameType

log = logging.getLogger("swarm")

STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT)


class _Watcher:
    """The pipe that Python's native handler writes to, and the thread that reads it."""

    def __init__(self, handler: Callable[[], None]) -> None:
        self.handler = handler
        self.pid = os.getpid()
        read, write = os.pipe()
        self.fds = (read, write)
        os.set_blocking(write, False)  # the native handler must never wait
        earlier = signal.set_wakeup_fd(write, warn_on_full_buffer=False)
        if earlier != -1:
            log.warning("signal wakeup fd %d was another part's; it wakes no more", earlier)
        watch = threading.Thread(target=self._watch, args=(read,), name="swarm-signals")
        watch.daemon = True  # it never holds a process back from exiting
        watch.start()

    def _watch(self, read: int) -> None:
        codes = {int(s) for s in STOP_SIGNALS}
        while True:
            data = os.read(read, 64)
            for code in data:
                if code in codes:
                    try:
                        self.handler()
                    except Exception:  # a handler's bug must not end the watch
                        log.exception("the handler of signal %d failed", code)


_watcher: _Watcher | None = None


def _noted(_signum: int, _frame: FrameType | None) -> None:
    """The Python-level handler: the watcher has handled the signal already."""


def on_stop_signal(handler: Callable[[], None]) -> None:
    """Call ``handler`` once for each SIGTERM or SIGINT, from the watching thread; a later
    call replaces the handler. Call it from the main thread."""
    global _watcher
    if _watcher is None or _watcher.pid != os.getpid():
        _watcher = _Watcher(handler)
    _watcher.handler = handler
    for sig in STOP_SIGNALS:
        signal.signal(sig, _noted)


def _after_fork_in_child() -> None:
    """A forked child has no watching thread, and its wakeup pipe is its parent's: its
    signals go back to the main thread's handler, as Python does it."""
    global _watcher
    watcher, _watcher = _watcher, None
    if watcher is None:
        return
    handler = watcher.handler
    signal.set_wakeup_fd(-1)  # the forking thread is the child's main thread
    for fd in watcher.fds:
        os.close(fd)
    for sig in STOP_SIGNALS:
        signal.signal(sig, lambda *_: handler())


os.register_at_fork(after_in_child=_after_fork_in_child)

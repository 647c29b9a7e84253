"""Which cores the processes of a one-machine run stay on.

A lockstep tick is a relay: the simulator works while the agents wait, then the agents
while the simulator waits. Left to the scheduler, the processes of a relay hop between
cores and each one finds caches filled by the others (and by Zenoh's threads) at every
turn. Kept on cores of their own, each finds its own. Measured on a 2-core machine
(docs/performance.md): a 3-robot run with one process per agent ticks about 30 % faster,
one with the agents hosted in one process about 20 %; the null lockstep gains as much.

The simulator gets the first core; the agent processes the others in turn, then the
simulator's again (with more agent processes than the other cores, one shares it). With
a single core nothing is pinned.

A single agent process (all the agents hosted in one) shares the simulator's core: the
two only ever work in turn, so a second core adds nothing to them but the cost of
waking a process on another core at every turn, which on this project's virtual machine
is most of a round trip. The null lockstep of that layout ticks in 65-82 us on one core
against 155-179 us on two, and a 3-robot hosted run in 353 against 402 us a tick
(docs/performance.md). The other cores are left to the monitor, a router and Zenoh.

In lockstep the pinned processes also run under Linux's ``SCHED_BATCH`` policy (their
threads inherit it). A woken task of that policy does not preempt the running one: it
waits until that one blocks (or its time slice ends). A relay on one core then runs
strictly in turn: the simulator ends its tick's work and waits, then the host does its
turn and waits, instead of being interrupted at each of its puts by the threads its
samples woke, each of which would then find the caches filled by the others. And they
run Zenoh's receiving, accepting and linking tasks on one thread (``RELAY_ZENOH_RUNTIME``,
unless ``ZENOH_RUNTIME`` is set already): with the default runtime, two receiving
threads and an accepting or linking one woke at every tick. Measured
(docs/performance.md): the policy makes a hosted 3-robot run tick about a fifth faster,
one with one process per agent about a tenth; the runtime takes a hosted 3-robot tick
another 7 % lower. Nothing else changes: each process keeps its share of the core, and
the results are the same. (One receiving thread is what the router must not have, see
``swarm router``: a link whose close blocks holds the others; on loopback, where a dead
process's links close at once, the fault tests pass with it.)

``swarm run --no-pin-cores`` leaves it all to the scheduler, as experiments do when
they run several worlds at once.
"""

from __future__ import annotations

import logging
import os

log = logging.getLogger("swarm.cores")

RELAY_ZENOH_RUNTIME = "(rx: (worker_threads: 1), acc: (handover: rx), net: (handover: rx))"


def relay_env(env: dict[str, str]) -> dict[str, str]:
    """``env`` for a process of a lockstep relay on pinned cores (see above)."""
    return {"ZENOH_RUNTIME": RELAY_ZENOH_RUNTIME, **env}


def allowed_cores() -> list[int]:
    """The cores this process may run on, in order."""
    try:
        return sorted(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not Linux
        return []


def placement(hosts: int, cores: list[int] | None = None) -> tuple[set[int] | None, list]:
    """The simulator's core and each of ``hosts`` agent processes' (None: anywhere)."""
    cores = allowed_cores() if cores is None else cores
    if len(cores) < 2:
        return None, [None] * hosts
    if hosts == 1:  # a relay of two: one core
        return {cores[0]}, [{cores[0]}]
    turn = cores[1:] + cores[:1]
    return {cores[0]}, [{turn[k % len(turn)]} for k in range(hosts)]


def pin(pid: int, cores: set[int] | None, batch: bool = False) -> None:
    """Keep process ``pid`` (and the threads it starts from now on) on ``cores``, and with
    ``batch`` under the ``SCHED_BATCH`` policy (see above); a failure (a core taken away
    meanwhile, a system without affinity or that policy) is only logged."""
    if cores is None:
        return
    try:
        os.sched_setaffinity(pid, cores)
    except (AttributeError, OSError) as exc:
        log.warning("could not pin process %d to cores %s: %s", pid, sorted(cores), exc)
    if batch:
        try:
            os.sched_setscheduler(pid, os.SCHED_BATCH, os.sched_param(0))
        except (AttributeError, OSError) as exc:
            log.warning("could not run process %d under SCHED_BATCH: %s", pid, exc)

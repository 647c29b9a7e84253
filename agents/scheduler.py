"""Running the agent hosts of an in-process world in the simulator's thread.

In process (``swarm run --transport inproc``) every part could have a thread of its own,
as each has a process over Zenoh. But a lockstep tick is a relay (the simulator sends
the frames and waits; the hosts answer and wait), and handing the relay from thread to
thread cost more than the simulation itself (measured: 640 us a tick with two threads,
360 us with one). So the simulator's inbox calls :meth:`HostScheduler.pump` before it
waits, and the pump runs the hosts' tick there, with no thread switch.

The pump runs a tick as the hosts run it on their own: every host takes its frames and
shares its agents' state first, then every host asks its peers and answers. So the
exchange finds every peer's state of the tick, as it does across processes, and a
seeded run gives the same results as over Zenoh (tests/test_integration_transports.py).

Each host keeps its own thread for what is not a tick: joining the world, and its last
checkpoint and telemetry at the end.
"""

from __future__ import annotations

import threading
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from agents.host import AgentHost


class HostScheduler:
    """The hosts that the simulator's thread drives; one per in-process world."""

    def __init__(self) -> None:
        self.lock = threading.Lock()  # held by whoever runs a tick, or changes the hosts
        self._hosts: tuple[AgentHost, ...] = ()

    def attach(self, host: AgentHost) -> None:
        """Drive this host from now on (call with :attr:`lock` held)."""
        self._hosts = (*self._hosts, host)

    def detach(self, host: AgentHost) -> None:
        with self.lock:
            self._hosts = tuple(h for h in self._hosts if h is not host)

    def take(self, host: AgentHost) -> None:
        """Let a host take what is queued (the world's end), unless a tick is running."""
        if self.lock.acquire(blocking=False):
            try:
                host.take_queued()
            finally:
                self.lock.release()

    def pump(self) -> None:
        """Run every attached host's tick as far as what is queued allows. Only the
        simulator's thread pumps, before it waits: so a tick's frames are all out, and no
        host asks a peer that has not had its frame yet."""
        with self.lock:
            hosts = self._hosts
            for host in hosts:
                host.take_queued(answer=True)
            shared = []
            for host in hosts:
                agents = host.due()
                if agents:
                    shared.append((host, host.share_tick(agents)))
            for host, answers in shared:
                host.finish_tick(answers)

"""The inbox every part blocks on: quiet items wait for the owner's next look, in order."""

from __future__ import annotations

import threading

from swarm.inproc import InprocNetwork
from swarm.transport import Inbound, Inbox


def _item(tag: str, n: int) -> Inbound:
    return Inbound(tag, f"k/{n}", bytes([n]), True)


def test_quiet_items_come_first_and_in_order():
    inbox = Inbox(quiet=("status",))
    inbox.put(_item("world", 0))
    for n in range(1, 4):
        inbox.put(_item("status", n))
    got = [inbox.get(timeout=0) for _ in range(4)]
    assert [i.payload[0] for i in got if i] == [1, 2, 3, 0]
    assert inbox.get(timeout=0) is None


def test_quiet_items_never_wake_the_owner():
    """A quiet item goes beside the queue the owner blocks on, so a blocked get is not
    woken for it (no item enters that queue); the next get, or drain, returns it."""
    inbox = Inbox(quiet=("telemetry",))
    inbox.put(_item("telemetry", 1))
    inbox.callback("telemetry")  # the Zenoh callback of a quiet tag is quiet too
    assert inbox._queue.empty()
    assert [i.payload[0] for i in inbox.drain()] == [1]


def test_a_loud_item_wakes_a_blocked_owner_who_then_takes_the_quiet_ones():
    inbox = Inbox(quiet=("status",))
    taken: list[Inbound | None] = []
    owner = threading.Thread(target=lambda: taken.append(inbox.get(timeout=60)))
    owner.start()
    inbox.put(_item("status", 1))
    inbox.put(_item("world", 2))  # wakes it; the quiet item came before
    owner.join(timeout=60)
    assert not owner.is_alive()
    rest = [inbox.get(timeout=0), inbox.get(timeout=0)]
    assert sorted(i.payload[0] for i in taken + rest if i) == [1, 2]


def test_quiet_tags_through_the_in_memory_bus():
    net = InprocNetwork()
    bus = net.open()
    inbox = Inbox(quiet=("status",))
    bus.subscribe("w/status", inbox, "status")
    bus.subscribe("w/state", inbox, "world")
    bus.publisher("w/status").put(b"s")
    assert inbox._queue.empty()
    bus.publisher("w/state").put(b"e")
    assert [(i.tag, i.payload) for i in inbox.drain()] == [("status", b"s"), ("world", b"e")]

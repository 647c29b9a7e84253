"""The inbox every part blocks on: quiet items wait for the owner's next look, in order;
one subscription may be a channel that the owner's thread takes from Zenoh itself."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import pytest
import zenoh

from swarm.bus import ZenohBus, wake_key
from swarm.inbox import Inbound, Inbox
from swarm.inproc import InprocNetwork
from swarm.transport import Endpoints, free_port, loopback_endpoint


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


# ---- a channel: one subscription the owner's thread takes from Zenoh itself -------------


@pytest.fixture
def buses() -> Iterator[tuple[ZenohBus, ZenohBus]]:
    """A listening bus and a talking one, linked over loopback."""
    endpoint = loopback_endpoint(free_port())
    listener = ZenohBus.open(Endpoints(listen=(endpoint,)), "owner")
    talker = ZenohBus.open(Endpoints(connect=(endpoint,)), "talker")
    try:
        yield listener, talker
    finally:
        talker.close()
        listener.close()


def publisher_to(bus: ZenohBus, key: str) -> zenoh.Publisher:
    """A publisher of ``key``, once a subscription of it has reached ``bus``."""
    publisher = bus.session.declare_publisher(key)
    matched = threading.Event()
    listener = publisher.declare_matching_listener(lambda s: s.matching and matched.set())
    if publisher.matching_status.matching:
        matched.set()
    assert matched.wait(30), f"nobody subscribes to {key}"
    listener.undeclare()
    return publisher


def blocked_owner(inbox: Inbox, **get: float | None) -> tuple[threading.Thread, list]:
    """A thread that blocks on ``inbox.get(**get)``, once it blocks on the channel."""
    taken: list[Inbound | None] = []
    owner = threading.Thread(target=lambda: taken.append(inbox.get(**get)), daemon=True)
    owner.start()
    give_up = time.monotonic() + 30
    while inbox._blocked_until is None and owner.is_alive() and time.monotonic() < give_up:
        time.sleep(0.001)  # waits for the owner's state, which the checks below rely on
    assert inbox._blocked_until is not None, "the owner never blocked on the channel"
    return owner, taken


def test_a_channel_delivers_its_samples_in_order_beside_the_callbacks_items(buses):
    listener, talker = buses
    inbox = Inbox()
    listener.subscribe("t/hot/*", inbox, "hot", channel=True)
    listener.subscribe("t/cold", inbox, "cold")
    assert inbox.has_channel
    hot, cold = publisher_to(talker, "t/hot/a"), publisher_to(talker, "t/cold")
    for n in range(5):
        hot.put(bytes([n]))
    cold.put(b"c")
    got = [inbox.get(timeout=30) for _ in range(6)]
    assert all(item is not None for item in got)
    hot_items = [i for i in got if i.tag == "hot"]
    assert [i.payload for i in hot_items] == [bytes([n]) for n in range(5)]
    assert {(i.key, i.alive) for i in hot_items} == {("t/hot/a", True)}
    assert [(i.tag, i.payload) for i in got if i.tag == "cold"] == [("cold", b"c")]
    assert inbox.get(timeout=0) is None
    assert inbox.channel_items == 5


def test_an_owner_blocked_on_the_channel_wakes_for_another_subscriptions_item(buses):
    listener, talker = buses
    inbox = Inbox()
    listener.subscribe("t/hot", inbox, "hot", channel=True)
    listener.subscribe("t/cold", inbox, "cold")
    cold = publisher_to(talker, "t/cold")
    owner, taken = blocked_owner(inbox)
    cold.put(b"c")
    owner.join(30)
    assert [(i.tag, i.payload) for i in taken] == [("cold", b"c")]


def test_an_owner_blocked_on_the_channel_wakes_for_a_stop(buses):
    listener, _ = buses
    inbox = Inbox()
    listener.subscribe("t/hot", inbox, "hot", channel=True)
    owner, taken = blocked_owner(inbox)
    inbox.wake("stop")  # what a stop signal does, from another thread
    owner.join(30)
    assert [i.tag for i in taken] == ["stop"]


def test_a_blocked_get_ends_when_its_timeout_is_up(buses):
    listener, _ = buses
    inbox = Inbox(quiet=("status",))
    listener.subscribe("t/hot", inbox, "hot", channel=True)
    assert inbox.get(timeout=0) is None
    started = time.monotonic()
    owner, taken = blocked_owner(inbox, timeout=0.2)
    inbox.put(_item("status", 7))  # a quiet item does not wake it, but comes with the end
    owner.join(30)
    assert time.monotonic() - started >= 0.2
    assert [i.payload for i in taken if i] == [bytes([7])]


def test_a_delete_on_the_channels_key_is_an_item_and_only_a_wake_wakes(buses):
    """As through a callback, a DELETE is an item with ``alive`` False; only the inbox's
    own wakes (a DELETE with its attachment) are not items, in this subscription or in
    another of the session that its key matches."""
    listener, talker = buses
    inbox = Inbox()
    listener.subscribe("t/hot", inbox, "hot", channel=True)
    listener.subscribe("t/**", inbox, "all")  # the wake key is one of its keys
    hot = publisher_to(talker, "t/hot")
    owner, taken = blocked_owner(inbox)
    inbox.wake("stop")
    owner.join(30)
    assert [i.tag for i in taken] == ["stop"]
    hot.delete()
    got = sorted((i.tag, i.key, i.alive) for i in (inbox.get(timeout=30) for _ in range(2)))
    assert got == [("all", "t/hot", False), ("hot", "t/hot", False)]
    assert inbox.get(timeout=0) is None  # the wake went to neither as an item


def test_the_timer_thread_ends_with_its_channel_or_its_session():
    endpoint = loopback_endpoint(free_port())
    for ending in ("undeclare", "close"):
        bus = ZenohBus.open(Endpoints(listen=(endpoint,)), "owner")
        inbox = Inbox()
        channel = bus.subscribe("t/hot", inbox, "hot", channel=True)
        assert inbox.get(timeout=0.05) is None  # the timer ended this wait
        assert inbox._timer.is_alive()
        if ending == "undeclare":
            channel.undeclare()
        bus.close()
        inbox._timer.join(30)
        assert not inbox._timer.is_alive(), ending


def test_undeclaring_the_channel_keeps_what_it_held(buses):
    listener, talker = buses
    inbox = Inbox()
    channel = listener.subscribe("t/hot", inbox, "hot", channel=True)
    listener.subscribe("t/cold", inbox, "cold")
    hot, cold = publisher_to(talker, "t/hot"), publisher_to(talker, "t/cold")
    for n in range(3):
        hot.put(bytes([n]))
    cold.put(b"c")  # sent after them on the same link: it comes after they are in the FIFO
    marker = inbox._queue.get(timeout=30)
    assert marker.payload == b"c"
    channel.undeclare()
    assert not inbox.has_channel
    assert [i.payload for i in inbox.drain()] == [b"\x00", b"\x01", b"\x02"]
    assert inbox.channel_items == 3  # counted when they moved into the queue
    inbox.put(_item("world", 9))
    assert inbox.get(timeout=5).payload == bytes([9])  # the queue alone, from now on


def test_an_owner_whose_channel_closes_under_it_waits_on_its_queue(buses, caplog):
    listener, _ = buses
    inbox = Inbox()
    channel = listener.subscribe("t/hot", inbox, "hot", channel=True)
    owner, taken = blocked_owner(inbox)
    channel._sub.undeclare()  # not through the inbox: its blocked recv fails
    inbox.put(_item("world", 4))
    owner.join(30)
    assert [i.payload for i in taken] == [bytes([4])]
    assert not inbox.has_channel
    assert "the hot channel closed" in caplog.text


def test_an_inbox_has_one_channel_and_a_second_is_a_callback(buses):
    listener, talker = buses
    inbox = Inbox()
    listener.subscribe("t/one", inbox, "one", channel=True)
    listener.subscribe("t/two", inbox, "two", channel=True)
    publisher_to(talker, "t/two").put(b"2")
    item = inbox.get(timeout=30)
    assert item is not None and (item.tag, item.payload) == ("two", b"2")
    with pytest.raises(ValueError, match="takes 'one' from a channel already"):
        inbox.attach_channel("three", zenoh.handlers.FifoChannel(1), lambda: None)


def test_in_process_a_channel_is_the_queue():
    bus = InprocNetwork().open()
    inbox = Inbox()
    bus.subscribe("w/sense", inbox, "sense", channel=True)
    assert not inbox.has_channel
    bus.publisher("w/sense").put(b"f")
    assert [(i.tag, i.payload) for i in inbox.drain()] == [("sense", b"f")]


def test_a_wake_key_is_matched_by_its_pattern():
    for pattern in ("swarm/w/batch/sense", "swarm/w/batch/cmd/*", "swarm/w/robot/*/cmd/*", "a/**"):
        key = wake_key(pattern)
        assert "*" not in key
        assert zenoh.KeyExpr(pattern).intersects(zenoh.KeyExpr(key))

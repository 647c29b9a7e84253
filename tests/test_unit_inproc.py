"""The in-memory bus keeps the promises of the Zenoh one that the code relies on."""

from __future__ import annotations

from swarm.inbox import Inbox
from swarm.inproc import InprocNetwork


def _items(inbox: Inbox) -> list[tuple[str, str, bytes, bool]]:
    return [(i.tag, i.key, i.payload, i.alive) for i in inbox.drain()]


def test_samples_reach_every_matching_subscriber_and_no_other():
    net = InprocNetwork()
    a, b = net.open("a"), net.open("b")
    inbox = Inbox()
    a.subscribe("swarm/w/robot/*/cmd/*", inbox, "cmd")
    a.subscribe("swarm/w/**", inbox, "all")
    pub = b.publisher("swarm/w/robot/r1/cmd/vel")
    other = b.publisher("swarm/v/robot/r1/cmd/vel")
    assert pub.matching and not other.matching
    pub.put(b"x")
    other.put(b"y")
    assert sorted(_items(inbox)) == [
        ("all", "swarm/w/robot/r1/cmd/vel", b"x", True),
        ("cmd", "swarm/w/robot/r1/cmd/vel", b"x", True),
    ]


def test_an_undeclared_subscriber_gets_nothing_more():
    net = InprocNetwork()
    bus = net.open()
    inbox = Inbox()
    sub = bus.subscribe("k/*", inbox, "t")
    pub = bus.publisher("k/1")
    sub.undeclare()
    assert not pub.matching
    pub.put(b"x")
    assert inbox.drain() == []


def test_liveliness_replays_live_tokens_and_reports_their_end():
    net = InprocNetwork()
    sim, agent = net.open("sim"), net.open("agent")
    token = agent.token("swarm/w/alive/agent/r0")
    inbox = Inbox()
    sim.watch_liveliness("swarm/w/alive/agent/*", inbox, "agent")
    assert _items(inbox) == [("agent", "swarm/w/alive/agent/r0", b"", True)]
    token.undeclare()
    agent.token("swarm/w/alive/agent/r1")
    agent.close()  # a closing session takes its tokens with it
    assert _items(inbox) == [
        ("agent", "swarm/w/alive/agent/r0", b"", False),
        ("agent", "swarm/w/alive/agent/r1", b"", True),
        ("agent", "swarm/w/alive/agent/r1", b"", False),
    ]


def test_queries_reach_matching_queryables_and_remote_only_leaves_out_the_asker():
    net = InprocNetwork()
    me, peer = net.open("me"), net.open("peer")
    me.queryable("x/cell/1/1", lambda p: b"mine:" + p)
    peer.queryable("x/cell/1/1", lambda p: b"peer:" + p)
    peer.queryable("x/cell/5/5", lambda p: b"far")
    peer.queryable("x/cell/1/2", lambda p: None)  # a queryable that chooses not to answer
    everyone = me.query(["x/cell/1/1", "x/cell/1/2"], b"q", timeout=1.0)
    assert sorted(everyone) == [("x/cell/1/1", b"mine:q"), ("x/cell/1/1", b"peer:q")]
    assert me.query(["x/cell/1/*"], b"q", 1.0, remote_only=True) == [("x/cell/1/1", b"peer:q")]

"""Bus.matching_changes: the count that moves whenever a publisher's ``matching`` does,
over Zenoh and in process, and the simulator that looks at its driver-style streams'
subscribers again only when it moved, yet serves one that comes in the middle of a run."""

from __future__ import annotations

import time
from collections.abc import Callable

from simulator.driver import SimDriver, SimOptions
from swarm.bus import ZenohBus
from swarm.config import load_config
from swarm.inbox import Inbound, Inbox
from swarm.inproc import InprocBus, InprocNetwork
from swarm.keys import WorldKeys
from swarm.messages import Clock, Odometry, SimHealth, decode
from swarm.transport import Endpoints, free_port, loopback_endpoint


def test_in_process_the_count_moves_when_a_subscriber_comes_or_goes():
    net = InprocNetwork()
    a, b = net.open("a"), net.open("b")
    assert a.matching_changes is b.matching_changes  # the network's one count
    pub = a.publisher("w/robot/r0/odom")
    before = a.matching_changes[0]
    b.subscribe("w/robot/r1/*", Inbox(), "x")  # another key: no publisher's flag moves
    assert a.matching_changes[0] == before and not pub.matching
    sub = b.subscribe("w/robot/*/odom", Inbox(), "odom")
    assert pub.matching and a.matching_changes[0] > before
    moved = a.matching_changes[0]
    sub.undeclare()
    assert not pub.matching and a.matching_changes[0] > moved


def _until(condition: Callable[[], bool], what: str, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.01)


def test_over_zenoh_the_count_moves_after_the_flag():
    endpoint = loopback_endpoint(free_port())
    owner = ZenohBus.open(Endpoints(listen=(endpoint,)), "owner")
    other = ZenohBus.open(Endpoints(connect=(endpoint,)), "other")
    try:
        pub = owner.publisher("w/robot/r0/odom")
        before = owner.matching_changes[0]
        sub = other.subscribe("w/robot/*/odom", Inbox(), "odom")
        _until(lambda: owner.matching_changes[0] > before, "the subscriber's match")
        assert pub.matching
        moved = owner.matching_changes[0]
        assert pub.refresh() and owner.matching_changes[0] == moved  # no change, no count
        sub.undeclare()
        _until(lambda: owner.matching_changes[0] > moved, "the subscriber's end")
        assert not pub.matching
    finally:
        other.session.close()
        owner.session.close()


class _Joiner(Inbox):
    """The clock's subscriber, which at ``tick`` subscribes to r0's odometry, as an
    observer that comes in the middle of a run would (in the simulator's thread, at once)."""

    def __init__(self, bus: InprocBus, keys: WorldKeys, tick: int) -> None:
        super().__init__()
        self.bus, self.keys, self.tick = bus, keys, tick
        self.odometry = Inbox()
        self.clock: list[int] = []

    def _enqueue(self, item: Inbound) -> None:
        clock = decode(Clock, item.payload)
        self.clock.append(clock.tick)
        if clock.tick == self.tick:
            self.bus.subscribe(self.keys.robot("r0").odom, self.odometry, "odom")


def test_a_stream_subscriber_that_comes_mid_run_gets_every_tick_from_then_on():
    cfg = load_config("paper", robots=3)
    keys = WorldKeys("late")
    net = InprocNetwork()
    bus = net.open("observer")
    joiner = _Joiner(bus, keys, tick=40)
    bus.subscribe(keys.clock, joiner, "clock")
    options = SimOptions("late", 1, duration=10.0, wait_for_agents=False)
    assert SimDriver(cfg, options).run(net.open("sim")) == 0
    assert joiner.clock == list(range(100))  # a clock sample at every tick's frames
    odometry = [decode(Odometry, item.payload) for item in joiner.odometry.drain()]
    assert [round(o.time / cfg.world.dt) for o in odometry] == list(range(40, 100))


def test_an_observer_that_subscribed_before_the_start_gets_the_first_health_sample():
    """The health sample goes only to a subscriber now, and one that the simulator waited
    for gets it from the first whole second on (the simulator also asks the transport
    who subscribes before its first step, in case the listener has not spoken yet)."""
    cfg = load_config("paper", robots=3)
    keys = WorldKeys("early")
    endpoint = loopback_endpoint(free_port())
    sim_bus = ZenohBus.open(Endpoints(listen=(endpoint,)), "sim")
    observer = ZenohBus.open(Endpoints(connect=(endpoint,)), "observer")
    try:
        inbox = Inbox()
        observer.subscribe(keys.sim_health, inbox, "health")
        token = observer.token(keys.alive_observer("obs"))  # after its subscription
        options = SimOptions("early", 1, duration=3.0, wait_for_agents=False, observers=("obs",))
        assert SimDriver(cfg, options).run(sim_bus) == 0
        first = inbox.get(timeout=30)
        assert first is not None, "no health sample"
        assert decode(SimHealth, first.payload).tick == 0
        token.undeclare()
    finally:
        observer.session.close()

"""An in-process sample carries the object its payload decodes to; over Zenoh only the
bytes go. The check that the tests switch on proves the two the same (swarm.carried)."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.bus import ZenohBus
from swarm.carried import CarriedMismatch, DecodedStatusBatch, check_carried
from swarm.inbox import Inbox
from swarm.inproc import InprocNetwork
from swarm.messages import RobotStatus, StatusBatch, Telemetry, VelocityCommand
from swarm.transport import Endpoints, free_port, loopback_endpoint
from swarm.velocity_wire import velocity_bytes


def telemetry(**changes) -> Telemetry:
    values = dict(
        tick=120,
        time=12.0,
        mode="rl",
        state=4,
        action="work",
        decision=True,
        reward=0.25,
        thresholds=(0.3, 0.45),
        expert=1.5,
        epsilon=0.29,
        updates=7,
        q=tuple(float(k) / 10 for k in range(27)),
        exchanges=1,
        final=False,
        dropped=0,
    )
    values.update(changes)
    return Telemetry(**values)


def status(x: float) -> RobotStatus:
    return RobotStatus(3.0, True, 3.0, 0.5, 0, 0.5, x, 2.0, 0.1, (0.9, 0.8), True)


def status_batch(statuses: tuple[RobotStatus, ...]) -> bytes:
    names = tuple(f"r{k}" for k in range(len(statuses)))
    return StatusBatch(30, 3.0, names, tuple(s.encode() for s in statuses)).encode()


def test_what_a_payload_decodes_to_passes():
    check_carried(telemetry().encode(), telemetry())
    command = VelocityCommand(5, 0.2, -0.1)
    check_carried(velocity_bytes(command), command)
    statuses = (status(1.0), status(2.0))
    check_carried(status_batch(statuses), DecodedStatusBatch(30, 3.0, ("r0", "r1"), statuses))


@pytest.mark.parametrize(
    "carried",
    [
        telemetry(reward=0.5),  # another value
        telemetry(thresholds=(np.float64(0.3), 0.45)),  # equal, but not a float
        telemetry(q=(0.0,) * 27),
        telemetry(thresholds=[0.3, 0.45]),  # a list where decoding gives a tuple
        VelocityCommand(120, 0.2, -0.1),  # another kind
        (120, 0.2, -0.1),  # not a kind that can be carried
    ],
)
def test_anything_else_is_a_mismatch(carried):
    with pytest.raises(CarriedMismatch):
        check_carried(telemetry().encode(), carried)


def test_a_status_batch_must_carry_its_robots_and_statuses():
    statuses = (status(1.0), status(2.0))
    payload = status_batch(statuses)
    for carried in (
        DecodedStatusBatch(30, 3.0, ("r0", "r2"), statuses),
        DecodedStatusBatch(30, 3.0, ("r0", "r1"), (statuses[0], status(2.5))),
        DecodedStatusBatch(30, 3.0, ("r0",), statuses[:1]),
        DecodedStatusBatch(31, 3.0, ("r0", "r1"), statuses),
        DecodedStatusBatch(30, 3.1, ("r0", "r1"), statuses),
    ):
        with pytest.raises(CarriedMismatch):
            check_carried(payload, carried)


def test_in_process_a_subscriber_gets_the_carried_object_and_the_bytes():
    network = InprocNetwork(verify=False)
    inbox = Inbox()
    network.open("monitor").subscribe("w/robots/*/telemetry", inbox, "telemetry")
    publisher = network.open("agent").publisher("w/robots/r0/telemetry")
    sent = telemetry()
    publisher.put_with(sent.encode(), sent)
    publisher.put(sent.encode())
    first, second = inbox.drain()
    assert first.carried is sent and first.payload == sent.encode()
    assert second.carried is None and second.payload == sent.encode()


def test_a_checking_network_refuses_a_wrong_carried_object_before_anyone_gets_it():
    inbox = Inbox()
    for verify, delivered in ((True, 0), (False, 1)):
        network = InprocNetwork(verify=verify)
        network.open("monitor").subscribe("w/robots/*/telemetry", inbox, "telemetry")
        publisher = network.open("agent").publisher("w/robots/r0/telemetry")
        if verify:
            with pytest.raises(CarriedMismatch):
                publisher.put_with(telemetry().encode(), telemetry(updates=8))
        else:
            publisher.put_with(telemetry().encode(), telemetry(updates=8))
        assert len(inbox.drain()) == delivered


def test_the_switch_is_the_environment_variable(monkeypatch):
    for value, on in (("1", True), ("yes", True), ("0", False), ("false", False), ("", False)):
        monkeypatch.setenv("SWARM_INPROC_VERIFY", value)
        assert InprocNetwork().verify is on, value
    monkeypatch.delenv("SWARM_INPROC_VERIFY")
    assert not InprocNetwork().verify
    assert InprocNetwork(verify=True).verify


def test_over_zenoh_only_the_bytes_go():
    endpoint = loopback_endpoint(free_port())
    listener = ZenohBus.open(Endpoints(listen=(endpoint,)), "monitor")
    talker = ZenohBus.open(Endpoints(connect=(endpoint,)), "agent")
    try:
        inbox = Inbox()
        listener.subscribe("w/robots/*/telemetry", inbox, "telemetry")
        publisher = talker.publisher("w/robots/r0/telemetry")
        sent = telemetry()
        item = None
        for _ in range(200):  # until the subscription has reached the talker
            publisher.put_with(sent.encode(), sent)
            item = inbox.get(timeout=0.05)
            if item is not None:
                break
        assert item is not None, "no sample over Zenoh"
        assert item.carried is None
        assert item.payload == sent.encode()
        later = telemetry(updates=99)
        later_bytes = later.encode()
        publisher.put_carried(later, later.encode)  # over Zenoh the bytes are always made
        while (item := inbox.get(timeout=5.0)) is not None and item.payload != later_bytes:
            pass  # the first loop's samples that came late
        assert item is not None and item.carried is None
    finally:
        talker.close()
        listener.close()


def test_a_frame_carries_its_layout_bit_for_bit():
    from simulator.engine import Engine
    from swarm.config import load_config

    engine = Engine(load_config("paper", robots=3).world, 1)
    engine.step()
    frames, layouts = engine.frames_and_layouts(True)
    for payload, layout in zip(frames, layouts):
        check_carried(payload, layout)
    payload, layout = frames[0], layouts[0]
    changed = layout.copy()
    changed[2] = np.nextafter(changed[2], 10.0)  # x, one ulp away
    for wrong in (changed, layout[:-1], layout.astype(np.float32), layouts[1]):
        with pytest.raises(CarriedMismatch):
            check_carried(payload, wrong)


def test_in_process_the_bytes_are_made_only_for_a_subscriber_that_reads_them():
    made = []

    def encode() -> bytes:
        made.append(1)
        return telemetry().encode()

    network = InprocNetwork(verify=False)
    taker = Inbox(carried=("telemetry",))
    network.open("monitor").subscribe("w/robots/*/telemetry", taker, "telemetry")
    publisher = network.open("agent").publisher("w/robots/r0/telemetry")
    sent = telemetry()
    publisher.put_carried(sent, encode)
    (item,) = taker.drain()
    assert made == [] and item.carried is sent and item.payload == b""
    reader = Inbox()  # takes no carried objects: the bytes are made, for both
    network.open("recorder").subscribe("w/robots/**", reader, "telemetry")
    publisher.put_carried(sent, encode)
    assert made == [1]
    assert [i.payload for i in (*taker.drain(), *reader.drain())] == [sent.encode()] * 2


def test_a_checking_network_makes_the_bytes_and_checks_them():
    network = InprocNetwork(verify=True)
    taker = Inbox(carried=("telemetry",))
    network.open("monitor").subscribe("w/robots/*/telemetry", taker, "telemetry")
    publisher = network.open("agent").publisher("w/robots/r0/telemetry")
    publisher.put_carried(telemetry(), telemetry().encode)
    assert taker.drain()[0].payload == telemetry().encode()
    with pytest.raises(CarriedMismatch):
        publisher.put_carried(telemetry(updates=9), telemetry().encode)


def test_a_sense_batch_carries_every_frames_layout_bit_for_bit():
    from simulator.engine import Engine
    from swarm.carried import LaidOutBatch
    from swarm.config import load_config

    engine = Engine(load_config("paper", robots=3).world, 1)
    engine.step()
    engine.frames_and_layouts(True, split=False)
    payload = engine.last_sense_batch()
    data, bounds = engine.last_layouts()
    right = LaidOutBatch(engine.tick, engine.time, engine.names, data, bounds)
    check_carried(payload, right)
    changed = data.copy()
    changed[bounds[1] + 2] = np.nextafter(changed[bounds[1] + 2], 10.0)  # r1's x, one ulp
    shifted = bounds.copy()
    shifted[1] += 1
    wrongs = [
        right._replace(data=changed),
        right._replace(data=np.append(data, 0.0)),  # data beyond the last frame
        right._replace(bounds=shifted),
        right._replace(bounds=bounds.astype(np.int32)),
        right._replace(robots=("r0", "r2", "r1")),
        right._replace(tick=engine.tick + 1),
        right._replace(time=float(engine.tick)),
    ]
    for wrong in wrongs:
        with pytest.raises(CarriedMismatch):
            check_carried(payload, wrong)
    # The layouts are the engine's of that tick: the next tick's are new arrays.
    engine.step()
    engine.frames_and_layouts(True, split=False)
    assert engine.last_layouts()[0] is not data
    check_carried(payload, right)

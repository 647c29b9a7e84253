"""simulator.command_batches: the compiled pass applies to the engine exactly what decoding
a command batch and applying its entries one by one applies, and whatever it does not
read (another form, an invalid batch, an unknown robot) it leaves untouched, for the slow
way to decode (or drop with its reason)."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

from simulator.driver import SimDriver, SimOptions
from simulator.engine import Engine
from swarm.carried import CarriedMismatch, LaidOutCommands, check_carried
from swarm.config import load_config
from swarm.inbox import Inbound
from swarm.keys import WorldKeys
from swarm.messages import SCHEMA_VERSION, CommandBatch, MessageError, decode

KEYS = WorldKeys("cmds")
ROBOTS = 5


def engine() -> Engine:
    return Engine(load_config("paper", robots=ROBOTS).world, 1)


def arrays(e: Engine) -> tuple[bytes, bytes, bytes]:
    return e.target.tobytes(), e.last_command.tobytes(), e.actuator.tobytes()


def decoded_and_applied(e: Engine, payload: bytes) -> tuple[int, list[int]]:
    """What the driver's slow way applies, for a batch of known robots."""
    batch = decode(CommandBatch, payload)
    rows = [e.index[name] for name in batch.robots]
    for i, v, w, task in zip(rows, batch.v, batch.w, batch.task):
        if task >= 0:
            e.set_actuator(i, task == 1)
        e.command(i, v, w)
    return batch.tick, rows


def random_batch(rng: np.random.Generator, names: tuple[str, ...]) -> CommandBatch:
    count = int(rng.integers(0, 2 * len(names)))
    robots = tuple(names[int(i)] for i in rng.integers(0, len(names), count))  # repeats too
    special = [0.0, -0.0, 1e300, -1e300, 5e-324, 0.7, -0.7, 3.0]

    def value(limit: float) -> float | int:
        kind = rng.integers(0, 3)
        if kind == 0:
            return float(rng.uniform(-3 * limit, 3 * limit))
        if kind == 1:
            return special[int(rng.integers(0, len(special)))]
        return int(rng.integers(-3, 4))  # an integer: decode takes it as a float

    v = tuple(value(0.5) for _ in robots)
    w = tuple(value(1.5) for _ in robots)
    task = tuple(int(t) for t in rng.integers(-1, 2, count))
    tick = int(rng.choice([0, 1, 127, 128, 65535, 2**40, -1]))
    return CommandBatch(tick, robots, v, w, task)


def test_the_pass_applies_what_decoding_applies_entry_by_entry():
    rng = np.random.default_rng(7)
    fast, slow = engine(), engine()
    for step in range(400):
        if step % 50 == 0:  # at other times too: last_command is the engine's time
            fast.step()
            slow.step()
        payload = random_batch(rng, fast.names).encode()
        read = fast.command_batch(payload)
        assert read is not None, payload
        assert read == decoded_and_applied(slow, payload)
        assert arrays(fast) == arrays(slow)
    assert fast.actuator.any() and np.isfinite(fast.last_command).all()


def test_a_batch_of_every_robot_in_the_worlds_order_and_in_another():
    e = engine()
    names = e.names
    for robots in (names, names[::-1], names[1:2]):
        n = len(robots)
        payload = CommandBatch(3, robots, (0.1,) * n, (0.2,) * n, (1,) * n).encode()
        assert e.command_batch(payload) == (3, [e.index[r] for r in robots])


def _payloads_not_read(names: tuple[str, ...]) -> dict[str, bytes]:
    good = CommandBatch(4, names[:2], (0.1, 0.2), (0.0, -0.1), (-1, 1))

    def fields(**changes: object) -> bytes:
        out = {
            "tick": good.tick,
            "robots": list(good.robots),
            "v": list(good.v),
            "w": list(good.w),
            "task": list(good.task),
            "_v": SCHEMA_VERSION,
            "_t": CommandBatch.KIND,
        }
        out.update(changes)
        return msgpack.packb(out, use_bin_type=True)

    reordered = good._to_map()
    reordered = {"_v": SCHEMA_VERSION, "_t": CommandBatch.KIND, **reordered}
    return {
        "an unknown robot": fields(robots=[names[0], "ghost"]),
        "a NaN": fields(v=[float("nan"), 0.2]),
        "an infinity": fields(w=[0.0, float("inf")]),
        "a task code of 2": fields(task=[-1, 2]),
        "a boolean task": fields(task=[True, -1]),
        "lengths that differ": fields(v=[0.1]),
        "a string tick": fields(tick="4"),
        "another kind": fields(_t="cmd_vel"),
        "another schema version": fields(_v=SCHEMA_VERSION + 1),
        "the fields in another order": msgpack.packb(reordered, use_bin_type=True),
        "a non-ASCII robot": fields(robots=["r\u00e9", names[1]]),
        "bytes after the map": good.encode() + b"\x00",
        "not msgpack": b"\xc1\xc1\xc1",
        "empty": b"",
    }


def test_what_the_pass_does_not_read_it_leaves_untouched():
    e = engine()
    payloads = _payloads_not_read(e.names)
    as_float32 = msgpack.Packer(use_single_float=True, use_bin_type=True)
    payloads["a float32"] = as_float32.pack(
        {
            **CommandBatch(4, e.names[:1], (0.25,), (0.5,), (-1,))._to_map(),
            "_v": SCHEMA_VERSION,
            "_t": CommandBatch.KIND,
        }
    )
    before = arrays(e)
    for why, payload in payloads.items():
        assert e.command_batch(payload) is None, why
        assert arrays(e) == before, why
    assert e.command_batch(bytearray(CommandBatch(0, (), (), (), ()).encode())) is None
    # The float32 form is a valid batch: the slow way reads it.
    assert decode(CommandBatch, payloads["a float32"]).v == (0.25,)


def test_every_truncation_of_a_batch_is_left_to_the_slow_way():
    e = engine()
    payload = CommandBatch(2**33, e.names, (0.1,) * ROBOTS, (0.2,) * ROBOTS, (0,) * ROBOTS)
    data = payload.encode()
    before = arrays(e)
    for end in range(len(data)):
        assert e.command_batch(data[:end]) is None
        with pytest.raises(MessageError):
            decode(CommandBatch, data[:end])
    assert arrays(e) == before
    assert e.command_batch(data) == (2**33, list(range(ROBOTS)))


def driver() -> SimDriver:
    return SimDriver(load_config("paper", robots=ROBOTS), SimOptions("cmds"))


def test_the_driver_answers_for_each_hosts_robots_and_drops_what_it_cannot_apply():
    sim = driver()
    tick = sim.engine.tick
    names = sim.engine.names

    def batch(robots: tuple[str, ...], at: int = tick) -> Inbound:
        n = len(robots)
        payload = CommandBatch(at, robots, (0.1,) * n, (0.0,) * n, (-1,) * n).encode()
        return Inbound("batch", KEYS.cmd_batch("h"), payload, True)

    for _ in range(2):  # two hosts in turn: each batch answers for its own robots
        assert sim._handle(batch(names[:2])) == names[:2]
        assert sim._handle(batch(names[2:])) == names[2:]
    assert sim._handle(batch(names[:2], at=tick - 1)) == ()  # applied, but a late answer
    assert sim._handle(batch(("ghost", names[0]))) == (names[0],)
    bad = Inbound("batch", KEYS.cmd_batch("h"), _payloads_not_read(names)["a NaN"], True)
    assert sim._handle(bad) == ()
    assert sim.drops.as_dict() == {"unknown robot": 1, "invalid": 1}


def laid_out(batch: CommandBatch) -> LaidOutCommands:
    values = np.array([batch.v, batch.w], dtype=np.float64).T.copy().reshape(-1, 2)
    return LaidOutCommands(batch.tick, batch.robots, values, np.array(batch.task, dtype=np.int64))


def test_a_batch_carried_laid_out_applies_what_its_bytes_apply():
    rng = np.random.default_rng(11)
    carried, read = engine(), engine()
    for step in range(400):
        if step % 50 == 0:
            carried.step()
            read.step()
        batch = random_batch(rng, carried.names)
        batch = CommandBatch(  # floats, as a host's arrays hold them
            batch.tick,
            batch.robots,
            tuple(map(float, batch.v)),
            tuple(map(float, batch.w)),
            batch.task,
        )
        commands = laid_out(batch)
        check_carried(batch.encode(), commands)
        assert carried.laid_out_commands(commands) == read.command_batch(batch.encode())
        assert arrays(carried) == arrays(read)
    assert carried.actuator.any()


def test_a_carried_batch_of_an_unknown_robot_goes_the_slow_way_and_is_dropped():
    sim = driver()
    names = sim.engine.names
    before = arrays(sim.engine)
    ghost = laid_out(CommandBatch(sim.engine.tick, ("ghost",), (0.1,), (0.2,), (1,)))
    assert sim.engine.laid_out_commands(ghost) is None and arrays(sim.engine) == before
    both = laid_out(
        CommandBatch(sim.engine.tick, (names[1], "ghost"), (0.1, 0.3), (0.2, 0.0), (1, 0))
    )
    item = Inbound("batch", KEYS.cmd_batch("h"), b"", True, both)
    assert sim._handle(item) == (names[1],)
    assert sim.drops.as_dict() == {"unknown robot": 1}
    assert sim.engine.actuator[1] and sim.engine.target[1].tolist() == [0.1, 0.2]
    good = laid_out(CommandBatch(sim.engine.tick, names[:2], (0.4, 0.3), (0.0, 0.1), (-1, 0)))
    assert sim._handle(Inbound("batch", KEYS.cmd_batch("h"), b"", True, good)) == names[:2]


def test_a_carried_batch_is_checked_against_its_bytes():
    batch = CommandBatch(7, ("r0", "r1"), (0.1, 0.2), (0.0, -0.1), (-1, 1))
    right = laid_out(batch)
    check_carried(batch.encode(), right)
    wrongs = [
        right._replace(tick=8),
        right._replace(robots=("r1", "r0")),
        right._replace(values=right.values[:, ::-1].copy()),
        right._replace(values=np.asfortranarray(right.values)),
        right._replace(values=right.values.astype(np.float32)),
        right._replace(tasks=right.tasks.astype(np.int32)),
        right._replace(tasks=np.array([-1, 0])),
    ]
    for wrong in wrongs:
        with pytest.raises(CarriedMismatch):
            check_carried(batch.encode(), wrong)

"""swarm.velocity_wire: a command's bytes are those of ``VelocityCommand.encode``, and
reading any bytes at all gives what ``decode`` gives (the same numbers or a
MessageError)."""

from __future__ import annotations

import math
import struct

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.messages import SCHEMA_VERSION, MessageError, VelocityCommand, decode
from swarm.velocity_wire import read_velocity, velocity_bytes

EDGE_TICKS = [-33, -32, -1, 0, 1, 127, 128, 255, 256, 65535, 65536, 2**32 - 1, 2**32, 2**53]
ticks = st.one_of(st.sampled_from(EDGE_TICKS), st.integers(-(2**63), 2**64 - 1))
numbers = st.floats(allow_nan=True, allow_infinity=True, width=64)


def decoded(payload: bytes) -> tuple[int, float, float] | str:
    try:
        c = decode(VelocityCommand, payload)
    except MessageError:
        return "MessageError"
    return (c.tick, c.v, c.w)


def read(payload: bytes) -> tuple[int, float, float] | str:
    try:
        return read_velocity(payload)
    except MessageError:
        return "MessageError"


def same(a: tuple | str, b: tuple | str) -> bool:
    """Equal outcomes, the floats bit for bit (-0.0 is not 0.0)."""
    if isinstance(a, str) or isinstance(b, str):
        return a == b
    return a[0] == b[0] and all(
        struct.pack(">d", x) == struct.pack(">d", y) for x, y in zip(a[1:], b[1:])
    )


@settings(max_examples=400, deadline=None)
@given(ticks, numbers, numbers)
def test_the_bytes_are_msgpacks_and_read_back_as_decode_reads_them(tick, v, w) -> None:
    command = VelocityCommand(tick, v, w)
    payload = velocity_bytes(command)
    assert payload == command.encode()
    assert same(read(payload), decoded(payload))
    if math.isfinite(v) and math.isfinite(w):
        assert same(read(payload), (tick, v, w))
    else:
        assert read(payload) == "MessageError"  # decode lets no NaN or infinity through


@pytest.mark.parametrize("tick", EDGE_TICKS)
def test_every_integer_form_of_the_tick(tick: int) -> None:
    payload = velocity_bytes(VelocityCommand(tick, 0.25, -0.5))
    assert payload == VelocityCommand(tick, 0.25, -0.5).encode()
    assert read_velocity(payload) == (tick, 0.25, -0.5)


def envelope(**fields) -> bytes:
    return msgpack.packb({**fields, "_v": SCHEMA_VERSION, "_t": "cmd_vel"})


@pytest.mark.parametrize(
    "payload",
    [
        # another encoder's forms of a valid command: decode reads them
        b"\x85\xa4tick\xcd\x00\x05\xa1v\xcb"
        + struct.pack(">d", 0.1)
        + b"\xa1w\xcb"
        + struct.pack(">d", 0.2)
        + b"\xa2_v\x02\xa2_t\xa7cmd_vel",  # tick 5 in 16 bits
        msgpack.packb({"v": 0.1, "tick": 3, "w": 0.2, "_v": SCHEMA_VERSION, "_t": "cmd_vel"}),
        msgpack.packb(
            {"tick": 3, "v": 0.1, "w": 0.2, "_v": 2, "_t": "cmd_vel"}, use_single_float=True
        ),
        envelope(tick=3, v=1, w=0),  # integers for floats
        # invalid ones: decode's precise errors
        envelope(tick=True, v=0.1, w=0.2),
        envelope(tick=3.0, v=0.1, w=0.2),
        envelope(tick=3, v="fast", w=0.2),
        envelope(tick=3, v=0.1),
        envelope(tick=3, v=0.1, w=0.2, x=1),
        msgpack.packb({"tick": 3, "v": 0.1, "w": 0.2, "_v": 1, "_t": "cmd_vel"}),
        msgpack.packb({"tick": 3, "v": 0.1, "w": 0.2, "_v": 2, "_t": "cmd_task"}),
        b"",
        b"\x85\xa4tick",
        b"\xc1",
        velocity_bytes(VelocityCommand(5, 0.1, 0.2)) + b"\x00",  # trailing bytes
        velocity_bytes(VelocityCommand(70000, 0.1, 0.2)) + b"\xc0",
    ],
)
def test_other_forms_and_bad_payloads_as_decode_takes_them(payload: bytes) -> None:
    assert same(read(payload), decoded(payload))


def test_a_wrong_type_of_payload_is_a_message_error() -> None:
    with pytest.raises(MessageError):
        read_velocity(12)  # type: ignore[arg-type]
    assert same(read(bytearray(velocity_bytes(VelocityCommand(7, 0.1, 0.2)))), (7, 0.1, 0.2))


@settings(max_examples=600, deadline=None)
@given(
    st.sampled_from(EDGE_TICKS),
    st.data(),
)
def test_any_change_to_the_bytes_reads_as_decode_reads_it(tick: int, data: st.DataObject) -> None:
    """Flipped, cut or added bytes: the same numbers as decode or its MessageError."""
    payload = bytearray(velocity_bytes(VelocityCommand(tick, 0.3, -0.7)))
    how = data.draw(st.sampled_from(["flip", "cut", "grow"]))
    at = data.draw(
        st.integers(0, len(payload) - (0 if how == "grow" else 1))
    )  # grow: at the end too
    if how == "flip":
        payload[at] ^= data.draw(st.integers(1, 255))
    elif how == "cut":
        del payload[at:]
    else:
        payload[at:at] = data.draw(st.binary(min_size=1, max_size=3))
    assert same(read(bytes(payload)), decoded(bytes(payload)))


def test_msgpacks_own_forms_take_the_fast_paths(monkeypatch: pytest.MonkeyPatch) -> None:
    """The point of the module: neither msgpack's generic encoder nor decode runs for the
    forms msgpack writes."""
    import swarm.velocity_wire as wire

    payloads = [velocity_bytes(VelocityCommand(t, 0.25, -0.5)) for t in EDGE_TICKS[1:-2]]

    def refuse(*_: object) -> None:
        raise AssertionError("the slow path ran")

    monkeypatch.setattr(wire, "decode", refuse)
    monkeypatch.setattr(VelocityCommand, "encode", refuse)
    for tick, payload in zip(EDGE_TICKS[1:-2], payloads):
        assert velocity_bytes(VelocityCommand(tick, 0.25, -0.5)) == payload
        assert read_velocity(payload) == (tick, 0.25, -0.5)

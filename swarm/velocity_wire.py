"""A velocity command's bytes, without msgpack's generic path.

Every agent sends a command at every tick and the simulator reads them all: through
``Message.encode`` and :func:`~swarm.messages.decode`, that was about 2.4 us a command,
a tenth of an in-process tick's own work for three robots. The bytes here are msgpack's
own (those of ``VelocityCommand.encode``, byte for byte: tests/test_unit_velocity_wire.py),
and reading checks what ``decode`` checks. Any other form of the same map (another
encoder's integers or field order) goes to ``decode``, which reads it or gives the precise
:class:`~swarm.messages.MessageError`.
"""

from __future__ import annotations

import struct
from dataclasses import fields

import msgpack

from swarm.messages import SCHEMA_VERSION, VelocityCommand, decode

if [f.name for f in fields(VelocityCommand)] != ["tick", "v", "w"] or VelocityCommand.POSITIONAL:
    # The layout below is that of these three fields in a map: a new field needs it anew.
    raise ImportError("swarm.velocity_wire reads a VelocityCommand of tick, v and w only")

_HEAD = b"\x85\xa4tick"  # a map of five: tick, v, w, then the envelope's _v and _t
_V = b"\xa1v\xcb"  # "v", then a float64
_W = b"\xa1w\xcb"
_TAIL = b"\xa2_v" + msgpack.packb(SCHEMA_VERSION) + b"\xa2_t" + msgpack.packb(VelocityCommand.KIND)

# msgpack's forms of a tick, the smallest that holds it (which msgpack writes): the
# byte after the head, then the value as a struct code. A fixint is its own byte.
_FORMS = (  # (lowest, highest, marker, struct code)
    (0, 0x7F, b"", "B"),
    (-32, -1, b"", "b"),  # -1: a command outside lockstep
    (0x80, 0xFF, b"\xcc", "B"),
    (0x100, 0xFFFF, b"\xcd", "H"),
    (0x10000, 0xFFFFFFFF, b"\xce", "I"),
)
_BODY = f"3sd3sd{len(_TAIL)}s"
_LAYOUTS = [
    (low, high, _HEAD + marker, struct.Struct(f">{len(_HEAD) + len(marker)}s{code}{_BODY}"))
    for low, high, marker, code in _FORMS
]


def _readers() -> dict[int, struct.Struct]:
    """Each form's layout, by the byte after the head: a marker, or a fixint's own byte."""
    readers = {}
    for (low, high, marker, _), (_, _, _, layout) in zip(_FORMS, _LAYOUTS):
        for byte in [marker[0]] if marker else [b & 0xFF for b in range(low, high + 1)]:
            readers[byte] = layout
    return readers


_READERS = _readers()


def velocity_bytes(command: VelocityCommand) -> bytes:
    """``command.encode()``, the same bytes."""
    return velocity_bytes_of(command.tick, command.v, command.w)


def velocity_bytes_of(tick: int, v: float, w: float) -> bytes:
    """``VelocityCommand(tick, v, w).encode()``, the same bytes, with no object made."""
    if type(tick) is int and type(v) is float and type(w) is float:
        for low, high, head, layout in _LAYOUTS:
            if low <= tick <= high:
                return layout.pack(head, tick, _V, v, _W, w, _TAIL)
    return VelocityCommand(tick, v, w).encode()


def read_velocity(payload: bytes | bytearray | memoryview) -> tuple[int, float, float]:
    """The tick, v and w of an encoded command; MessageError if it is not a valid one."""
    if type(payload) is bytes and len(payload) > len(_HEAD) and payload.startswith(_HEAD):
        layout = _READERS.get(payload[len(_HEAD)])
        if layout is not None and len(payload) == layout.size:
            _, tick, v_key, v, w_key, w, tail = layout.unpack(payload)
            if v_key == _V and w_key == _W and tail == _TAIL and v - v == 0.0 and w - w == 0.0:
                return tick, v, w  # finite numbers: decode's checks
    command = decode(VelocityCommand, payload)
    return command.tick, command.v, command.w


_SAMPLE = VelocityCommand(70000, 0.25, -0.5)
if velocity_bytes(_SAMPLE) != _SAMPLE.encode():  # msgpack's layout changed: say so at once
    raise ImportError("swarm.velocity_wire's layout is not msgpack's any more")

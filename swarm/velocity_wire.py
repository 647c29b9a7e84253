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

import msgpack

from swarm.messages import SCHEMA_VERSION, MessageError, VelocityCommand, decode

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
_READERS: dict[int, struct.Struct] = {}  # by the byte after the head
for (_low, _high, _marker, _), (*_, _layout) in zip(_FORMS, _LAYOUTS):
    for _byte in [_marker[0]] if _marker else [b & 0xFF for b in range(_low, _high + 1)]:
        _READERS[_byte] = _layout


def velocity_bytes(command: VelocityCommand) -> bytes:
    """``command.encode()``, the same bytes."""
    tick, v, w = command.tick, command.v, command.w
    if type(tick) is int and type(v) is float and type(w) is float:
        for low, high, head, layout in _LAYOUTS:
            if low <= tick <= high:
                return layout.pack(head, tick, _V, v, _W, w, _TAIL)
    return command.encode()


def read_velocity(payload: bytes) -> tuple[int, float, float]:
    """The tick, v and w of an encoded command; MessageError if it is not a valid one."""
    if type(payload) is bytes and len(payload) > len(_HEAD) and payload.startswith(_HEAD):
        layout = _READERS.get(payload[len(_HEAD)])
        if layout is not None and len(payload) == layout.size:
            _, tick, v_key, v, w_key, w, tail = layout.unpack(payload)
            if v_key == _V and w_key == _W and tail == _TAIL and v - v == 0.0 and w - w == 0.0:
                return tick, v, w  # finite numbers: decode's checks
    command = decode(VelocityCommand, payload)
    return command.tick, command.v, command.w


__all__ = ["MessageError", "read_velocity", "velocity_bytes"]

"""msgpack values read straight from a payload's bytes in compiled code (numba): the
building blocks of the fast readers of sense frames and batches (agents.frame_kernels)
and of command batches (simulator.command_batches).

Each reads one value at a position and gives a status with it: READ; NOT_READ for a form
it does not read (the caller decodes the payload the slow way, which gives the same values
or the precise error); INVALID for what is not a valid payload. Every byte is
bounds-checked before it is read: a received payload may be anything.
"""

from __future__ import annotations

from functools import partial

import numpy as np

from swarm import frame_layout
from swarm.frame_layout import EXACT
from swarm.jit import compiled

READ = 0
NOT_READ = -1  # a form the fast path does not read: decode the payload the slow way
INVALID = -2  # not a valid payload: the slow way gives the precise error

MAX_ITEMS = 4096  # swarm.messages._MAX_ITEMS
MAX_STR = 256
MAX_BIN = 1 << 16  # swarm.messages.MAX_BLOB


@compiled
def array_header(buf: bytes, p: int) -> tuple[int, int]:
    """(item count, next position) of an array header at ``p``; count NOT_READ if none."""
    n = len(buf)
    if p >= n:
        return INVALID, p
    b = np.int64(buf[p])
    if 0x90 <= b <= 0x9F:
        return b - 0x90, p + 1
    if b == 0xDC and p + 2 < n:
        count = (np.int64(buf[p + 1]) << 8) | np.int64(buf[p + 2])
        return (count if count <= MAX_ITEMS else INVALID), p + 3
    return NOT_READ, p


@compiled
def uint(buf: bytes, p: int, size: int) -> int:
    """``size`` big-endian bytes at ``p`` (8 bytes wrap to int64, as two's complement)."""
    x = 0
    for k in range(size):
        x = (x << 8) | np.int64(buf[p + k])
    return x


@partial(compiled, depends_on=(frame_layout,))  # EXACT
def integer(buf: bytes, p: int) -> tuple[int, int, int]:
    """(status, value, next position) of an integer at ``p``."""
    n = len(buf)
    if p >= n:
        return INVALID, 0, p
    b = np.int64(buf[p])
    if b <= 0x7F:
        return READ, b, p + 1
    if b >= 0xE0:
        return READ, b - 256, p + 1
    if 0xCC <= b <= 0xD3:
        signed = b >= 0xD0
        size = 1 << (b - (0xD0 if signed else 0xCC))
        if p + size >= n:
            return INVALID, 0, p
        if size == 8 and not signed and buf[p + 1] >= 0x80:
            return NOT_READ, 0, p  # beyond int64
        x = uint(buf, p + 1, size)
        if signed and size < 8 and x >= 1 << (8 * size - 1):
            x -= 1 << (8 * size)
        if x > EXACT or x < -EXACT:
            return NOT_READ, 0, p
        return READ, x, p + 1 + size
    if b == 0xCA or b == 0xCB or b == 0xC2 or b == 0xC3 or b == 0xC0 or 0xA0 <= b <= 0xBF:
        return INVALID, 0, p  # a float, a bool, nil or a string: not an integer
    return NOT_READ, 0, p


@partial(compiled, depends_on=(frame_layout,))  # EXACT, through integer
def number(buf: bytes, p: int) -> tuple[int, float, int]:
    """(status, value, next position) of a float (or an integer, as decode takes one) at
    ``p``."""
    n = len(buf)
    if p < n and buf[p] == 0xCB:
        if p + 8 >= n:
            return INVALID, 0.0, p
        x = np.int64(uint(buf, p + 1, 8)).view(np.float64)  # msgpack's big-endian bits
        if x - x != 0.0:
            return INVALID, 0.0, p  # NaN or infinity
        return READ, x, p + 9
    if p < n and buf[p] == 0xCA:
        return NOT_READ, 0.0, p  # a float32
    status, i, q = integer(buf, p)
    return status, float(i), q


@compiled
def boolean(buf: bytes, p: int) -> tuple[int, float, int]:
    if p >= len(buf):
        return INVALID, 0.0, p
    b = np.int64(buf[p])
    if b == 0xC2 or b == 0xC3:
        return READ, (1.0 if b == 0xC3 else 0.0), p + 1
    return INVALID, 0.0, p


@compiled
def string(buf: bytes, p: int) -> tuple[int, int, int]:
    """(status, start, end) of an ASCII string at ``p``; NOT_READ for other strings."""
    n = len(buf)
    if p >= n:
        return INVALID, p, p
    b = np.int64(buf[p])
    if 0xA0 <= b <= 0xBF:
        start, size = p + 1, b - 0xA0
    elif b == 0xD9 and p + 1 < n:
        start, size = p + 2, np.int64(buf[p + 1])
    else:
        return NOT_READ, p, p
    end = start + size
    if end > n or size > MAX_STR:
        return NOT_READ, p, p
    for k in range(start, end):
        if buf[k] >= 0x80:
            return NOT_READ, p, p
    return READ, start, end


@compiled
def equals(buf: bytes, start: int, end: int, text: bytes) -> bool:
    if end - start != len(text):
        return False
    for k in range(end - start):  # noqa: SIM110 - numba compiles loops, not generators
        if buf[start + k] != text[k]:
            return False
    return True


MAX_BIN = 1 << 16  # swarm.messages.MAX_BLOB


@compiled
def binary(buf: bytes, p: int) -> tuple[int, int, int]:
    """(status, start, end) of a bin value at ``p``."""
    n = len(buf)
    if p >= n:
        return INVALID, p, p
    b = np.int64(buf[p])
    size_bytes = 1 if b == 0xC4 else 2 if b == 0xC5 else 4 if b == 0xC6 else 0
    if size_bytes == 0 or p + size_bytes >= n:
        return NOT_READ, p, p
    start = p + 1 + size_bytes
    end = start + uint(buf, p + 1, size_bytes)
    if end > n or end - start > MAX_BIN:
        return NOT_READ, p, p
    return READ, start, end


@compiled
def map_key(buf: bytes, p: int, name: bytes) -> int:
    """The position after the map key ``name`` at ``p``; -1 if another is there."""
    status, start, end = string(buf, p)
    if status != READ or not equals(buf, start, end, name):
        return -1
    return end

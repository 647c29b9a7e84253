"""msgpack values written into a byte array in compiled code (numba), as msgpack-python
writes them: floats as float64, integers in their smallest form, arrays and bins with the
shortest header. The building blocks of the simulator's sense frames and batches
(simulator.frames) and of a host's command batches (agents.batch_kernel). Each writes one
value at position ``p`` of ``buf`` (a uint8 array with room for it) and returns the next
position.
"""

from __future__ import annotations

import numpy as np

from swarm.jit import compiled


@compiled
def put_bytes(buf: np.ndarray, p: int, blob: np.ndarray, start: int, end: int) -> int:
    for k in range(start, end):
        buf[p] = blob[k]
        p += 1
    return p


@compiled
def put_float(buf: np.ndarray, p: int, x: float, scratch: np.ndarray, big: bool) -> int:
    """0xcb and the float64, big-endian (msgpack's network order). ``scratch`` is a
    float64 array of one, viewed as its 8 bytes."""
    raw = scratch.view(np.uint8)
    scratch[0] = x
    buf[p] = 0xCB
    for k in range(8):
        buf[p + 1 + k] = raw[k] if big else raw[7 - k]
    return p + 9


@compiled
def put_uint(buf: np.ndarray, p: int, x: int, size: int) -> int:
    for k in range(size):
        buf[p + k] = (x >> (8 * (size - 1 - k))) & 0xFF
    return p + size


@compiled
def put_int(buf: np.ndarray, p: int, x: int) -> int:
    """An integer in msgpack's smallest form, as msgpack-python packs it."""
    if 0 <= x < 128:
        buf[p] = x
        return p + 1
    if -32 <= x < 0:
        buf[p] = x & 0xFF
        return p + 1
    if x >= 0:
        if x < 256:
            buf[p] = 0xCC
            return put_uint(buf, p + 1, x, 1)
        if x < 65536:
            buf[p] = 0xCD
            return put_uint(buf, p + 1, x, 2)
        if x < 4294967296:
            buf[p] = 0xCE
            return put_uint(buf, p + 1, x, 4)
        buf[p] = 0xCF
        return put_uint(buf, p + 1, x, 8)
    if x >= -128:
        buf[p] = 0xD0
        return put_uint(buf, p + 1, x, 1)
    if x >= -32768:
        buf[p] = 0xD1
        return put_uint(buf, p + 1, x, 2)
    if x >= -2147483648:
        buf[p] = 0xD2
        return put_uint(buf, p + 1, x, 4)
    buf[p] = 0xD3
    return put_uint(buf, p + 1, x, 8)


@compiled
def put_array(buf: np.ndarray, p: int, n: int) -> int:
    if n < 16:
        buf[p] = 0x90 | n
        return p + 1
    if n < 65536:
        buf[p] = 0xDC
        return put_uint(buf, p + 1, n, 2)
    buf[p] = 0xDD
    return put_uint(buf, p + 1, n, 4)


@compiled
def put_bool(buf: np.ndarray, p: int, x: bool) -> int:
    buf[p] = 0xC3 if x else 0xC2
    return p + 1


@compiled
def put_bin_header(buf: np.ndarray, p: int, n: int) -> int:
    """A bin's header in msgpack-python's shortest form."""
    if n < 256:
        buf[p] = 0xC4
        return put_uint(buf, p + 1, n, 1)
    if n < 65536:
        buf[p] = 0xC5
        return put_uint(buf, p + 1, n, 2)
    buf[p] = 0xC6
    return put_uint(buf, p + 1, n, 4)

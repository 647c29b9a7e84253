"""A sense frame's numbers read straight from its msgpack bytes, in one compiled pass.

Decoding a frame into :class:`~swarm.messages.SenseFrame` objects costs about 10 us, most
of it building the objects, when an agent needs a few numbers and its sonar and fiducial
arrays. :func:`read_sense_frame` reads the bytes into one float64 array (the layout below)
and checks what :func:`swarm.messages.decode` checks. It reads the forms that
msgpack-python and the simulator's encoder write; for any other (a float32, the map's keys
in another order, a non-ASCII string, an integer beyond 2**53) it gives up, and the
caller decodes the frame the slow way, which gives the same values or the precise error.
Every byte is bounds-checked before it is read: a received payload may be anything.
"""

from __future__ import annotations

from functools import partial

import numpy as np

from swarm import frame_layout
from swarm.frame_layout import (  # the output array's layout
    DEATHS,
    DETECTION_WIDTH,
    DETECTIONS,
    EXACT,
    HEAD,
    IN_AREA,
    LEVELS,
    LIFETIME,
    OTHER,
    POINTS,
    REFILLING,
    ROBOT,
    SONARS,
    STATION_B,
    STATION_R,
    TASK,
    TICK,
    TIME,
    WORKING,
    X,
)
from swarm.jit import compiled

READ = 0
NOT_READ = -1  # a form the fast path does not read: decode the frame the slow way
INVALID = -2  # not a valid frame: the slow way gives the precise error

_MAX_ITEMS = 4096  # swarm.messages._MAX_ITEMS
_MAX_STR = 256
_RESOURCES = 2  # len(RESOURCE_TYPES); swarm/frame_layout.py checks it
_FIELDS = (9, 6, 2, 2, 4, 4, 4)  # frame, odom, sonar, fiducials, fiducial, power, task


def output_size(payload_length: int) -> int:
    """An output array long enough for any frame of this many bytes (a sonar range takes
    at least a byte, a detection at least five)."""
    return HEAD + payload_length


@compiled
def _array(buf: bytes, p: int) -> tuple[int, int]:
    """(item count, next position) of an array header at ``p``; count NOT_READ if none."""
    n = len(buf)
    if p >= n:
        return INVALID, p
    b = np.int64(buf[p])
    if 0x90 <= b <= 0x9F:
        return b - 0x90, p + 1
    if b == 0xDC and p + 2 < n:
        count = (np.int64(buf[p + 1]) << 8) | np.int64(buf[p + 2])
        return (count if count <= _MAX_ITEMS else INVALID), p + 3
    return NOT_READ, p


@compiled
def _uint(buf: bytes, p: int, size: int) -> int:
    """``size`` big-endian bytes at ``p`` (8 bytes wrap to int64, as two's complement)."""
    x = 0
    for k in range(size):
        x = (x << 8) | np.int64(buf[p + k])
    return x


@compiled
def _integer(buf: bytes, p: int) -> tuple[int, int, int]:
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
        x = _uint(buf, p + 1, size)
        if signed and size < 8 and x >= 1 << (8 * size - 1):
            x -= 1 << (8 * size)
        if x > EXACT or x < -EXACT:
            return NOT_READ, 0, p
        return READ, x, p + 1 + size
    if b == 0xCA or b == 0xCB or b == 0xC2 or b == 0xC3 or b == 0xC0 or 0xA0 <= b <= 0xBF:
        return INVALID, 0, p  # a float, a bool, nil or a string: not an integer
    return NOT_READ, 0, p


@compiled
def _number(buf: bytes, p: int) -> tuple[int, float, int]:
    """(status, value, next position) of a float (or an integer, as decode takes one) at
    ``p``."""
    n = len(buf)
    if p < n and buf[p] == 0xCB:
        if p + 8 >= n:
            return INVALID, 0.0, p
        x = np.int64(_uint(buf, p + 1, 8)).view(np.float64)  # msgpack's big-endian bits
        if x - x != 0.0:
            return INVALID, 0.0, p  # NaN or infinity
        return READ, x, p + 9
    if p < n and buf[p] == 0xCA:
        return NOT_READ, 0.0, p  # a float32
    status, i, q = _integer(buf, p)
    return status, float(i), q


@compiled
def _boolean(buf: bytes, p: int) -> tuple[int, float, int]:
    if p >= len(buf):
        return INVALID, 0.0, p
    b = np.int64(buf[p])
    if b == 0xC2 or b == 0xC3:
        return READ, (1.0 if b == 0xC3 else 0.0), p + 1
    return INVALID, 0.0, p


@compiled
def _string(buf: bytes, p: int) -> tuple[int, int, int]:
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
    if end > n or size > _MAX_STR:
        return NOT_READ, p, p
    for k in range(start, end):
        if buf[k] >= 0x80:
            return NOT_READ, p, p
    return READ, start, end


@compiled
def _is(buf: bytes, start: int, end: int, text: bytes) -> bool:
    if end - start != len(text):
        return False
    for k in range(end - start):  # noqa: SIM110 - numba compiles loops, not generators
        if buf[start + k] != text[k]:
            return False
    return True


@compiled
def _kind(buf: bytes, start: int, end: int) -> float:
    if _is(buf, start, end, b"station_R"):
        return float(STATION_R)
    if _is(buf, start, end, b"station_B"):
        return float(STATION_B)
    if _is(buf, start, end, b"task"):
        return float(TASK)
    if _is(buf, start, end, b"robot"):
        return float(ROBOT)
    return float(OTHER)


@compiled
def _record(buf: bytes, p: int, fields: int) -> tuple[int, int]:
    """(status, next position) of the header of a positional record of ``fields``."""
    count, q = _array(buf, p)
    if count < 0:
        return count, p
    return (READ if count == fields else INVALID), q


@compiled
def _stamped(buf: bytes, p: int, fields: int) -> tuple[int, int]:
    """(status, next position) past the header and time stamp of a sensor's record."""
    status, p = _record(buf, p, fields)
    if status != READ:
        return status, p
    status, stamp, p = _number(buf, p)
    return status, p


@compiled
def _envelope(buf: bytes, schema_version: int) -> tuple[int, int]:
    """(status, position of the fields' array) of ``{"_v": <schema_version>, "_t":
    "sense", "f": [...]}``."""
    if len(buf) < 1 or buf[0] != 0x83:
        return NOT_READ, 0
    status, start, end = _string(buf, 1)
    if status != READ or not _is(buf, start, end, b"_v"):
        return NOT_READ, 0
    status, version, p = _integer(buf, end)
    if status != READ or version != schema_version:
        return NOT_READ, 0
    status, start, end = _string(buf, p)
    if status != READ or not _is(buf, start, end, b"_t"):
        return NOT_READ, 0
    status, start, end = _string(buf, end)
    if status != READ or not _is(buf, start, end, b"sense"):
        return NOT_READ, 0
    status, start, end = _string(buf, end)
    if status != READ or not _is(buf, start, end, b"f"):
        return NOT_READ, 0
    return READ, end


@partial(compiled, depends_on=(frame_layout,))  # its constants are compiled in
def read_sense_frame(buf: bytes, out: np.ndarray, schema_version: int) -> int:  # noqa: C901
    """Read a sense frame's bytes into ``out`` (at least :func:`output_size` long):
    READ, NOT_READ or INVALID. One pass, field by field."""
    status, p = _envelope(buf, schema_version)
    if status != READ:
        return status
    status, p = _record(buf, p, _FIELDS[0])
    if status != READ:
        return status
    status, tick, p = _integer(buf, p)
    if status != READ:
        return status
    out[TICK] = float(tick)
    status, out[TIME], p = _number(buf, p)
    if status != READ:
        return status
    # odom: time, x, y, yaw, v, w
    status, p = _record(buf, p, _FIELDS[1])
    if status != READ:
        return status
    for k in range(6):
        status, x, p = _number(buf, p)
        if status != READ:
            return status
        if k > 0:
            out[X + k - 1] = x
    # sonar: time, ranges
    status, p = _stamped(buf, p, _FIELDS[2])
    if status != READ:
        return status
    sonars, p = _array(buf, p)
    if sonars < 0:
        return sonars
    if HEAD + sonars > len(out):
        return NOT_READ
    for k in range(sonars):
        status, x, p = _number(buf, p)
        if status != READ:
            return status
        if x < 0.0:
            return INVALID
        out[HEAD + k] = x
    out[SONARS] = float(sonars)
    # fiducials: time, detections of (kind, id, range, bearing)
    status, p = _stamped(buf, p, _FIELDS[3])
    if status != READ:
        return status
    detections, p = _array(buf, p)
    if detections < 0:
        return detections
    row = HEAD + sonars
    if row + DETECTION_WIDTH * detections > len(out):
        return NOT_READ
    for _detection in range(detections):
        status, p = _record(buf, p, _FIELDS[4])
        if status != READ:
            return status
        status, start, end = _string(buf, p)
        if status != READ:
            return status
        status, ident, p = _integer(buf, end)
        if status != READ:
            return status
        status, range_, p = _number(buf, p)
        if status != READ:
            return status
        if range_ < 0.0:
            return INVALID
        status, bearing, p = _number(buf, p)
        if status != READ:
            return status
        out[row] = _kind(buf, start, end)
        out[row + 1] = range_
        out[row + 2] = bearing
        row += DETECTION_WIDTH
    out[DETECTIONS] = float(detections)
    # power: time, resources, levels, refilling
    status, p = _stamped(buf, p, _FIELDS[5])
    if status != READ:
        return status
    count, p = _array(buf, p)
    if count < 0:
        return count
    for _resource in range(count):
        status, start, p = _string(buf, p)
        if status != READ:
            return status
    if count != _RESOURCES:
        return INVALID
    count, p = _array(buf, p)
    if count < 0:
        return count
    if count != _RESOURCES:
        return INVALID
    for k in range(count):
        status, x, p = _number(buf, p)
        if status != READ:
            return status
        if x < 0.0 or x > 1.0:
            return INVALID
        out[LEVELS + k] = x
    count, p = _array(buf, p)
    if count < 0:
        return count
    if count != _RESOURCES:
        return INVALID
    for k in range(count):
        status, out[REFILLING + k], p = _boolean(buf, p)
        if status != READ:
            return status
    # task: time, in_area, working, points
    status, p = _stamped(buf, p, _FIELDS[6])
    if status != READ:
        return status
    status, out[IN_AREA], p = _boolean(buf, p)
    if status != READ:
        return status
    status, out[WORKING], p = _boolean(buf, p)
    if status != READ:
        return status
    status, out[POINTS], p = _number(buf, p)
    if status != READ:
        return status
    status, out[LIFETIME], p = _number(buf, p)
    if status != READ:
        return status
    status, deaths, p = _integer(buf, p)
    if status != READ:
        return status
    out[DEATHS] = float(deaths)
    return READ if p == len(buf) else INVALID


# ---- sense batches -----------------------------------------------------------------------

_BATCH_MAX_BIN = 1 << 16  # swarm.messages.MAX_BLOB


@compiled
def _bin(buf: bytes, p: int) -> tuple[int, int, int]:
    """(status, start, end) of a bin value at ``p``."""
    n = len(buf)
    if p >= n:
        return INVALID, p, p
    b = np.int64(buf[p])
    size_bytes = 1 if b == 0xC4 else 2 if b == 0xC5 else 4 if b == 0xC6 else 0
    if size_bytes == 0 or p + size_bytes >= n:
        return NOT_READ, p, p
    start = p + 1 + size_bytes
    end = start + _uint(buf, p + 1, size_bytes)
    if end > n or end - start > _BATCH_MAX_BIN:
        return NOT_READ, p, p
    return READ, start, end


@compiled
def _key(buf: bytes, p: int, name: bytes) -> int:
    """The position after the map key ``name`` at ``p``; -1 if another is there."""
    status, start, end = _string(buf, p)
    if status != READ or not _is(buf, start, end, name):
        return -1
    return end


@partial(compiled, depends_on=(frame_layout,))  # EXACT, through _integer
def index_sense_batch(
    buf: bytes, names: np.ndarray, frames: np.ndarray, schema_version: int
) -> tuple[int, int, float, int]:
    """(status, tick, time, robots) of a sense batch's bytes, and each robot's name and
    frame as (start, end) in ``names`` and ``frames`` (arrays of (capacity, 2)). READ or
    NOT_READ only: a batch in any form but the encoder's own, or not valid, is for
    :func:`swarm.messages.decode` to read or to refuse."""
    no = (NOT_READ, 0, 0.0, 0)
    if len(buf) < 1 or buf[0] != 0x86:  # a map of tick, time, robots, frames, _v, _t
        return no
    p = _key(buf, 1, b"tick")
    if p < 0:
        return no
    status, tick, p = _integer(buf, p)
    p = _key(buf, p, b"time") if status == READ else -1
    if p < 0:
        return no
    status, time, p = _number(buf, p)
    p = _key(buf, p, b"robots") if status == READ else -1
    if p < 0:
        return no
    robots, p = _array(buf, p)
    if robots < 0 or robots > len(names):
        return no
    for k in range(robots):
        status, names[k, 0], names[k, 1] = _string(buf, p)
        if status != READ:
            return no
        p = names[k, 1]
    p = _key(buf, p, b"frames")
    if p < 0:
        return no
    count, p = _array(buf, p)
    if count != robots:
        return no
    for k in range(robots):
        status, frames[k, 0], frames[k, 1] = _bin(buf, p)
        if status != READ:
            return no
        p = frames[k, 1]
    p = _key(buf, p, b"_v")
    if p < 0:
        return no
    status, version, p = _integer(buf, p)
    if status != READ or version != schema_version:
        return no
    p = _key(buf, p, b"_t")
    if p < 0 or _key(buf, p, b"sense_batch") != len(buf):
        return no
    return READ, tick, time, robots


@partial(compiled, depends_on=(frame_layout,))
def match_wanted(
    buf: bytes,
    names: np.ndarray,
    count: int,
    wanted: bytes,
    wanted_at: np.ndarray,
    frames: np.ndarray,
    matches: np.ndarray,
) -> tuple[int, int]:
    """(rows, floats) of the wanted robots among the ``count`` of a batch indexed by
    :func:`index_sense_batch`: each match, in the batch's order, is a row of ``matches``:
    (j, start in the output, length there, 0, robot's place in the batch), each frame's
    output HEAD plus its length, one after the other; ``floats`` is their total.
    ``wanted``: their names' bytes end to end, the j-th from ``wanted_at[j]`` to
    ``wanted_at[j + 1]``. The name after the last one matched is tried first: a batch
    lists the robots in the same order at every tick."""
    m = len(wanted_at) - 1
    at = 0
    rows = 0
    guess = 0
    for k in range(count):
        j = -1
        for step in range(m):
            c = (guess + step) % m
            if _is(buf, names[k, 0], names[k, 1], wanted[wanted_at[c] : wanted_at[c + 1]]):
                j = c
                break
        if j < 0:
            continue
        guess = j + 1
        size = HEAD + frames[k, 1] - frames[k, 0]
        matches[rows, 0] = j
        matches[rows, 1] = at
        matches[rows, 2] = size
        matches[rows, 3] = 0
        matches[rows, 4] = k
        at += size
        rows += 1
    return rows, at


@partial(compiled, depends_on=(frame_layout,))
def read_matched_frames(
    buf: bytes,
    frames: np.ndarray,
    matches: np.ndarray,
    rows: int,
    out: np.ndarray,
    schema_version: int,
) -> None:
    """Read the frames of :func:`match_wanted`'s rows into ``out`` as
    :func:`read_sense_frame` reads one; each one's status in its row's fourth column."""
    for r in range(rows):
        k, at, size = matches[r, 4], matches[r, 1], matches[r, 2]
        start, end = frames[k, 0], frames[k, 1]
        matches[r, 3] = read_sense_frame(buf[start:end], out[at : at + size], schema_version)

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
from swarm import msgpack_kernels as mk
from swarm.frame_layout import (  # the output array's layout
    DEATHS,
    DETECTION_WIDTH,
    DETECTIONS,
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

# The layout's constants and msgpack_kernels' readers are compiled into each kernel.
_kernel = partial(compiled, depends_on=(frame_layout, mk))

READ, NOT_READ, INVALID = mk.READ, mk.NOT_READ, mk.INVALID

_RESOURCES = 2  # len(RESOURCE_TYPES); swarm/frame_layout.py checks it
_FIELDS = (9, 6, 2, 2, 4, 4, 4)  # frame, odom, sonar, fiducials, fiducial, power, task


def output_size(payload_length: int) -> int:
    """An output array long enough for any frame of this many bytes (a sonar range takes
    at least a byte, a detection at least five)."""
    return HEAD + payload_length


@_kernel
def _kind(buf: bytes, start: int, end: int) -> float:
    if mk.equals(buf, start, end, b"station_R"):
        return float(STATION_R)
    if mk.equals(buf, start, end, b"station_B"):
        return float(STATION_B)
    if mk.equals(buf, start, end, b"task"):
        return float(TASK)
    if mk.equals(buf, start, end, b"robot"):
        return float(ROBOT)
    return float(OTHER)


@_kernel
def _record(buf: bytes, p: int, fields: int) -> tuple[int, int]:
    """(status, next position) of the header of a positional record of ``fields``."""
    count, q = mk.array_header(buf, p)
    if count < 0:
        return count, p
    return (READ if count == fields else INVALID), q


@_kernel
def _stamped(buf: bytes, p: int, fields: int) -> tuple[int, int]:
    """(status, next position) past the header and time stamp of a sensor's record."""
    status, p = _record(buf, p, fields)
    if status != READ:
        return status, p
    status, stamp, p = mk.number(buf, p)
    return status, p


@_kernel
def _envelope(buf: bytes, schema_version: int) -> tuple[int, int]:
    """(status, position of the fields' array) of ``{"_v": <schema_version>, "_t":
    "sense", "f": [...]}``."""
    if len(buf) < 1 or buf[0] != 0x83:
        return NOT_READ, 0
    status, start, end = mk.string(buf, 1)
    if status != READ or not mk.equals(buf, start, end, b"_v"):
        return NOT_READ, 0
    status, version, p = mk.integer(buf, end)
    if status != READ or version != schema_version:
        return NOT_READ, 0
    status, start, end = mk.string(buf, p)
    if status != READ or not mk.equals(buf, start, end, b"_t"):
        return NOT_READ, 0
    status, start, end = mk.string(buf, end)
    if status != READ or not mk.equals(buf, start, end, b"sense"):
        return NOT_READ, 0
    status, start, end = mk.string(buf, end)
    if status != READ or not mk.equals(buf, start, end, b"f"):
        return NOT_READ, 0
    return READ, end


@_kernel
def read_sense_frame(buf: bytes, out: np.ndarray, schema_version: int) -> int:  # noqa: C901
    """Read a sense frame's bytes into ``out`` (at least :func:`output_size` long):
    READ, NOT_READ or INVALID. One pass, field by field."""
    status, p = _envelope(buf, schema_version)
    if status != READ:
        return status
    status, p = _record(buf, p, _FIELDS[0])
    if status != READ:
        return status
    status, tick, p = mk.integer(buf, p)
    if status != READ:
        return status
    out[TICK] = float(tick)
    status, out[TIME], p = mk.number(buf, p)
    if status != READ:
        return status
    # odom: time, x, y, yaw, v, w
    status, p = _record(buf, p, _FIELDS[1])
    if status != READ:
        return status
    for k in range(6):
        status, x, p = mk.number(buf, p)
        if status != READ:
            return status
        if k > 0:
            out[X + k - 1] = x
    # sonar: time, ranges
    status, p = _stamped(buf, p, _FIELDS[2])
    if status != READ:
        return status
    sonars, p = mk.array_header(buf, p)
    if sonars < 0:
        return sonars
    if HEAD + sonars > len(out):
        return NOT_READ
    for k in range(sonars):
        status, x, p = mk.number(buf, p)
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
    detections, p = mk.array_header(buf, p)
    if detections < 0:
        return detections
    row = HEAD + sonars
    if row + DETECTION_WIDTH * detections > len(out):
        return NOT_READ
    for _detection in range(detections):
        status, p = _record(buf, p, _FIELDS[4])
        if status != READ:
            return status
        status, start, end = mk.string(buf, p)
        if status != READ:
            return status
        status, ident, p = mk.integer(buf, end)
        if status != READ:
            return status
        status, range_, p = mk.number(buf, p)
        if status != READ:
            return status
        if range_ < 0.0:
            return INVALID
        status, bearing, p = mk.number(buf, p)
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
    count, p = mk.array_header(buf, p)
    if count < 0:
        return count
    for _resource in range(count):
        status, start, p = mk.string(buf, p)
        if status != READ:
            return status
    if count != _RESOURCES:
        return INVALID
    count, p = mk.array_header(buf, p)
    if count < 0:
        return count
    if count != _RESOURCES:
        return INVALID
    for k in range(count):
        status, x, p = mk.number(buf, p)
        if status != READ:
            return status
        if x < 0.0 or x > 1.0:
            return INVALID
        out[LEVELS + k] = x
    count, p = mk.array_header(buf, p)
    if count < 0:
        return count
    if count != _RESOURCES:
        return INVALID
    for k in range(count):
        status, out[REFILLING + k], p = mk.boolean(buf, p)
        if status != READ:
            return status
    # task: time, in_area, working, points
    status, p = _stamped(buf, p, _FIELDS[6])
    if status != READ:
        return status
    status, out[IN_AREA], p = mk.boolean(buf, p)
    if status != READ:
        return status
    status, out[WORKING], p = mk.boolean(buf, p)
    if status != READ:
        return status
    status, out[POINTS], p = mk.number(buf, p)
    if status != READ:
        return status
    status, out[LIFETIME], p = mk.number(buf, p)
    if status != READ:
        return status
    status, deaths, p = mk.integer(buf, p)
    if status != READ:
        return status
    out[DEATHS] = float(deaths)
    return READ if p == len(buf) else INVALID


# ---- sense batches -----------------------------------------------------------------------


@_kernel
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
    p = mk.map_key(buf, 1, b"tick")
    if p < 0:
        return no
    status, tick, p = mk.integer(buf, p)
    p = mk.map_key(buf, p, b"time") if status == READ else -1
    if p < 0:
        return no
    status, time, p = mk.number(buf, p)
    p = mk.map_key(buf, p, b"robots") if status == READ else -1
    if p < 0:
        return no
    robots, p = mk.array_header(buf, p)
    if robots < 0 or robots > len(names):
        return no
    for k in range(robots):
        status, names[k, 0], names[k, 1] = mk.string(buf, p)
        if status != READ:
            return no
        p = names[k, 1]
    p = mk.map_key(buf, p, b"frames")
    if p < 0:
        return no
    count, p = mk.array_header(buf, p)
    if count != robots:
        return no
    for k in range(robots):
        status, frames[k, 0], frames[k, 1] = mk.binary(buf, p)
        if status != READ:
            return no
        p = frames[k, 1]
    p = mk.map_key(buf, p, b"_v")
    if p < 0:
        return no
    status, version, p = mk.integer(buf, p)
    if status != READ or version != schema_version:
        return no
    p = mk.map_key(buf, p, b"_t")
    if p < 0 or mk.map_key(buf, p, b"sense_batch") != len(buf):
        return no
    return READ, tick, time, robots


@_kernel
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
            if mk.equals(buf, names[k, 0], names[k, 1], wanted[wanted_at[c] : wanted_at[c + 1]]):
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


@_kernel
def read_matched_frames(
    buf: bytes,
    frames: np.ndarray,
    matches: np.ndarray,
    rows: int,
    out: np.ndarray,
    schema_version: int,
) -> int:
    """Read the frames of :func:`match_wanted`'s rows into ``out`` as
    :func:`read_sense_frame` reads one; each one's status in its row's fourth column.
    Returns how many were read (READ)."""
    read = 0
    for r in range(rows):
        k, at, size = matches[r, 4], matches[r, 1], matches[r, 2]
        start, end = frames[k, 0], frames[k, 1]
        matches[r, 3] = read_sense_frame(buf[start:end], out[at : at + size], schema_version)
        if matches[r, 3] == READ:
            read += 1
    return read


@_kernel
def match_laid_out(places: np.ndarray, bounds: np.ndarray, matches: np.ndarray) -> None:
    """The rows of :func:`match_wanted` for a batch already in the agents' layout
    (swarm.carried.LaidOutBatch): ``places`` has a row per wanted robot found in the
    batch, (j, its place k in the batch), in the batch's order; robot k's frame is from
    ``bounds[k]`` to ``bounds[k + 1]`` of the batch's data, read."""
    for r in range(places.shape[0]):
        j, k = places[r, 0], places[r, 1]
        matches[r, 0] = j
        matches[r, 1] = bounds[k]
        matches[r, 2] = bounds[k + 1] - bounds[k]
        matches[r, 3] = READ
        matches[r, 4] = k

"""Every robot's encoded sense frame in one compiled pass (numba), straight from the
engine's arrays: the bytes that ``SenseFrame(...).encode()`` gives, with no Python per robot.

msgpack is written as msgpack-python writes it: floats as float64, integers in their
smallest form, arrays with the shortest header. What does not change from tick to tick
(the payload's header, the resource names, each marker's kind and id) is packed once by
msgpack itself and copied. tests/test_unit_sensors.py holds the bytes to the messages' own
encoding, frame for frame, over hundreds of ticks with deaths, restarts and detections.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from functools import partial
from typing import Any

import msgpack
import numpy as np

from simulator import kernels, step_kernels
from swarm import frame_layout as fl
from swarm import msgpack_writers as mw
from swarm.config import RESOURCE_TYPES
from swarm.jit import compiled, entry_point
from swarm.messages import SCHEMA_VERSION, SenseBatch, SenseFrame

_BIG_ENDIAN = sys.byteorder == "big"
_FLOAT = 9  # bytes of a packed float64
_DETECTION_TAIL = 2 * _FLOAT  # range and bearing after a detection's kind and id


def _packed(value: object) -> np.ndarray:
    return np.frombuffer(msgpack.packb(value, use_bin_type=True), dtype=np.uint8)


def _head(value: list, tail: int) -> np.ndarray:
    """The bytes of ``value`` packed, but its last ``tail`` bytes: a fixed prefix."""
    return _packed(value)[:-tail].copy()


class FrameLayout:
    """The constant parts of a world's frames, packed once: the payload's header, the
    resource names, and each detection's head (kind and id) for markers and robots."""

    def __init__(self, markers: Sequence[tuple[str, int]]) -> None:
        fields = len(SenseFrame.__dataclass_fields__)
        envelope = {"_v": SCHEMA_VERSION, "_t": SenseFrame.KIND, "f": [None] * fields}
        self.header = _head(envelope, fields)  # ends with the array header of the fields
        self.resources = _packed(list(RESOURCE_TYPES))
        heads = [_head([kind, ident, 0.0, 0.0], _DETECTION_TAIL) for kind, ident in markers]
        self.marker_heads = np.concatenate([np.zeros(0, np.uint8), *heads])
        self.marker_starts = np.cumsum([0] + [len(h) for h in heads]).astype(np.int64)
        self.robot_head = _head(["robot", -1, 0.0, 0.0], _DETECTION_TAIL)
        self.marker_codes = np.array([fl.kind_code(kind) for kind, _ in markers], dtype=float)

    def frames_bound(self, robots: int, sonars: int) -> int:
        """At most how many bytes the frames of ``robots`` robots take, each seeing every
        marker and every other robot."""
        sizes = (len(self.header), len(self.resources), sonars, len(RESOURCE_TYPES))
        seen = robots * (robots - 1)
        return int(frames_room(sizes, self.marker_starts, len(self.robot_head), robots, seen))


@compiled
def frames_room(
    sizes: tuple[int, int, int, int],
    marker_starts: np.ndarray,
    robot_head: int,
    robots: int,
    robots_seen: int,
) -> int:
    """The room that the frames of ``robots`` robots may take, who see every marker and
    ``robots_seen`` robots in all: ``sizes`` are the lengths of the payload's header and
    of the resource names, the sonars and the resources. Every number is written in its
    longest form here, so a frame never takes more."""
    header, resources, sonars, resource_count = sizes
    markers = len(marker_starts) - 1
    head_max = max(robot_head, 1)
    for j in range(markers):
        head_max = max(head_max, marker_starts[j + 1] - marker_starts[j])
    detection = head_max + 2 * 9 + 1
    fixed = header + resources + 40 * 9 + 9 * sonars + 10 * resource_count + 40
    return robots * fixed + (robots * markers + robots_seen) * detection


@partial(compiled, depends_on=(mw,))  # its writers are compiled into it
def _encode(
    header: np.ndarray,
    resources: np.ndarray,
    marker_heads: np.ndarray,
    marker_starts: np.ndarray,
    robot_head: np.ndarray,
    tick: int,
    time: float,
    pose: np.ndarray,
    motor: np.ndarray,
    sonar: np.ndarray,
    markers_seen: np.ndarray,
    marker_range: np.ndarray,
    marker_bearing: np.ndarray,
    seen_i: np.ndarray,
    seen_range: np.ndarray,
    seen_bearing: np.ndarray,
    levels: np.ndarray,
    refilling: np.ndarray,
    in_task: np.ndarray,
    actuator: np.ndarray,
    lifetime: np.ndarray,
    points: np.ndarray,
    deaths: np.ndarray,
    big: bool,
    buf: np.ndarray,
    offsets: np.ndarray,
    marker_codes: np.ndarray,
    view_offsets: np.ndarray,
) -> tuple[int, np.ndarray]:
    """The frames into ``buf``, robot i's from ``offsets[i]`` to ``offsets[i + 1]``: the
    length written, or minus the room needed if ``buf`` has less. And, unless
    ``view_offsets`` is empty, the same frames in the layout of :mod:`swarm.frame_layout`,
    robot i's from ``view_offsets[i]`` to ``view_offsets[i + 1]`` of the array returned."""
    n, sonars = sonar.shape
    markers = marker_range.shape[1]
    resource_count = levels.shape[1]
    sizes = (len(header), len(resources), sonars, resource_count)
    size = frames_room(sizes, marker_starts, len(robot_head), n, len(seen_i))
    if size > len(buf):
        return -size, np.empty(0)
    readings = (pose, motor, sonar, markers_seen, marker_range, marker_bearing)
    readings_too = (seen_i, seen_range, seen_bearing, levels, refilling, in_task, actuator)
    per_robot = (lifetime, points, deaths)
    views = _layouts(tick, time, readings, readings_too, per_robot, marker_codes, view_offsets)
    scratch = np.empty(1, dtype=np.float64)
    p = 0
    row = 0  # next row of the robots seen (sorted by the robot that sees)
    for i in range(n):
        offsets[i] = p
        p = mw.put_bytes(buf, p, header, 0, len(header))
        p = mw.put_int(buf, p, tick)
        p = mw.put_float(buf, p, time, scratch, big)
        p = mw.put_array(buf, p, 6)  # odom
        p = mw.put_float(buf, p, time, scratch, big)
        for k in range(3):
            p = mw.put_float(buf, p, pose[i, k], scratch, big)
        for k in range(2):
            p = mw.put_float(buf, p, motor[i, k], scratch, big)
        p = mw.put_array(buf, p, 2)  # sonar
        p = mw.put_float(buf, p, time, scratch, big)
        p = mw.put_array(buf, p, sonars)
        for k in range(sonars):
            p = mw.put_float(buf, p, sonar[i, k], scratch, big)
        p = mw.put_array(buf, p, 2)  # fiducials: markers, then robots
        p = mw.put_float(buf, p, time, scratch, big)
        first = row
        while row < len(seen_i) and seen_i[row] == i:
            row += 1
        count = row - first
        for j in range(markers):
            if markers_seen[i, j]:
                count += 1
        p = mw.put_array(buf, p, count)
        for j in range(markers):
            if markers_seen[i, j]:
                p = mw.put_bytes(buf, p, marker_heads, marker_starts[j], marker_starts[j + 1])
                p = mw.put_float(buf, p, marker_range[i, j], scratch, big)
                p = mw.put_float(buf, p, marker_bearing[i, j], scratch, big)
        for r in range(first, row):
            p = mw.put_bytes(buf, p, robot_head, 0, len(robot_head))
            p = mw.put_float(buf, p, seen_range[r], scratch, big)
            p = mw.put_float(buf, p, seen_bearing[r], scratch, big)
        p = mw.put_array(buf, p, 4)  # power
        p = mw.put_float(buf, p, time, scratch, big)
        p = mw.put_bytes(buf, p, resources, 0, len(resources))
        p = mw.put_array(buf, p, resource_count)
        for k in range(resource_count):
            p = mw.put_float(buf, p, levels[i, k], scratch, big)
        p = mw.put_array(buf, p, resource_count)
        for k in range(resource_count):
            p = mw.put_bool(buf, p, refilling[i, k])
        p = mw.put_array(buf, p, 4)  # task
        p = mw.put_float(buf, p, time, scratch, big)
        p = mw.put_bool(buf, p, in_task[i])
        p = mw.put_bool(buf, p, in_task[i] and actuator[i])
        p = mw.put_float(buf, p, points[i], scratch, big)
        p = mw.put_float(buf, p, lifetime[i], scratch, big)
        p = mw.put_int(buf, p, deaths[i])
    offsets[n] = p
    return p, views


@compiled
def _layouts(
    tick: int,
    time: float,
    readings: tuple,
    readings_too: tuple,
    per_robot: tuple,
    marker_codes: np.ndarray,
    view_offsets: np.ndarray,
) -> np.ndarray:
    """What :func:`_encode` writes, in the layout (:mod:`swarm.frame_layout`) that an
    agent reads the bytes into: the same numbers, field for field (its arrays, grouped
    in three tuples). Empty if ``view_offsets`` is. The tick and the deaths go as
    floats: the driver carries no layout of a tick beyond 2**53, and deaths never get
    there (one a second for 285 million years)."""
    if len(view_offsets) == 0:
        return np.empty(0)
    pose, motor, sonar, markers_seen, marker_range, marker_bearing = readings
    seen_i, seen_range, seen_bearing, levels, refilling, in_task, actuator = readings_too
    lifetime, points, deaths = per_robot
    n, sonars = sonar.shape
    markers = marker_range.shape[1]
    total = 0
    row = 0
    for i in range(n):
        view_offsets[i] = total
        total += fl.HEAD + sonars
        for j in range(markers):
            if markers_seen[i, j]:
                total += fl.DETECTION_WIDTH
        while row < len(seen_i) and seen_i[row] == i:
            total += fl.DETECTION_WIDTH
            row += 1
    view_offsets[n] = total
    out = np.empty(total)
    row = 0
    for i in range(n):
        v = view_offsets[i]
        out[v + fl.TICK] = float(tick)
        out[v + fl.TIME] = time
        for k in range(3):
            out[v + fl.X + k] = pose[i, k]
        out[v + fl.V] = motor[i, 0]
        out[v + fl.W] = motor[i, 1]
        for k in range(2):
            out[v + fl.LEVELS + k] = levels[i, k]
            out[v + fl.REFILLING + k] = 1.0 if refilling[i, k] else 0.0
        out[v + fl.IN_AREA] = 1.0 if in_task[i] else 0.0
        out[v + fl.WORKING] = 1.0 if in_task[i] and actuator[i] else 0.0
        out[v + fl.POINTS] = points[i]
        out[v + fl.LIFETIME] = lifetime[i]
        out[v + fl.DEATHS] = float(deaths[i])
        out[v + fl.SONARS] = float(sonars)
        for k in range(sonars):
            out[v + fl.HEAD + k] = sonar[i, k]
        d = v + fl.HEAD + sonars
        for j in range(markers):
            if markers_seen[i, j]:
                out[d] = marker_codes[j]
                out[d + 1] = marker_range[i, j]
                out[d + 2] = marker_bearing[i, j]
                d += fl.DETECTION_WIDTH
        while row < len(seen_i) and seen_i[row] == i:
            out[d] = float(fl.ROBOT)
            out[d + 1] = seen_range[row]
            out[d + 2] = seen_bearing[row]
            d += fl.DETECTION_WIDTH
            row += 1
        out[v + fl.DETECTIONS] = float((d - v - fl.HEAD - sonars) // fl.DETECTION_WIDTH)
    return out


@partial(compiled, depends_on=(kernels, step_kernels, fl, mw))  # fl: _layouts' constants
def _sense_and_encode(
    pos: np.ndarray,
    yaw: np.ndarray,
    sonar_pose: np.ndarray,
    spread: np.ndarray,
    walls: np.ndarray,
    marker_xy: np.ndarray,
    length: float,
    width: float,
    sonar_min: float,
    sonar_max: float,
    sonar_reach: float,
    fiducial_range: float,
    half_fov: float,
    task_xy: np.ndarray,
    task_r2: float,
    header: np.ndarray,
    resources: np.ndarray,
    marker_heads: np.ndarray,
    marker_starts: np.ndarray,
    robot_head: np.ndarray,
    tick: int,
    time: float,
    motor: np.ndarray,
    levels: np.ndarray,
    refilling: np.ndarray,
    actuator: np.ndarray,
    counts: np.ndarray,
    dt: float,
    points_per_step: float,
    big: bool,
    buf: np.ndarray,
    offsets: np.ndarray,
    marker_codes: np.ndarray,
    view_offsets: np.ndarray,
) -> tuple[int, np.ndarray]:
    """The sensors (:func:`simulator.kernels.sense`, the task area and the field of view,
    as :meth:`Engine.sense_arrays` calls them) and :func:`_encode`, in one call. A
    robot's lifetime and points are its ``counts`` (steps alive, steps worked, deaths)
    times ``dt`` and ``points_per_step``, as :class:`simulator.engine.Life` says."""
    n = counts.shape[0]
    lifetime, points = np.empty(n), np.empty(n)
    deaths = np.empty(n, dtype=np.int64)
    for i in range(n):
        lifetime[i] = counts[i, 0] * dt
        points[i] = counts[i, 1] * points_per_step
        deaths[i] = counts[i, 2]
    sonar, rng, bearing, seen_i, seen_r, seen_b, pose = kernels.sense(
        pos,
        yaw,
        sonar_pose,
        spread,
        walls,
        marker_xy,
        length,
        width,
        sonar_min,
        sonar_max,
        sonar_reach,
        fiducial_range,
        half_fov,
    )
    in_task = step_kernels.within(pos, task_xy, task_r2)
    markers_seen = step_kernels.in_view(rng, bearing, fiducial_range, half_fov)
    return _encode(
        header,
        resources,
        marker_heads,
        marker_starts,
        robot_head,
        tick,
        time,
        pose,
        motor,
        sonar,
        markers_seen,
        rng,
        bearing,
        seen_i,
        seen_r,
        seen_b,
        levels,
        refilling,
        in_task,
        actuator,
        lifetime,
        points,
        deaths,
        big,
        buf,
        offsets,
        marker_codes,
        view_offsets,
    )


class BatchLayout:
    """The constant parts of a world's sense batches, packed once by msgpack: the map's
    header and keys, the robots' names and the closing schema version and kind."""

    def __init__(self, robots: Sequence[str]) -> None:
        keys = list(SenseBatch.__dataclass_fields__)
        assert keys == ["tick", "time", "robots", "frames"], keys  # the order written
        self.head = _packed_bytes(0x80 + len(keys) + 2, "tick")  # the map: fields, _v, _t
        self.time_key = _packed_bytes(None, "time")
        self.middle = _packed_bytes(None, "robots", list(robots), "frames")
        self.tail = _packed_bytes(None, "_v", SCHEMA_VERSION, "_t", SenseBatch.KIND)
        self.robots = len(robots)

    def batch_bound(self, frames_bytes: int) -> int:
        """At most how many bytes a batch of frames of ``frames_bytes`` in all takes: its
        constant parts, the tick and the time, the array's header and each bin's."""
        constant = len(self.head) + len(self.time_key) + len(self.middle) + len(self.tail)
        return constant + 2 * 9 + 5 + 5 * self.robots + frames_bytes


def _packed_bytes(first: int | None, *values: object) -> np.ndarray:
    """``values`` packed one after the other, after the byte ``first`` if given."""
    lead = b"" if first is None else bytes([first])
    packed = lead + b"".join(msgpack.packb(v, use_bin_type=True) for v in values)
    return np.frombuffer(packed, dtype=np.uint8)


@partial(compiled, depends_on=(mw,))  # its writers are compiled into it
def _write_batch(
    frames: np.ndarray,
    offsets: np.ndarray,
    head: np.ndarray,
    time_key: np.ndarray,
    middle: np.ndarray,
    tail: np.ndarray,
    tick: int,
    time: float,
    big: bool,
    out: np.ndarray,
) -> int:
    """The sense batch of the frames at ``offsets`` in ``frames``, written into ``out``:
    its size, or minus the size it needs if ``out`` is too small."""
    count = len(offsets) - 1
    # 9 bytes for the tick, 9 for the time, 5 for the array's header, 5 per frame's
    needed = len(head) + len(time_key) + len(middle) + len(tail) + 28 + 5 * count
    needed += offsets[count] - offsets[0]
    if needed > len(out):
        return -needed
    scratch = np.empty(1, dtype=np.float64)
    p = mw.put_bytes(out, 0, head, 0, len(head))
    p = mw.put_int(out, p, tick)
    p = mw.put_bytes(out, p, time_key, 0, len(time_key))
    p = mw.put_float(out, p, time, scratch, big)
    p = mw.put_bytes(out, p, middle, 0, len(middle))
    p = mw.put_array(out, p, count)
    for k in range(count):
        p = mw.put_bin_header(out, p, offsets[k + 1] - offsets[k])
        p = mw.put_bytes(out, p, frames, offsets[k], offsets[k + 1])
    return mw.put_bytes(out, p, tail, 0, len(tail))


class FrameBuffer:
    """Where the encoder writes a tick's frames, kept from tick to tick: it grows to the
    largest tick's frames (robots seeing more robots make longer frames). ``size``,
    ``tick`` and ``time``: the bytes of the frames written last and the tick they are
    of, which :meth:`frames` and :meth:`batch` give."""

    def __init__(self, robots: int, size: int = 4096) -> None:
        self.buf = np.empty(size, dtype=np.uint8)
        self.offsets = np.empty(robots + 1, dtype=np.int64)
        self.layout_offsets = np.empty(robots + 1, dtype=np.int64)
        self.no_layouts = np.empty(0, dtype=np.int64)
        self.size = -1  # nothing written yet
        self.tick = 0
        self.time = 0.0
        self._batch = np.empty(size, dtype=np.uint8)
        self.laid_out: np.ndarray | None = None  # the layouts written last, if asked for

    def grow(self, size: int) -> None:
        self.buf = np.empty(max(size, 2 * len(self.buf)), dtype=np.uint8)

    def frames(self) -> list[bytes]:
        """Each robot's frame written last, as bytes."""
        return _split(self.buf, self.offsets, self.size)

    def layouts(self) -> tuple[np.ndarray, np.ndarray]:
        """The layouts written last, all robots' in one new array, and their bounds in it
        (a robot's from ``bounds[i]`` to ``bounds[i + 1]``; a copy, the buffer's own are
        written again at the next tick)."""
        assert self.laid_out is not None, "no layouts written with the last frames"
        return self.laid_out, self.layout_offsets.copy()

    def batch(self, layout: BatchLayout) -> bytes:
        """The frames written last in one sense batch: the bytes of ``SenseBatch(tick,
        time, robots, tuple(self.frames())).encode()``, in one compiled pass."""
        assert self.size >= 0, "no frames written yet"
        size = -1
        while size < 0:
            size = _write_batch(
                self.buf,
                self.offsets,
                layout.head,
                layout.time_key,
                layout.middle,
                layout.tail,
                self.tick,
                self.time,
                _BIG_ENDIAN,
                self._batch,
            )
            if size < 0:
                self._batch = np.empty(max(-size, 2 * len(self._batch)), dtype=np.uint8)
        return self._batch[:size].tobytes()


class SenseCall:
    """:func:`_sense_and_encode` for one world: its arguments made once, but for the tick,
    the time and the buffer's arrays, from the engine's arrays and constants, the same
    objects at every tick (``objects``: the ones given, which the engine checks), and the
    compiled function of their types, called directly (:func:`swarm.jit.entry_point`).

    ``sensing`` is ``Engine._sensors()`` (the sensors' fixed inputs, and the task area);
    ``readings`` are the motor, levels, refilling and actuator arrays, all C-contiguous;
    ``counts`` (N, 3) int64 each robot's steps alive, steps worked and deaths, which
    ``scales`` (dt, points per step) turn into its lifetime and points."""

    def __init__(
        self,
        layout: FrameLayout,
        sensing: tuple,
        pos: np.ndarray,
        yaw: np.ndarray,
        readings: tuple[np.ndarray, ...],
        counts: np.ndarray,
        scales: tuple[float, float],
    ) -> None:
        self.objects = (sensing, pos, yaw, *readings, counts)  # what the arguments are of
        self.head = (pos, yaw, *sensing, layout.header, layout.resources, layout.marker_heads)
        self.head += (layout.marker_starts, layout.robot_head)
        self.middle = (*readings, counts, *scales, _BIG_ENDIAN)
        self.marker_codes = layout.marker_codes
        self._run: Any = None  # the compiled function, found at the first call

    def __call__(
        self, tick: int, time: float, out: FrameBuffer, layouts: bool
    ) -> tuple[int, np.ndarray]:
        views = out.layout_offsets if layouts else out.no_layouts
        args = (*self.head, int(tick), float(time), *self.middle, out.buf, out.offsets)
        args += (self.marker_codes, views)
        run = self._run
        if run is None:
            run = self._run = entry_point(_sense_and_encode, args)
        return run(*args)


def sense_and_encode_frames(
    call: SenseCall,
    tick: int,
    time: float,
    out: FrameBuffer,
    layouts: bool = False,
    split: bool = True,
) -> tuple[list[bytes], list[np.ndarray]]:
    """Every robot's encoded frame, its sensors read in the same compiled call: the
    frames of :meth:`Engine.sense_arrays`' readings, with one call instead of four.

    With ``layouts``, also each frame in the layout an agent reads it into
    (:mod:`swarm.frame_layout`), for in-process samples to carry; new arrays at every
    call, as an agent keeps its last frame.

    Without ``split``, the frames stay in ``out`` (:meth:`FrameBuffer.frames`,
    :meth:`FrameBuffer.batch`, and with ``layouts`` :meth:`FrameBuffer.layouts`) and none
    is returned."""
    size, flat = call(tick, time, out, layouts)
    while size < 0:  # read again into more room: the same, a pure function of the state
        out.grow(-size)
        size, flat = call(tick, time, out, layouts)
    out.size, out.tick, out.time = size, tick, time
    out.laid_out = flat if layouts else None
    if not split:
        return [], []
    frames = out.frames()
    if not layouts:
        return frames, []
    bounds = out.layout_offsets.tolist()
    return frames, [flat[bounds[k] : bounds[k + 1]] for k in range(len(bounds) - 1)]


def _split(buf: np.ndarray, offsets: np.ndarray, size: int) -> list[bytes]:
    data = buf[:size].tobytes()
    bounds = offsets.tolist()
    return [data[bounds[k] : bounds[k + 1]] for k in range(len(bounds) - 1)]


_warm = False


def warm_up() -> None:
    """Compile the encoder (or load it from numba's cache) now, once per process, so
    that a world's first tick does not pay for it. The argument types are the Engine's."""
    global _warm
    if _warm:
        return
    layout = FrameLayout([("task", 1)])
    sensing = (
        np.array([[0.22, 0.0, 0.0], [0.0, 0.19, 1.5]]),
        np.zeros(0),
        np.array([[[0.0, 0.0], [50.0, 0.0]], [[50.0, 0.0], [50.0, 40.0]]]),
        np.array([[0.0, 3.0]]),
        *(0.44, 0.38, 0.0, 5.0, 5.5, 8.0, 3.2),
        np.array([5.0, 5.0]),
        1.0,
    )
    two = np.zeros((2, 2))
    no = np.zeros(2, dtype=bool)
    readings = (two, two + 0.5, np.zeros((2, 2), dtype=bool), no)
    pos, yaw = np.array([[1.0, 1.0], [1.5, 1.2]]), np.zeros(2)
    counts = np.zeros((2, 3), dtype=np.int64)
    out = FrameBuffer(2, 16)  # too small: the call that grows it is compiled too
    call = SenseCall(layout, sensing, pos, yaw, readings, counts, (0.1, 0.1))
    for layouts in (False, True):
        sense_and_encode_frames(call, 0, 0.0, out, layouts)
    out.batch(BatchLayout(["r0", "r1"]))
    _warm = True

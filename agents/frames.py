"""What an agent reads of a sense frame: :class:`FrameView`, from the frame's bytes.

An agent answers a frame every tick, and building the :class:`~swarm.messages.SenseFrame`
objects cost most of its tick. A view holds the numbers the agent reads as attributes,
and the sonar ranges and detections in one float64 array that the compiled behaviours
read as it is (the layout of :mod:`swarm.frame_layout`). :func:`read_frame` fills it
from the bytes in one compiled pass; a frame that the pass does not read (another
encoder's forms) or that is invalid goes through :func:`swarm.messages.decode`, which
gives the same view or the precise :class:`~swarm.messages.MessageError`.
:class:`BatchReader` does the same for a host's robots' frames in a sense batch.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from agents import frame_kernels as fk
from swarm.carried import LaidOutBatch
from swarm.frame_layout import frame_array
from swarm.messages import SCHEMA_VERSION, MessageError, SenseBatch, SenseFrame, decode


class FrameView:
    """One robot's sense frame, as the agent reads it."""

    __slots__ = (
        "tick",
        "time",
        "x",
        "y",
        "levels",
        "refilling",
        "in_area",
        "working",
        "points",
        "lifetime",
        "deaths",
        "sonar_count",
        "detection_count",
        "data",
    )

    def __init__(self, data: np.ndarray, tick: int | None = None, deaths: int | None = None):
        """``data``: the kernels' layout; ``tick`` and ``deaths`` where they are integers
        too large for it (a frame that came the slow way)."""
        head = data[: fk.HEAD].tolist()
        (t, time, x, y, _, _, _, r, b, fill_r, fill_b, in_area, working, points, lifetime, dead) = (
            head[: fk.SONARS]
        )
        sonars, detections = head[fk.SONARS :]
        self.tick = int(t) if tick is None else tick
        self.time = time
        self.x = x
        self.y = y
        self.levels = (r, b)
        self.refilling = (fill_r != 0.0, fill_b != 0.0)
        self.in_area = in_area != 0.0
        self.working = working != 0.0
        self.points = points
        self.lifetime = lifetime
        self.deaths = int(dead) if deaths is None else deaths
        self.sonar_count = int(sonars)
        self.detection_count = int(detections)
        self.data = data

    @property
    def ranges(self) -> np.ndarray:
        return self.data[fk.HEAD : fk.HEAD + self.sonar_count]

    @property
    def detections(self) -> np.ndarray:
        """(count, 3): each detection's kind code, range and bearing."""
        start = fk.HEAD + self.sonar_count
        end = start + fk.DETECTION_WIDTH * self.detection_count
        return self.data[start:end].reshape(-1, fk.DETECTION_WIDTH)


def view_of(frame: SenseFrame) -> FrameView:
    """The view of a decoded frame."""
    return FrameView(frame_array(frame), frame.tick, frame.deaths)


FAST_MAX_BYTES = 1 << 16  # a frame of the paper's world is about 400 bytes


def read_frame(payload: bytes) -> FrameView:
    """The view of an encoded sense frame; MessageError if it is not a valid one.

    Payloads beyond FAST_MAX_BYTES go the slow way: the fast path's array is eight bytes
    per payload byte, which a flood of huge samples must not be able to claim."""
    if type(payload) is not bytes:
        payload = bytes(payload)
    if len(payload) <= FAST_MAX_BYTES:
        data = np.empty(fk.HEAD + len(payload))  # fk.output_size, inline (the kernel checks)
        if fk.read_sense_frame(payload, data, SCHEMA_VERSION) == fk.READ:
            return FrameView(data)
    return view_of(decode(SenseFrame, payload))  # the precise error, or another encoder's


_BATCH_CAPACITY = 4096  # swarm.messages._MAX_ITEMS: no valid batch holds more robots


class BatchReader:
    """Reads the frames of a host's robots from encoded sense batches, and keeps the
    arrays it needs for that from one batch to the next.

    Compiled passes index a batch, find the host's robots in it and read their frames,
    instead of decoding the batch into a SenseBatch and then each frame on its own. A
    batch in another encoder's form goes through :func:`~swarm.messages.decode`, as does
    any frame the pass does not read (which gives its precise error); no frame of a valid
    batch is beyond FAST_MAX_BYTES (MAX_BLOB)."""

    def __init__(self, robots: Sequence[str]) -> None:
        self.robots = tuple(robots)
        self._wanted = set(self.robots)
        encoded = [name.encode() for name in self.robots]
        self._names_bytes = b"".join(encoded)
        self._names_at = np.cumsum([0, *map(len, encoded)], dtype=np.int64)
        self._names = np.empty((_BATCH_CAPACITY, 2), dtype=np.int64)
        self._frames = np.empty((_BATCH_CAPACITY, 2), dtype=np.int64)
        self._matches = np.empty((_BATCH_CAPACITY, 5), dtype=np.int64)
        # A laid-out batch's robots, as of the last one (a simulator sends the same tuple
        # at every tick), and where the host's robots are in it: (j, k) rows.
        self._laid_out_robots: tuple[str, ...] | None = None
        self._places = np.empty((0, 2), dtype=np.int64)

    def read(self, payload: bytes) -> list[tuple[str, FrameView | MessageError]]:
        """The frames of the host's robots in the batch, in its order: each as its view,
        or as the MessageError that reading it alone gives (the others still count);
        MessageError if the batch itself is not a valid one."""
        if type(payload) is not bytes:
            payload = bytes(payload)
        read = self._read_compiled(payload)
        if read is None:
            batch = decode(SenseBatch, payload)
            return [
                (name, _read_or_error(frame))
                for name, frame in zip(batch.robots, batch.frames)
                if name in self._wanted
            ]
        out, rows, every = read
        matches, frames = self._matches, self._frames
        robots = self.robots
        if out is None:
            # A robot twice: one frame at a time, as read_frame bounds its array, not
            # eight bytes for every byte of a batch that lists a robot thousands of times.
            return [
                (robots[j], _read_or_error(payload[frames[k, 0] : frames[k, 1]]))
                for j, _, _, _, k in matches[:rows].tolist()
            ]
        if every:
            return self.views(out, matches[:rows])
        views: list[tuple[str, FrameView | MessageError]] = []
        for j, at, size, frame_status, k in matches[:rows].tolist():
            if frame_status == fk.READ:
                views.append((robots[j], FrameView(out[at : at + size])))
            else:
                start, end = frames[k]
                views.append((robots[j], _read_or_error(payload[start:end])))
        return views

    def read_all(self, payload: bytes) -> tuple[np.ndarray, np.ndarray] | None:
        """The compiled pass's frames when it read every frame of the batch that is one of
        the host's robots, each once: (``out``, the rows of ``matches``: each robot's index
        in ``robots``, its frame's start in ``out``, its size, ...); :meth:`views` makes
        them views. None when the batch must go through :meth:`read` (another encoder's
        form, an invalid batch or frame, a robot twice); reading it again costs that
        rare batch only its index. The rows are the reader's: read them before the next
        batch."""
        if type(payload) is not bytes:
            payload = bytes(payload)
        read = self._read_compiled(payload)
        if read is None or read[0] is None or not read[2]:
            return None
        return read[0], self._matches[: read[1]]  # valid until the next batch is read

    def laid_out(self, batch: LaidOutBatch) -> tuple[np.ndarray, np.ndarray]:
        """What :meth:`read_all` gives, for a batch carried in process with its frames
        laid out already: (its data, the rows of the host's robots in it). A robot listed
        twice has a row for each; the first one's frame is its frame of the tick."""
        robots = batch.robots
        if robots is not self._laid_out_robots:
            index = {name: j for j, name in enumerate(self.robots)}
            places = [(index[name], k) for k, name in enumerate(robots) if name in index]
            self._places = np.array(places, dtype=np.int64).reshape(-1, 2)
            self._laid_out_robots = robots
        rows = len(self._places)
        if rows > len(self._matches):  # only a batch that lists robots many times
            self._matches = np.empty((rows, 5), dtype=np.int64)
        fk.match_laid_out(self._places, batch.bounds, self._matches)
        return batch.data, self._matches[:rows]

    def views(
        self, out: np.ndarray, matches: np.ndarray
    ) -> list[tuple[str, FrameView | MessageError]]:
        """The views of frames that the compiled pass read (:meth:`read_all`)."""
        robots = self.robots
        return [
            (robots[j], FrameView(out[at : at + size])) for j, at, size, _, _ in matches.tolist()
        ]

    def kernel_args(self) -> tuple[Any, ...]:
        """What the compiled passes read a batch with: the arrays that its index goes to,
        the schema's version, the host's robots' names and the rows' array (which a laid
        out batch of many repeated robots may replace)."""
        names, frames = self._names, self._frames
        return (names, frames, SCHEMA_VERSION, self._names_bytes, self._names_at, self._matches)

    def _read_compiled(self, payload: bytes) -> tuple[np.ndarray | None, int, bool] | None:
        """Index the batch and read the host's frames in compiled passes: (``out``, the
        matched rows, whether every one was read); ``out`` None for a robot listed twice
        (nothing read); None when the batch is not in a form that the passes read."""
        names, frames = self._names, self._frames
        status, _, _, count = fk.index_sense_batch(payload, names, frames, SCHEMA_VERSION)
        if status != fk.READ:
            return None
        matches = self._matches
        rows, floats = fk.match_wanted(
            payload, names, count, self._names_bytes, self._names_at, frames, matches
        )
        if rows > len(self.robots):
            return None, rows, False
        out = np.empty(floats)  # new at every batch: the views outlive the tick
        read = fk.read_matched_frames(payload, frames, matches, rows, out, SCHEMA_VERSION)
        return out, rows, read == rows


def _read_or_error(payload: bytes) -> FrameView | MessageError:
    try:
        return read_frame(payload)
    except MessageError as exc:
        return exc

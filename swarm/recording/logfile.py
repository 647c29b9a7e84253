"""The session log: length-prefixed, checksummed frames, append-only.

    file   := MAGIC frame*
    frame  := length (u32 LE) crc32(body) (u32 LE) body
    body   := msgpack map: {"type": "header", ...} first, then {"type": "sample", ...}

A writer flushes to the operating system at least once a second, so a SIGKILL of the
recorder loses at most the last second. A reader checks every frame: a torn last frame
(the recorder died mid-write), bytes appended after the last frame, or a corrupted frame
in the middle are reported as :class:`LogIssue` and skipped; the frames after a corrupted
one are found again by scanning for the next frame whose checksum holds.
"""

from __future__ import annotations

import struct
import time
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import msgpack

from swarm.files import make_folder

MAGIC = b"ZSWLOG\x00\x01"
FORMAT_VERSION = 1
_PREFIX = struct.Struct("<II")
MAX_FRAME = 64 * 1024 * 1024
FLUSH_PERIOD_S = 0.5


class LogError(ValueError):
    """A file that is not a session log, or cannot be read at all."""


@dataclass(frozen=True)
class Sample:
    key: str
    sim_time: float | None  # simulated time the sample speaks of, when it says
    wall: float  # time.time() when the recorder received it
    kind: str  # "put" or "delete"
    payload: bytes


@dataclass(frozen=True)
class LogIssue:
    offset: int
    what: str  # "torn last frame", "garbage at the end", "corrupted frame"
    skipped_bytes: int


@dataclass
class LogReader:
    """Reads a log; ``issues`` fills in as :meth:`samples` goes through the file."""

    path: Path
    header: dict[str, Any]
    issues: list[LogIssue] = field(default_factory=list)
    _data: bytes = b""

    @classmethod
    def open(cls, path: str | Path) -> LogReader:
        p = Path(path)
        if not p.is_file():
            raise LogError(f"no log file {str(p)!r}")
        data = p.read_bytes()
        if not data.startswith(MAGIC):
            raise LogError(f"{p} is not a zenoh-swarm session log (bad magic)")
        reader = cls(p, {}, [], data)
        first = next(reader._frames(), None)
        if first is None or first[1].get("type") != "header":
            raise LogError(f"{p} has no header frame")
        reader.header = first[1]
        reader.issues = []
        return reader

    def _frames(self) -> Iterator[tuple[int, dict[str, Any]]]:
        data = self._data
        pos, end = len(MAGIC), len(data)
        while pos < end:
            frame = _frame_at(data, pos)
            if frame is not None:
                yield pos, frame[1]
                pos = frame[0]
                continue
            nxt = _next_frame(data, pos + 1)
            if nxt is None:
                what = "torn last frame" if _torn(data, pos) else "garbage at the end"
                self.issues.append(LogIssue(pos, what, end - pos))
                return
            self.issues.append(LogIssue(pos, "corrupted frame", nxt - pos))
            pos = nxt

    def samples(self) -> Iterator[Sample]:
        for _, body in self._frames():
            if body.get("type") != "sample":
                continue
            try:
                yield Sample(
                    str(body["key"]),
                    body.get("sim_time"),
                    float(body["wall"]),
                    str(body.get("kind", "put")),
                    bytes(body["payload"]),
                )
            except (KeyError, TypeError, ValueError):
                continue


def _frame_at(data: bytes, pos: int) -> tuple[int, dict[str, Any]] | None:
    """(next position, body) when a whole, valid frame starts at ``pos``."""
    if pos + _PREFIX.size > len(data):
        return None
    length, crc = _PREFIX.unpack_from(data, pos)
    start = pos + _PREFIX.size
    if length > MAX_FRAME or start + length > len(data):
        return None
    raw = data[start : start + length]
    if zlib.crc32(raw) != crc:
        return None
    try:
        body = msgpack.unpackb(raw, raw=False)
    except Exception:
        return None
    if not isinstance(body, dict):
        return None
    return start + length, body


def _torn(data: bytes, pos: int) -> bool:
    """The bytes at ``pos`` look like the start of a frame that the end of file cut."""
    if pos + _PREFIX.size > len(data):
        return True
    length = _PREFIX.unpack_from(data, pos)[0]
    return length <= MAX_FRAME and pos + _PREFIX.size + length > len(data)


def _next_frame(data: bytes, pos: int) -> int | None:
    for p in range(pos, len(data) - _PREFIX.size + 1):
        if _frame_at(data, p) is not None:
            return p
    return None


class LogWriter:
    """Appends frames; flushes at least every FLUSH_PERIOD_S (call :meth:`tick` often)."""

    def __init__(self, path: str | Path, header: dict[str, Any]) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise LogError(f"{self.path} exists; the recorder never overwrites a log")
        make_folder(self.path.parent, LogError, "the log")
        try:
            self._fh: BinaryIO = self.path.open("wb")
        except OSError as exc:
            raise LogError(f"cannot write the log {self.path}: {exc.strerror or exc}") from None
        self._fh.write(MAGIC)
        self._last_flush = time.monotonic()
        self.frames = 0
        self._write({"type": "header", "format": FORMAT_VERSION, **header})
        self.flush()

    def _write(self, body: dict[str, Any]) -> None:
        raw = msgpack.packb(body, use_bin_type=True)
        self._fh.write(_PREFIX.pack(len(raw), zlib.crc32(raw)) + raw)
        self.frames += 1

    def write_sample(self, sample: Sample) -> None:
        self._write(
            {
                "type": "sample",
                "key": sample.key,
                "sim_time": sample.sim_time,
                "wall": sample.wall,
                "kind": sample.kind,
                "payload": sample.payload,
            }
        )
        self.tick()

    def tick(self) -> None:
        if time.monotonic() - self._last_flush >= FLUSH_PERIOD_S:
            self.flush()

    def flush(self) -> None:
        self._fh.flush()
        self._last_flush = time.monotonic()

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.flush()
            self._fh.close()

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

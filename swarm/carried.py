"""What an in-process sample carries beside its bytes: the object its payload decodes to.

In process, publisher and subscriber share the interpreter, so decoding a payload only
rebuilds an object that the publisher already had. :meth:`Publisher.put_with` hands that
object along (:attr:`swarm.transport.Inbound.carried`), as ROS 2's intra-process
communication hands a message's pointer: the subscriber takes it instead of decoding.
Over Zenoh only the bytes travel and ``carried`` is None, so every subscriber still reads
bytes first-hand and checks them.

What is carried: a Message for a message's payload; a :class:`DecodedStatusBatch` for a
status batch; for a sense frame, the frame in the layout that an agent reads it into
(:mod:`swarm.frame_layout`), which the simulator's encoder writes beside the bytes; and
for a sense batch, every robot's frame in that layout (:class:`LaidOutBatch`); and for a
host's command batch, its numbers in arrays (:class:`LaidOutCommands`).

A subscriber whose inbox takes a tag's carried objects (``Inbox(carried=...)``) may get
no bytes at all in process: :meth:`Publisher.put_carried` makes them only if another
subscriber reads them, or to check them.

The contract is the publisher's: the carried object is exactly what the payload decodes
to, the types of its fields included, and nobody changes it after the put (messages are
values). :func:`check_carried` tests that; an in-process network checks every carried
object with it when ``SWARM_INPROC_VERIFY`` is set, which the tests that compare the
transports' results do (tests/test_integration_transports.py).
"""

from __future__ import annotations

from dataclasses import fields
from typing import Any, NamedTuple

import numpy as np

from swarm.frame_layout import frame_array
from swarm.messages import (
    CommandBatch,
    Message,
    MessageError,
    RobotStatus,
    SenseBatch,
    SenseFrame,
    StatusBatch,
    decode,
)


class DecodedStatusBatch(NamedTuple):
    """A :class:`~swarm.messages.StatusBatch` with its statuses decoded."""

    tick: int
    time: float
    robots: tuple[str, ...]
    statuses: tuple[RobotStatus, ...]


class LaidOutBatch(NamedTuple):
    """A :class:`~swarm.messages.SenseBatch` with its frames in the agents' layout: robot
    ``robots[i]``'s is ``data[bounds[i] : bounds[i + 1]]``. A host reads its robots' rows
    of it as they are (agents.frames.BatchReader.laid_out), as a batch reader would
    have read them from the bytes."""

    tick: int
    time: float
    robots: tuple[str, ...]
    data: np.ndarray  # float64, every robot's layout one after the other
    bounds: np.ndarray  # int64, len(robots) + 1


class LaidOutCommands(NamedTuple):
    """A :class:`~swarm.messages.CommandBatch` with its numbers in arrays, as a batched
    host has them: robot ``robots[k]``'s (v, w) is ``values[k]`` and its task code
    ``tasks[k]``. The simulator applies them as they are (simulator.command_batches)."""

    tick: int
    robots: tuple[str, ...]
    values: np.ndarray  # float64 (N, 2), C-contiguous
    tasks: np.ndarray  # int64 (N,)

    def batch(self) -> CommandBatch:
        return CommandBatch(
            self.tick,
            self.robots,
            tuple(self.values[:, 0].tolist()),
            tuple(self.values[:, 1].tolist()),
            tuple(self.tasks.tolist()),
        )

    def encode(self) -> bytes:
        """The bytes of :meth:`batch`, for whoever reads bytes (and for a resend)."""
        return self.batch().encode()


class CarriedMismatch(AssertionError):
    """A carried object that is not what its payload decodes to: a publisher's bug."""


def check_carried(payload: bytes, carried: Any) -> None:
    """Raise :class:`CarriedMismatch` unless ``carried`` is what ``payload`` decodes to."""
    try:
        _check(payload, carried)
    except MessageError as exc:
        raise CarriedMismatch(f"the payload of a carried {type(carried).__name__}: {exc}") from None


def _check(payload: bytes, carried: Any) -> None:
    if isinstance(carried, DecodedStatusBatch):
        batch = decode(StatusBatch, payload)
        _same(batch.tick, carried.tick, "status_batch.tick")
        _same(batch.time, carried.time, "status_batch.time")
        _same(batch.robots, carried.robots, "status_batch.robots")
        if len(batch.statuses) != len(carried.statuses):
            raise CarriedMismatch("status_batch: a different number of statuses")
        for encoded, status in zip(batch.statuses, carried.statuses):
            _same(decode(RobotStatus, encoded), status, "status_batch.statuses")
    elif isinstance(carried, LaidOutBatch):
        batch = decode(SenseBatch, payload)
        _same(batch.tick, carried.tick, "sense_batch.tick")
        _same(batch.time, carried.time, "sense_batch.time")
        _same(batch.robots, carried.robots, "sense_batch.robots")
        bounds = carried.bounds
        if bounds.dtype != np.int64 or bounds.shape != (len(batch.frames) + 1,):
            raise CarriedMismatch(f"sense_batch: bounds of {bounds.dtype} {bounds.shape}")
        for k, frame in enumerate(batch.frames):
            _same_layout(frame, carried.data[bounds[k] : bounds[k + 1]], f"sense_batch[{k}]")
        if bounds[-1] != len(carried.data):
            raise CarriedMismatch("sense_batch: data beyond the last frame's layout")
    elif isinstance(carried, LaidOutCommands):
        values, tasks = carried.values, carried.tasks
        if values.dtype != np.float64 or values.shape != (len(carried.robots), 2):
            raise CarriedMismatch(f"cmd_batch: values of {values.dtype} {values.shape}")
        if (
            not values.flags.c_contiguous
            or tasks.dtype != np.int64
            or tasks.shape != (len(values),)
        ):
            raise CarriedMismatch(f"cmd_batch: values or tasks ({tasks.dtype}) not as laid out")
        _same(decode(CommandBatch, payload), carried.batch(), "cmd_batch")
    elif isinstance(carried, np.ndarray):
        _same_layout(payload, carried, "sense")
    elif isinstance(carried, Message):
        _same(decode(type(carried), payload), carried, carried.KIND)
    else:
        raise CarriedMismatch(f"{type(carried).__name__} is not a kind that can be carried")


def _same_layout(payload: bytes, carried: np.ndarray, path: str) -> None:
    """``carried`` is the layout of the sense frame ``payload``, bit for bit."""
    expected = frame_array(decode(SenseFrame, payload))
    if carried.dtype != expected.dtype or carried.shape != expected.shape:
        raise CarriedMismatch(
            f"{path}: a layout of {carried.dtype} {carried.shape} carried, "
            f"{expected.dtype} {expected.shape} decoded"
        )
    if carried.tobytes() != expected.tobytes():
        raise CarriedMismatch(f"{path}: the layout carried differs from the frame decoded")


def _same(decoded: Any, carried: Any, path: str) -> None:
    """Equal, and of the same types all the way down (an np.float64 is not a float)."""
    if type(decoded) is not type(carried):
        raise CarriedMismatch(
            f"{path}: {type(carried).__name__} carried, {type(decoded).__name__} decoded"
        )
    if isinstance(decoded, Message):
        for f in fields(decoded):
            _same(getattr(decoded, f.name), getattr(carried, f.name), f"{path}.{f.name}")
    elif isinstance(decoded, tuple):
        if len(decoded) != len(carried):
            raise CarriedMismatch(f"{path}: {len(carried)} items carried, {len(decoded)} decoded")
        for k, (a, b) in enumerate(zip(decoded, carried)):
            _same(a, b, f"{path}[{k}]")
    elif not (decoded == carried or (decoded != decoded and carried != carried)):
        raise CarriedMismatch(f"{path}: {carried!r} carried, {decoded!r} decoded")

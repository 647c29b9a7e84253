"""A host's command batch read from its msgpack bytes and applied to the engine's arrays
in one compiled pass (numba), instead of decoding it into a CommandBatch and applying its
entries one by one in Python.

The pass reads the form that ``CommandBatch(...).encode()`` writes (a map of its fields
in their order, then ``_v`` and ``_t``) and checks what :func:`swarm.messages.decode`
checks. It applies nothing unless the whole batch is read: for a batch in another
encoder's form, an invalid one, or one that names a robot not in this world, it gives up
and the caller decodes the batch the slow way, which applies the same commands or drops
the batch (or the unknown robot's entry) with the precise reason.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import partial

import numpy as np

from swarm import frame_layout
from swarm import msgpack_kernels as mk
from swarm.carried import LaidOutCommands
from swarm.jit import compiled
from swarm.messages import SCHEMA_VERSION, CommandBatch

_kernel = partial(compiled, depends_on=(frame_layout, mk))  # their readers compile in

CAPACITY = mk.MAX_ITEMS  # entries: no valid batch holds more


@_kernel
def _row_of(buf: bytes, start: int, end: int, names: np.ndarray, at: np.ndarray, guess: int) -> int:
    """The world's row of the robot named by ``buf[start:end]``, looked for from
    ``guess`` on (a host lists its robots in the world's order); -1 if none."""
    robots = len(at) - 1
    size = end - start
    for k in range(robots):
        i = (guess + k) % robots
        if at[i + 1] - at[i] != size:
            continue
        same = True
        for j in range(size):
            if buf[start + j] != names[at[i] + j]:
                same = False
                break
        if same:
            return i
    return -1


@_kernel
def _column(buf: bytes, p: int, key: bytes, count: int) -> int:
    """The position of the first item of the field ``key`` at ``p``, an array of
    ``count`` items; -1 if it is not that."""
    p = mk.map_key(buf, p, key)
    if p < 0:
        return -1
    items, p = mk.array_header(buf, p)
    return p if items == count else -1


@_kernel
def _read(
    buf: bytes,
    names: np.ndarray,
    at: np.ndarray,
    schema_version: int,
    rows: np.ndarray,
    values: np.ndarray,
    tasks: np.ndarray,
) -> tuple[int, int, int]:
    """(status, tick, entries) of a batch's bytes, each entry's row, (v, w) and task code
    in ``rows``, ``values`` and ``tasks``; NOT_READ unless the whole batch is read and
    every robot in it is one of ``names``."""
    if len(buf) < 1 or buf[0] != 0x87:  # a map of the five fields, _v and _t
        return mk.NOT_READ, 0, 0
    p = mk.map_key(buf, 1, b"tick")
    if p < 0:
        return mk.NOT_READ, 0, 0
    status, tick, p = mk.integer(buf, p)
    if status != mk.READ:
        return mk.NOT_READ, 0, 0
    p = mk.map_key(buf, p, b"robots")
    if p < 0:
        return mk.NOT_READ, 0, 0
    count, p = mk.array_header(buf, p)
    if count < 0 or count > len(rows):
        return mk.NOT_READ, 0, 0
    guess = 0
    for k in range(count):
        status, start, end = mk.string(buf, p)
        if status != mk.READ:
            return mk.NOT_READ, 0, 0
        row = _row_of(buf, start, end, names, at, guess)
        if row < 0:
            return mk.NOT_READ, 0, 0
        rows[k] = row
        guess = row + 1
        p = end
    for column in range(2):
        p = _column(buf, p, b"v" if column == 0 else b"w", count)
        if p < 0:
            return mk.NOT_READ, 0, 0
        for k in range(count):
            status, x, p = mk.number(buf, p)
            if status != mk.READ:
                return mk.NOT_READ, 0, 0
            values[k, column] = x
    p = _column(buf, p, b"task", count)
    if p < 0:
        return mk.NOT_READ, 0, 0
    for k in range(count):
        status, code, p = mk.integer(buf, p)
        if status != mk.READ or code < -1 or code > 1:
            return mk.NOT_READ, 0, 0
        tasks[k] = code
    p = mk.map_key(buf, p, b"_v")
    if p < 0:
        return mk.NOT_READ, 0, 0
    status, version, p = mk.integer(buf, p)
    if status != mk.READ or version != schema_version:
        return mk.NOT_READ, 0, 0
    p = mk.map_key(buf, p, b"_t")
    if p < 0:
        return mk.NOT_READ, 0, 0
    status, start, end = mk.string(buf, p)
    if status != mk.READ or not mk.equals(buf, start, end, b"cmd_batch") or end != len(buf):
        return mk.NOT_READ, 0, 0
    return mk.READ, tick, count


@_kernel
def _clip(x: float, limit: float) -> float:
    """``min(max(x, -limit), limit)``, as Python gives it (the same float, signed zeros too)."""
    x = -limit if -limit > x else x
    return limit if limit < x else x


@_kernel
def read_and_apply(
    buf: bytes,
    names: np.ndarray,
    at: np.ndarray,
    schema_version: int,
    scratch: tuple[np.ndarray, np.ndarray, np.ndarray],
    target: np.ndarray,
    last_command: np.ndarray,
    actuator: np.ndarray,
    now: float,
    max_v: float,
    max_w: float,
) -> tuple[int, int, int, int]:
    """(status, tick, entries, actuators set) of a batch read (see :func:`_read`) and, if
    READ, applied in its order as ``Engine.set_actuator`` and ``Engine.command`` apply
    each entry; the rows are ``scratch[0][:entries]``."""
    rows, values, tasks = scratch
    status, tick, count = _read(buf, names, at, schema_version, rows, values, tasks)
    if status != mk.READ:
        return status, 0, 0, 0
    set_actuators = apply_entries(
        rows, values, tasks, count, target, last_command, actuator, now, max_v, max_w
    )
    return status, tick, count, set_actuators


@_kernel
def apply_entries(
    rows: np.ndarray,
    values: np.ndarray,
    tasks: np.ndarray,
    count: int,
    target: np.ndarray,
    last_command: np.ndarray,
    actuator: np.ndarray,
    now: float,
    max_v: float,
    max_w: float,
) -> int:
    """A batch's first ``count`` entries (robot ``rows[k]``: (v, w) ``values[k]``, task
    code ``tasks[k]``) applied in their order as ``Engine.set_actuator`` and
    ``Engine.command`` apply each; how many set an actuator."""
    set_actuators = 0
    for k in range(count):
        i = rows[k]
        if tasks[k] >= 0:
            actuator[i] = tasks[k] == 1
            set_actuators += 1
        target[i, 0] = _clip(values[k, 0], max_v)
        target[i, 1] = _clip(values[k, 1], max_w)
        last_command[i] = now
    return set_actuators


class CommandBatchReader:
    """The robot names of a world, laid out for :func:`read_and_apply`, and the arrays it
    reads a batch into, kept from one batch to the next."""

    def __init__(self, robots: Sequence[str]) -> None:
        self.robots = tuple(robots)
        # The robots of the last laid-out batch (a host sends the same tuple every tick)
        # and their rows in this world.
        self._laid_out_robots: tuple[str, ...] | None = None
        self._laid_out_rows = np.empty(0, dtype=np.int64)
        self._laid_out_list: list[int] = []
        encoded = [name.encode() for name in robots]
        self.names = np.frombuffer(b"".join(encoded) or b"\0", dtype=np.uint8)
        self.at = np.cumsum([0, *map(len, encoded)]).astype(np.int64)
        self.scratch = (
            np.empty(CAPACITY, dtype=np.int64),
            np.empty((CAPACITY, 2)),
            np.empty(CAPACITY, dtype=np.int64),
        )

    def apply(
        self,
        payload: bytes,
        target: np.ndarray,
        last_command: np.ndarray,
        actuator: np.ndarray,
        now: float,
        limits: tuple[float, float],
    ) -> tuple[int, list[int], int] | None:
        """(tick, rows, actuators set) of a batch read and applied (:func:`read_and_apply`);
        None if the pass does not read it, and nothing is applied."""
        if type(payload) is not bytes:
            return None
        status, tick, count, set_actuators = read_and_apply(
            payload,
            self.names,
            self.at,
            SCHEMA_VERSION,
            self.scratch,
            target,
            last_command,
            actuator,
            now,
            *limits,
        )
        if status != mk.READ:
            return None
        return tick, self.scratch[0][:count].tolist(), set_actuators

    def apply_laid_out(
        self,
        commands: LaidOutCommands,
        target: np.ndarray,
        last_command: np.ndarray,
        actuator: np.ndarray,
        now: float,
        limits: tuple[float, float],
    ) -> tuple[int, list[int], int] | None:
        """:meth:`apply` of a batch carried in process with its numbers in arrays; None
        if it names a robot not in this world, and nothing is applied."""
        robots = commands.robots
        if robots is not self._laid_out_robots:
            index = {name: i for i, name in enumerate(self.robots)}
            if any(name not in index for name in robots):
                return None
            self._laid_out_rows = np.array([index[n] for n in robots], dtype=np.int64)
            self._laid_out_list = self._laid_out_rows.tolist()
            self._laid_out_robots = robots
        rows = self._laid_out_rows
        set_actuators = apply_entries(
            rows,
            commands.values,
            commands.tasks,
            len(rows),
            target,
            last_command,
            actuator,
            now,
            *limits,
        )
        return commands.tick, self._laid_out_list, set_actuators


_warm = False


def warm_up() -> None:
    """Compile the pass (or load it from numba's cache) now, once per process, so that a
    world's first batch does not pay for it. The argument types are the Engine's."""
    global _warm
    if _warm:
        return
    reader = CommandBatchReader(["r0"])
    batch = CommandBatch(0, ("r0",), (0.1,), (0.0,), (-1,)).encode()
    arrays = (np.zeros((1, 2)), np.zeros(1), np.zeros(1, dtype=bool), 0.0, (1.0, 1.0))
    reader.apply(batch, *arrays)
    laid_out = LaidOutCommands(0, ("r0",), np.zeros((1, 2)), np.full(1, -1, dtype=np.int64))
    reader.apply_laid_out(laid_out, *arrays)
    _warm = True

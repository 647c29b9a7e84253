"""A host's sense batch answered with its command batch's bytes, in one compiled call.

A batched host's plain tick (:meth:`agents.host.AgentHost._answer_batch_tick`) took four
compiled calls (the batch's index, the host's robots in it, their frames, and
:func:`~agents.tick_kernel.hosted_tick`), with the command batch encoded in Python after
them: some thirty Python calls a tick. In a lockstep relay each of them costs several
times its warm cost, as the simulator's turn and Zenoh's threads fill the caches between
two turns of the host (docs/performance.md). :func:`answer_batch` is the four calls in
one, and it writes the command batch's bytes as well when no agent decides in the tick,
which is nearly every tick: the bytes of ``CommandBatch(...).encode()``, as
:class:`CommandLayout` checks when it is made. What the call does not answer (a batch
that the fast readers do not read, a tick that is not plain, an agent's decision) goes
on in Python as before, with the same numbers.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from functools import partial
from typing import Any, NamedTuple

import msgpack
import numpy as np

from agents import behavior_kernels, frame_kernels, tick_kernel
from agents.frame_kernels import index_sense_batch, match_wanted, read_matched_frames
from agents.tick_kernel import hosted_tick
from swarm import frame_layout
from swarm import msgpack_kernels as mk
from swarm import msgpack_writers as mw
from swarm.jit import compiled, entry_point
from swarm.messages import SCHEMA_VERSION, CommandBatch

_BIG_ENDIAN = sys.byteorder == "big"

# What answer_batch did.
ANSWERED = 0  # hosted_tick answered the tick; the bytes too if no agent decides
NOT_PLAIN = 1  # the frames are read, but each agent answers its own (hosted_tick's -1)
NOT_READ = 2  # the fast readers did not read the batch: BatchReader.read does

# The kernels it calls compile into it, theirs too: its cache goes when one of their
# sources changes.
_kernel = partial(
    compiled, depends_on=(frame_kernels, tick_kernel, behavior_kernels, frame_layout, mk, mw)
)


def _packed(value: object) -> np.ndarray:
    return np.frombuffer(msgpack.packb(value, use_bin_type=True), dtype=np.uint8)


class CommandLayout:
    """The constant parts of a host's command batches, packed once by msgpack: the map's
    head up to the tick, the robots' names, and each field's key. ``ok``: the writer gives
    the bytes of ``CommandBatch.encode`` (checked on two batches at its making); if not
    (another msgpack, another layout of the message), the host encodes in Python."""

    def __init__(self, robots: Sequence[str]) -> None:
        n = len(robots)
        fields = ("tick", "robots", "v", "w", "task", "_v", "_t")
        self.head = np.concatenate([np.array([0x80 | len(fields)], np.uint8), _packed("tick")])
        self.middle = np.concatenate([_packed("robots"), _packed(list(robots)), _packed("v")])
        self.w_key = _packed("w")
        self.task_key = _packed("task")
        self.tail = np.concatenate(
            [_packed("_v"), _packed(SCHEMA_VERSION), _packed("_t"), _packed(CommandBatch.KIND)]
        )
        constant = sum(len(a) for a in (self.head, self.middle, self.w_key, self.task_key))
        # 9 bytes for the tick, 5 for each array's header, 9 for each number
        self.out = np.empty(constant + len(self.tail) + 9 + 15 + 27 * n, dtype=np.uint8)
        self.robots = tuple(robots)
        self.ok = all(self._writes_as_encode(tick, seed) for tick, seed in ((7, 0), (1 << 40, 1)))

    def args(self) -> tuple[Any, ...]:
        return (self.head, self.middle, self.w_key, self.task_key, self.tail, _BIG_ENDIAN, self.out)

    def _writes_as_encode(self, tick: int, seed: int) -> bool:
        n = len(self.robots)
        rng = np.random.default_rng(seed)
        commands = rng.uniform(-2.0, 2.0, (n, 2))
        if n:
            commands[0, 0] = -0.0
        tasks = rng.integers(-1, 2, n).astype(np.int64)
        size = write_command_batch(tick, *self.args()[:-1], commands, tasks, self.out)
        batch = CommandBatch(
            tick,
            self.robots,
            tuple(commands[:, 0].tolist()),
            tuple(commands[:, 1].tolist()),
            tuple(tasks.tolist()),
        )
        return self.out[:size].tobytes() == batch.encode()


@_kernel
def write_command_batch(
    tick: int,
    head: np.ndarray,
    middle: np.ndarray,
    w_key: np.ndarray,
    task_key: np.ndarray,
    tail: np.ndarray,
    big: bool,
    commands: np.ndarray,
    tasks: np.ndarray,
    out: np.ndarray,
) -> int:
    """The command batch of ``commands`` (N, 2: v, w) and ``tasks`` (N) at ``tick``,
    written into ``out`` (with room for it: CommandLayout's): its size."""
    n = commands.shape[0]
    scratch = np.empty(1, dtype=np.float64)
    p = mw.put_bytes(out, 0, head, 0, len(head))
    p = mw.put_int(out, p, tick)
    p = mw.put_bytes(out, p, middle, 0, len(middle))
    p = mw.put_array(out, p, n)
    for i in range(n):
        p = mw.put_float(out, p, commands[i, 0], scratch, big)
    p = mw.put_bytes(out, p, w_key, 0, len(w_key))
    p = mw.put_array(out, p, n)
    for i in range(n):
        p = mw.put_float(out, p, commands[i, 1], scratch, big)
    p = mw.put_bytes(out, p, task_key, 0, len(task_key))
    p = mw.put_array(out, p, n)
    for i in range(n):
        p = mw.put_int(out, p, tasks[i])
    return mw.put_bytes(out, p, tail, 0, len(tail))


@_kernel
def answer_batch(
    payload: bytes,
    names: np.ndarray,
    frames: np.ndarray,
    schema_version: int,
    wanted: bytes,
    wanted_at: np.ndarray,
    matches: np.ndarray,
    table: np.ndarray,
    sonar_cos: np.ndarray,
    sonar_sin: np.ndarray,
    sonar_counts: np.ndarray,
    gains: np.ndarray,
    full_level: float,
    timeout: float,
    ask_period: int,
    ask_phases: np.ndarray,
    answer: np.ndarray,
    commands: np.ndarray,
    tasks: np.ndarray,
    frames_at: np.ndarray,
    deciders: np.ndarray,
    head: np.ndarray,
    middle: np.ndarray,
    w_key: np.ndarray,
    task_key: np.ndarray,
    tail: np.ndarray,
    big: bool,
    out_bytes: np.ndarray,
) -> tuple[int, np.ndarray, int, float, int, int]:
    """(status, frames, rows, tick, deciding, size): the host's frames of the batch read
    as ``BatchReader.read_all`` reads them (into a new array, with ``rows`` rows of
    ``matches``), then, if every one was read, :func:`hosted_tick` on them (its tick and
    how many agents decide), and when it answered with no agent deciding, the command
    batch of its ``commands`` and ``tasks`` written into ``out_bytes`` (``size`` bytes,
    else 0). NOT_READ where read_all gives None; NOT_PLAIN where hosted_tick gives -1."""
    none = np.empty(0)
    status, _, _, count = index_sense_batch(payload, names, frames, schema_version)
    if status != mk.READ:
        return NOT_READ, none, 0, -1.0, 0, 0
    rows, floats = match_wanted(payload, names, count, wanted, wanted_at, frames, matches)
    if rows > table.shape[0]:  # a robot listed twice
        return NOT_READ, none, rows, -1.0, 0, 0
    out = np.empty(floats)  # new at every batch: the views outlive the tick
    if read_matched_frames(payload, frames, matches, rows, out, schema_version) != rows:
        return NOT_READ, none, rows, -1.0, 0, 0
    tick, deciding = hosted_tick(
        out,
        matches[:rows],
        table,
        sonar_cos,
        sonar_sin,
        sonar_counts,
        gains,
        full_level,
        timeout,
        ask_period,
        ask_phases,
        answer,
        commands,
        tasks,
        frames_at,
        deciders,
    )
    if tick < 0.0:
        return NOT_PLAIN, out, rows, tick, 0, 0
    size = 0
    if deciding == 0:
        size = write_command_batch(
            int(tick), head, middle, w_key, task_key, tail, big, commands, tasks, out_bytes
        )
    return ANSWERED, out, rows, tick, deciding, size


class BatchAnswer(NamedTuple):
    """What :meth:`agents.host.AgentHost._answer_batch_payload` gets from one call."""

    status: int
    frames: np.ndarray
    matches: np.ndarray  # the rows of the host's robots' frames in ``frames``
    tick: float
    deciding: int
    encoded: bytes | None  # the command batch, when no agent decides


class BatchAnswerer:
    """:func:`answer_batch` for one host, with the compiled function of its arguments'
    types called directly (:func:`swarm.jit.entry_point`): the caller gives the same
    kinds of objects at every call (its reader's arrays, :meth:`BatchReader.kernel_args`;
    its tick's, as to hosted_tick, with this answerer's ``commands`` and ``tasks``)."""

    def __init__(self, layout: CommandLayout) -> None:
        self.layout = layout
        n = len(layout.robots)
        self.commands = np.empty((n, 2))  # over Zenoh only the bytes go: kept
        self.tasks = np.empty(n, dtype=np.int64)
        self._run: Any = None

    def __call__(
        self, payload: bytes, reader_args: tuple[Any, ...], tick_args: tuple[Any, ...]
    ) -> BatchAnswer:
        args = (payload, *reader_args, *tick_args, *self.layout.args())
        run = self._run
        if run is None:
            run = self._run = entry_point(answer_batch, args)
        status, out, rows, tick, deciding, size = run(*args)
        encoded = self.layout.out[:size].tobytes() if size > 0 else None
        return BatchAnswer(status, out, reader_args[5][:rows], tick, deciding, encoded)

"""agents.frames.BatchReader: the frames of a host's robots read from a sense batch's bytes
are what decoding the batch and reading each frame gives: the same views, the same
errors, for the simulator's batches and for any bytes at all."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents import frame_kernels as fk
from agents.frames import BatchReader, FrameView, read_frame
from simulator.engine import Engine
from swarm.config import load_config
from swarm.messages import SCHEMA_VERSION, MessageError, SenseBatch, SonarScan, decode
from tests.test_unit_frame_reader import edited, frame, same

ENGINE = Engine(load_config("paper", robots=6).world, seed=5)
FRAMES = tuple(ENGINE.encoded_frames())
NAMES = ENGINE.names


def reference(payload: bytes, robots: tuple[str, ...]) -> list[tuple[str, object]]:
    """Decoding the batch, then each of the robots' frames on its own."""
    batch = decode(SenseBatch, payload)
    read: list[tuple[str, object]] = []
    for name, encoded in zip(batch.robots, batch.frames):
        if name in robots:
            try:
                read.append((name, read_frame(encoded)))
            except MessageError as exc:
                read.append((name, exc))
    return read


def assert_as_reference(payload: bytes, robots: tuple[str, ...]) -> None:
    try:
        expected = reference(payload, robots)
    except MessageError as exc:
        with pytest.raises(MessageError) as raised:
            BatchReader(robots).read(payload)
        assert str(raised.value) == str(exc)
        return
    got = BatchReader(robots).read(payload)
    assert [name for name, _ in got] == [name for name, _ in expected]
    for (_, view), (_, wanted) in zip(got, expected):
        if isinstance(wanted, MessageError):
            assert isinstance(view, MessageError) and str(view) == str(wanted)
        else:
            assert isinstance(view, FrameView) and same(view, wanted)
            assert len(view.data) == len(wanted.data)


def batch(frames: tuple[bytes, ...] = FRAMES, names: tuple[str, ...] = NAMES) -> bytes:
    return SenseBatch(ENGINE.tick, ENGINE.time, names, frames).encode()


def test_the_simulators_batches_are_read_in_two_compiled_passes():
    payload = batch()
    names, frames = np.empty((8, 2), np.int64), np.empty((8, 2), np.int64)
    status, tick, time, count = fk.index_sense_batch(payload, names, frames, SCHEMA_VERSION)
    assert (status, tick, time, count) == (fk.READ, ENGINE.tick, ENGINE.time, len(NAMES))
    wanted = NAMES[3:0:-1]  # r3, r2, r1
    at = np.cumsum([0, *(len(n) for n in wanted)], dtype=np.int64)
    matches = np.empty((8, 5), np.int64)
    rows, floats = fk.match_wanted(
        payload, names, count, "".join(wanted).encode(), at, frames, matches
    )
    assert rows == 3
    assert matches[:3, 0].tolist() == [2, 1, 0]  # in the batch's order: r1, r2, r3
    assert matches[:3, 4].tolist() == [1, 2, 3]
    sizes = [fk.HEAD + len(f) for f in FRAMES[1:4]]
    assert floats == sum(sizes) and matches[:3, 2].tolist() == sizes
    fk.read_matched_frames(payload, frames, matches, rows, np.empty(floats), SCHEMA_VERSION)
    assert matches[:3, 3].tolist() == [fk.READ] * 3


def test_the_fast_paths_limits_are_decodes():
    from agents import frames
    from swarm import messages
    from swarm import msgpack_kernels as mk

    assert mk.MAX_BIN == messages.MAX_BLOB
    assert mk.MAX_ITEMS == frames._BATCH_CAPACITY == messages._MAX_ITEMS


@pytest.mark.parametrize(
    "robots",
    [NAMES, NAMES[:1], NAMES[2:4], NAMES[::-1], ("r1", "nobody"), ("nobody",)],
)
def test_a_hosts_frames_are_read_as_decoded_in_the_batchs_order(robots):
    engine = Engine(load_config("paper", robots=6).world, seed=5)
    for _ in range(40):
        assert_as_reference(
            SenseBatch(engine.tick, engine.time, NAMES, tuple(engine.encoded_frames())).encode(),
            robots,
        )
        engine.commands(np.arange(6), np.full(6, 0.4), np.linspace(-0.5, 0.5, 6))
        engine.step()


def test_a_robot_twice_in_a_batch_gets_both_frames_in_order(monkeypatch):
    """One frame at a time then, not one array for them all (which a batch listing a
    robot thousands of times would make huge)."""
    payload = batch(FRAMES[:2] + FRAMES[:1], NAMES[:2] + NAMES[:1])
    assert_as_reference(payload, NAMES[:1])
    monkeypatch.setattr(fk, "read_matched_frames", None)  # not called: it would fail
    got = BatchReader(NAMES[:1]).read(payload)
    assert [name for name, _ in got] == [NAMES[0], NAMES[0]]


def test_a_bad_frame_is_its_robots_error_and_the_others_still_count():
    bad = frame(sonar=SonarScan(1.2, (5.0, -0.1))).encode()  # a negative range
    payload = batch((FRAMES[0], bad, b"\x80") + FRAMES[3:])
    got = dict(BatchReader(NAMES).read(payload))
    assert isinstance(got[NAMES[1]], MessageError) and "negative" in str(got[NAMES[1]])
    assert isinstance(got[NAMES[2]], MessageError)
    assert isinstance(got[NAMES[0]], FrameView) and isinstance(got[NAMES[3]], FrameView)
    assert_as_reference(payload, NAMES)


def test_other_encoders_batches_give_the_decoded_frames():
    """Keys in another order, a frame in msgpack-python's own form: still read."""
    fields = {"tick": 3, "time": 0.3, "robots": list(NAMES[:2]), "frames": list(FRAMES[:2])}
    reordered = msgpack.packb({"_t": "sense_batch", "_v": SCHEMA_VERSION, **fields})
    names, frames = np.empty((8, 2), np.int64), np.empty((8, 2), np.int64)
    assert fk.index_sense_batch(reordered, names, frames, SCHEMA_VERSION)[0] == fk.NOT_READ
    assert_as_reference(reordered, NAMES)
    assert_as_reference(batch((frame().encode(),) + FRAMES[1:]), NAMES)


@pytest.mark.parametrize(
    "payload",
    [
        b"",
        b"\x80",
        batch()[:-1],
        batch() + b"\x00",
        SenseBatch(1, 0.1, NAMES[:2], FRAMES[:1] * 2).encode()[:-3] + b"xxx",
        msgpack.packb(
            {
                "_v": SCHEMA_VERSION,
                "_t": "sense_batch",
                "tick": 1,
                "time": 0.1,
                "robots": ["r0", "r1"],
                "frames": [FRAMES[0]],
            }
        ),
        msgpack.packb(
            {
                "_v": SCHEMA_VERSION,
                "_t": "sense_batch",
                "tick": 1,
                "time": float("nan"),
                "robots": [],
                "frames": [],
            }
        ),
        msgpack.packb(
            {
                "_v": SCHEMA_VERSION,
                "_t": "sense_batch",
                "tick": 1,
                "time": 0.1,
                "robots": ["r0"],
                "frames": [b"\x00" * (1 << 17)],
            }
        ),
    ],
)
def test_invalid_batches_raise_decodes_error(payload):
    with pytest.raises(MessageError):
        BatchReader(NAMES).read(payload)
    assert_as_reference(payload, NAMES)


@settings(max_examples=400, deadline=None)
@given(
    st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), min_size=1, max_size=6),
    st.integers(0, 3),
)
def test_any_bytes_give_the_decoded_frames_or_decodes_error(edits, seed):
    """A batch with bytes changed, cut or grown: what decoding it and then each frame
    gives, or decode's MessageError. Never anything else (no read beyond the bytes)."""
    assert_as_reference(edited(batch(FRAMES[:3], NAMES[:3]), edits, seed), NAMES[:3])


@settings(max_examples=300, deadline=None)
@given(
    st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), min_size=1, max_size=4),
    st.integers(0, 3),
)
def test_any_bytes_of_the_batchs_own_give_the_decoded_frames_or_decodes_error(edits, seed):
    """The same, with every edit in the batch's own bytes (its keys, numbers, names and
    the frames' headers), none inside a frame."""
    payload = batch(FRAMES[:3], NAMES[:3])
    inside = set()
    for encoded in FRAMES[:3]:
        start = payload.index(encoded)
        inside.update(range(start, start + len(encoded)))
    own = [i for i in range(len(payload)) if i not in inside]
    moved = [(own[where % len(own)], value) for where, value in edits]
    assert_as_reference(edited(payload, moved, seed), NAMES[:3])


@pytest.mark.parametrize("robots", [NAMES, NAMES[:1], NAMES[4:1:-1], ("r1", "nobody", "r5")])
def test_a_laid_out_batch_gives_what_its_bytes_give(robots):
    from swarm.carried import LaidOutBatch

    engine = Engine(load_config("paper", robots=6).world, seed=5)
    engine.step()
    engine.frames_and_layouts(True, split=False)
    payload = engine.last_sense_batch()
    laid_out = LaidOutBatch(engine.tick, engine.time, engine.names, *engine.last_layouts())
    reader = BatchReader(robots)
    expected = reference(payload, robots)
    for _ in range(2):  # the second time from the places kept for the same robots
        out, matches = reader.laid_out(laid_out)
        got = reader.views(out, matches)
        assert [name for name, _ in got] == [name for name, _ in expected]
        for (_, view), (_, wanted) in zip(got, expected):
            assert isinstance(view, FrameView) and same(view, wanted)
            assert view.data.tolist() == wanted.data[: len(view.data)].tolist()
    # Another world's robots, in another order: their places are found again.
    shuffled = tuple(reversed(engine.names))
    data, bounds = engine.last_layouts()
    frames = [data[bounds[k] : bounds[k + 1]] for k in range(len(bounds) - 1)][::-1]
    again = LaidOutBatch(
        engine.tick,
        engine.time,
        shuffled,
        np.concatenate(frames),
        np.cumsum([0, *map(len, frames)]).astype(np.int64),
    )
    got = reader.views(*reader.laid_out(again))
    assert [name for name, _ in got] == [n for n in shuffled if n in robots]
    for name, view in got:
        k = engine.names.index(name)
        assert view.data.tolist() == data[bounds[k] : bounds[k + 1]].tolist()


def test_a_robot_twice_in_a_laid_out_batch_gets_a_row_each():
    from swarm.carried import LaidOutBatch

    data = np.arange(3 * fk.HEAD, dtype=np.float64)
    bounds = np.array([0, fk.HEAD, 2 * fk.HEAD, 3 * fk.HEAD], dtype=np.int64)
    twice = LaidOutBatch(1, 0.1, ("r0", "r1", "r0"), data, bounds)
    out, matches = BatchReader(("r0",)).laid_out(twice)
    assert out is data
    assert matches[:, :3].tolist() == [[0, 0, fk.HEAD], [0, 2 * fk.HEAD, fk.HEAD]]

"""agents.frames: a frame's view read from its bytes is the view of the decoded frame, for
the simulator's frames, for msgpack-python's, and for any bytes at all (the same view or
the same MessageError)."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents import frame_kernels as fk
from agents.frames import FrameView, read_frame, view_of
from simulator.engine import Engine
from swarm.config import RESOURCE_TYPES, load_config
from swarm.messages import (
    SCHEMA_VERSION,
    Fiducial,
    Fiducials,
    MessageError,
    Odometry,
    Power,
    SenseFrame,
    SonarScan,
    TaskState,
    decode,
)

SLOTS = [s for s in FrameView.__slots__ if s != "data"]


def same(a: FrameView, b: FrameView) -> bool:
    """Equal views: every attribute, and the arrays bit for bit."""
    if any(getattr(a, s) != getattr(b, s) for s in SLOTS):
        return False
    return a.ranges.tobytes() == b.ranges.tobytes() and (
        a.detections.tobytes() == b.detections.tobytes()
    )


def fast(payload: bytes) -> int:
    return fk.read_sense_frame(payload, np.empty(fk.output_size(len(payload))), SCHEMA_VERSION)


def frame(**changes: object) -> SenseFrame:
    fields = dict(
        tick=12,
        time=1.2,
        odom=Odometry(1.2, 3.0, 4.0, 0.5, 0.1, -0.2),
        sonar=SonarScan(1.2, (5.0, 0.25, 1.5)),
        fiducials=Fiducials(
            1.2,
            (
                Fiducial("station_R", 1, 2.0, 0.3),
                Fiducial("robot", -1, 0.8, -1.0),
                Fiducial("beacon", 9, 1.0, 2.0),
                Fiducial("task", 4, 3.5, -2.5),
            ),
        ),
        power=Power(1.2, RESOURCE_TYPES, (0.75, 0.5), (True, False)),
        task=TaskState(1.2, True, False, 3.25),
        lifetime=40.5,
        deaths=2,
    )
    fields.update(changes)
    return SenseFrame(**fields)  # type: ignore[arg-type]


def test_the_simulators_frames_are_read_in_one_pass_as_decoded():
    """Hundreds of ticks of the paper world, with robots seeing markers and each other:
    every frame is read by the fast path, and its view is the decoded frame's."""
    engine = Engine(load_config("paper", robots=6).world, seed=3)
    kinds = set()
    for _ in range(300):
        for payload in engine.encoded_frames():
            assert fast(payload) == fk.READ
            view = read_frame(payload)
            assert same(view, view_of(decode(SenseFrame, payload)))
            kinds.update(view.detections[:, 0].tolist())
        engine.commands(np.arange(6), np.full(6, 0.4), np.linspace(-0.5, 0.5, 6))
        engine.step()
    assert {fk.STATION_R, fk.STATION_B, fk.TASK, fk.ROBOT} <= kinds


def test_msgpack_pythons_frames_are_read_in_one_pass():
    view = read_frame(frame().encode())
    assert fast(frame().encode()) == fk.READ
    assert same(view, view_of(frame()))
    assert view.tick == 12 and view.deaths == 2 and view.levels == (0.75, 0.5)
    assert view.refilling == (True, False) and view.in_area and not view.working
    assert (view.x, view.y, view.points, view.lifetime) == (3.0, 4.0, 3.25, 40.5)
    assert view.ranges.tolist() == [5.0, 0.25, 1.5]
    assert view.detections[:, 0].tolist() == [fk.STATION_R, fk.ROBOT, fk.OTHER, fk.TASK]


@pytest.mark.parametrize(
    "changes",
    [
        {"tick": 2**60, "deaths": -(2**60)},  # integers beyond float64's exact range
        {"sonar": SonarScan(1, (5, 1))},  # integers for floats, as decode takes them
        {"fiducials": Fiducials(1.2, (Fiducial("tâche", 4, 1.0, 0.0),))},  # not ASCII
        {"fiducials": Fiducials(1.2, tuple(Fiducial("robot", -1, 1.0, 0.0) for _ in range(20)))},
    ],
)
def test_the_forms_the_fast_path_leaves_give_the_decoded_view(changes):
    payload = frame(**changes).encode()
    assert same(read_frame(payload), view_of(decode(SenseFrame, payload)))


def test_other_encodings_give_the_decoded_view():
    """Keys in another order, float32 numbers: another encoder's frame is still read."""
    fields = msgpack.unpackb(frame().encode())["f"]
    reordered = msgpack.packb({"f": fields, "_t": "sense", "_v": SCHEMA_VERSION})
    assert fast(reordered) == fk.NOT_READ
    assert same(read_frame(reordered), view_of(frame()))
    single = msgpack.packb(
        {"_v": SCHEMA_VERSION, "_t": "sense", "f": fields}, use_single_float=True
    )
    assert fast(single) == fk.NOT_READ
    assert same(read_frame(single), view_of(decode(SenseFrame, single)))


@pytest.mark.parametrize(
    "changes, error",
    [
        ({"time": float("nan")}, "finite"),
        ({"sonar": SonarScan(1.2, (5.0, -0.1))}, "negative"),
        ({"fiducials": Fiducials(1.2, (Fiducial("task", 4, -1.0, 0.0),))}, "negative"),
        ({"power": Power(1.2, RESOURCE_TYPES, (0.5, 1.5), (False, False))}, "outside"),
        ({"power": Power(1.2, ("R",), (0.5,), (False,))}, "power"),
        ({"lifetime": float("inf")}, "finite"),
    ],
)
def test_invalid_frames_raise_decodes_error(changes, error):
    payload = frame(**changes).encode()
    assert fast(payload) != fk.READ
    with pytest.raises(MessageError, match=error):
        read_frame(payload)


def test_a_huge_frame_goes_the_slow_way(monkeypatch):
    """Beyond FAST_MAX_BYTES no array of eight bytes per payload byte is made: a valid
    large frame is decoded, and a huge garbage sample is decode's error."""
    from agents import frames

    calls = []
    monkeypatch.setattr(frames.fk, "read_sense_frame", lambda *a: calls.append(a) or fk.READ)
    robots = tuple(Fiducial("robot", -1, 1.0, 0.0) for _ in range(2000))
    many = frame(sonar=SonarScan(1.2, (1.0,) * 4000), fiducials=Fiducials(1.2, robots))
    assert len(many.encode()) > frames.FAST_MAX_BYTES
    assert same(read_frame(many.encode()), view_of(many))
    with pytest.raises(MessageError):
        read_frame(b"\x00" * (10 * frames.FAST_MAX_BYTES))
    assert calls == []
    read_frame(frame().encode())
    assert len(calls) == 1


def test_truncated_and_padded_frames_are_errors():
    payload = frame().encode()
    for cut in range(len(payload)):
        with pytest.raises(MessageError):
            read_frame(payload[:cut])
    with pytest.raises(MessageError):
        read_frame(payload + b"\x00")


def edited(original: bytes, edits: list[tuple[int, int]], how: int) -> bytes:
    """``original`` with bytes set (how 0), inserted (1), cut and one appended (2) or with
    a bit flipped (3), at each of ``edits`` (where, value)."""
    payload = bytearray(original)
    for where, value in edits:
        where %= len(payload) + 1
        if how == 0:
            payload[where % len(payload)] = value
        elif how == 1:
            payload.insert(where, value)
        elif how == 2:
            del payload[where % len(payload) :]
            payload.append(value)
        else:
            payload[where % len(payload)] ^= 1 << (value % 8)
    return bytes(payload)


@settings(max_examples=400, deadline=None)
@given(
    st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), min_size=1, max_size=6),
    st.integers(0, 3),
)
def test_any_bytes_give_the_decoded_view_or_decodes_error(edits, seed):
    """A frame with bytes changed, cut or grown: the view of what decode gives, or the
    MessageError that decode raises. Never anything else (no read beyond the bytes)."""
    data = edited(frame().encode(), edits, seed)
    try:
        expected = view_of(decode(SenseFrame, data))
    except MessageError:
        with pytest.raises(MessageError):
            read_frame(data)
        return
    assert same(read_frame(data), expected)

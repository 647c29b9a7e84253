"""The compiled frame encoder (simulator/frames.py) writes msgpack as msgpack-python does.

Whole frames are compared with the messages' own encoding in tests/test_unit_sensors.py;
here, every form of the pieces that a run's values may not reach: integers at every size
boundary, arrays with long headers, floats that are not ordinary numbers.
"""

from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest

from simulator import frames
from swarm import msgpack_writers as mw

INTS = sorted(
    {b + d for b in (0, 128, 256, 65536, 2**32, -32, -128, -32768, -(2**31)) for d in (-1, 0, 1)}
    | {2**63 - 1, -(2**63)}
)


def _written(put, *args) -> bytes:
    buf = np.zeros(32, dtype=np.uint8)
    end = put(buf, 0, *args)
    return buf[:end].tobytes()


@pytest.mark.parametrize("x", INTS)
def test_integers_take_msgpacks_smallest_form(x):
    assert _written(mw.put_int, x) == msgpack.packb(x)


@pytest.mark.parametrize("n", [0, 1, 15, 16, 65535, 65536])
def test_array_headers(n):
    assert _written(mw.put_array, n) == msgpack.packb([None] * n)[: -n or None]


@pytest.mark.parametrize("x", [0.0, -0.0, 1.5, -1e-310, 1e308, math.inf, -math.inf, math.nan])
def test_floats_are_float64_big_endian(x):
    scratch = np.empty(1)
    assert _written(mw.put_float, x, scratch, frames._BIG_ENDIAN) == msgpack.packb(x)


def test_the_constant_parts_are_msgpacks_own():
    layout = frames.FrameLayout([("station_R", 1), ("task", 300)])
    assert layout.header.tobytes() == msgpack.packb({"_v": 2, "_t": "sense", "f": [0] * 9})[:-9]
    heads = layout.marker_heads.tobytes()
    starts = layout.marker_starts.tolist()
    assert heads[starts[0] : starts[1]] == msgpack.packb(["station_R", 1, 0.0, 0.0])[:-18]
    assert heads[starts[1] : starts[2]] == msgpack.packb(["task", 300, 0.0, 0.0])[:-18]
    assert layout.robot_head.tobytes() == msgpack.packb(["robot", -1, 0.0, 0.0])[:-18]

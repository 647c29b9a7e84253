"""agents.batch_kernel: the command batch's bytes written in compiled code are
``CommandBatch.encode``'s, for any robots, ticks and numbers; a layout whose bytes are
not says so, and its host encodes in Python."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.batch_kernel import CommandLayout, write_command_batch
from swarm.messages import CommandBatch

names = st.text(alphabet="abcxyz019_-", min_size=1, max_size=12)
robots = st.lists(names, min_size=0, max_size=40, unique=True)
numbers = st.floats(allow_nan=False, width=64) | st.sampled_from([0.0, -0.0, math.inf])
ticks = st.integers(min_value=-1, max_value=2**63 - 1)


def written(layout: CommandLayout, tick: int, commands: np.ndarray, tasks: np.ndarray) -> bytes:
    size = write_command_batch(tick, *layout.args()[:-1], commands, tasks, layout.out)
    return layout.out[:size].tobytes()


@settings(max_examples=150, deadline=None)
@given(robots, ticks, st.data())
def test_the_bytes_are_those_of_command_batch_encode(names_, tick, data):
    n = len(names_)
    v = data.draw(st.lists(numbers, min_size=n, max_size=n))
    w = data.draw(st.lists(numbers, min_size=n, max_size=n))
    task = data.draw(st.lists(st.sampled_from([-1, 0, 1]), min_size=n, max_size=n))
    layout = CommandLayout(names_)
    assert layout.ok
    commands = np.array([v, w], dtype=np.float64).T.reshape(n, 2).copy()
    tasks = np.array(task, dtype=np.int64)
    expected = CommandBatch(tick, tuple(names_), tuple(v), tuple(w), tuple(task)).encode()
    assert written(layout, tick, commands, tasks) == expected


@pytest.mark.parametrize("n", [0, 1, 15, 16, 300])
def test_array_headers_past_fifteen_robots_and_the_room_is_enough(n):
    layout = CommandLayout([f"robot-{i}" for i in range(n)])
    commands = np.full((n, 2), -1e300)
    tasks = np.full(n, -1, dtype=np.int64)
    tick = 2**63 - 1  # the longest tick
    out = written(layout, tick, commands, tasks)
    assert len(out) <= len(layout.out)
    assert (
        out == CommandBatch(tick, layout.robots, (-1e300,) * n, (-1e300,) * n, (-1,) * n).encode()
    )


def test_a_layout_that_does_not_write_what_encode_gives_is_not_used():
    layout = CommandLayout(["r0", "r1"])
    assert layout.ok
    layout.tail = layout.tail[:-1].copy()  # as another message's layout would differ
    assert not layout._writes_as_encode(7, 0)

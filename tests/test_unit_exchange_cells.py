"""The exchange's queryables follow the agent: the cells within CELL_MARGIN, always."""

from __future__ import annotations

import dataclasses
import logging
import math
import random

from hypothesis import given, settings
from hypothesis import strategies as st

from agents.exchange import CELL_MARGIN, KnowledgeExchange
from swarm.config import load_config
from swarm.drops import DropCounter
from swarm.inproc import InprocNetwork
from swarm.keys import WorldKeys


def _exchange(radius: float) -> KnowledgeExchange:
    cfg = load_config("paper")
    cfg = dataclasses.replace(cfg, exchange=dataclasses.replace(cfg.exchange, radius=radius))
    world = WorldKeys("cells")
    return KnowledgeExchange(
        InprocNetwork().open(),
        world,
        world.robot("r0"),
        cfg,
        lambda stream: random.Random(stream),
        DropCounter(logging.getLogger("test")),
    )


def _expected(x: float, y: float, size: float) -> set[tuple[int, int]]:
    lo = (math.floor((x - CELL_MARGIN) / size), math.floor((y - CELL_MARGIN) / size))
    hi = (math.floor((x + CELL_MARGIN) / size), math.floor((y + CELL_MARGIN) / size))
    return {(i, j) for i in range(lo[0], hi[0] + 1) for j in range(lo[1], hi[1] + 1)}


@settings(max_examples=60, deadline=None)
@given(
    radius=st.sampled_from([0.5, 1.5, 2.0, 3.3]),
    start=st.tuples(st.floats(0, 60), st.floats(0, 40)),
    moves=st.lists(
        st.tuples(st.floats(-0.06, 0.06), st.floats(-0.06, 0.06)), min_size=1, max_size=80
    ),
    jumps=st.lists(st.tuples(st.floats(0, 60), st.floats(0, 40)), max_size=4),
)
def test_the_declared_cells_are_those_within_the_margin_after_every_move(
    radius, start, moves, jumps
):
    """Small steps (the shortcut that skips the cell arithmetic while well inside the
    same cells) and jumps, also onto exact cell boundaries and margins."""
    exchange = _exchange(radius)
    x, y = start
    path = [(x, y)]
    for dx, dy in moves:
        x, y = x + dx, y + dy
        path.append((x, y))
    path += jumps
    k = int(start[0] // radius)
    path += [(k * radius + CELL_MARGIN, y), (k * radius - CELL_MARGIN, y), (k * radius, y)]
    try:
        for x, y in path:
            exchange._move_to(x, y)
            assert set(exchange.cells) == _expected(x, y, radius), (x, y)
    finally:
        exchange.undeclare()


def test_a_query_is_answered_once_and_forgotten_once_out_of_time():
    """A query that comes through two cells is answered once; the record of it goes when
    its tick falls out of the SNAPSHOTS_KEPT window, not before, and not later."""
    from types import SimpleNamespace

    from agents.exchange import SNAPSHOTS_KEPT
    from swarm.messages import ExchangeQuery

    exchange = _exchange(2.0)
    core = SimpleNamespace(
        thresholds=[0.3, 0.6],
        threshold_pair=lambda: (0.3, 0.6),
        expert=SimpleNamespace(value=5.0),
    )

    def share(tick: int) -> None:  # what share reads of a core and a frame
        exchange.share(core, SimpleNamespace(tick=tick, x=10.0, y=10.0))

    def ask(tick: int) -> object:
        query = ExchangeQuery(tick, "all", (0.2, 0.5), 1.0, 10.0, 10.0)
        return exchange._answer_query(query, query.encode(), wait=False)

    share(100)
    assert ask(100) is not None
    assert ask(100) is None  # the same query through a second cell
    for tick in range(101, 100 + SNAPSHOTS_KEPT):
        share(tick)
    assert ask(120) is not None
    assert len(exchange.answered) == 2
    share(100 + SNAPSHOTS_KEPT)  # tick 100 is now out of the window; 120 is not
    assert [a[0] for a in exchange.answered] == [120]
    assert ask(120) is None
    for tick in range(101 + SNAPSHOTS_KEPT, 121 + SNAPSHOTS_KEPT):
        share(tick)
    assert not exchange.answered

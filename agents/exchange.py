"""The knowledge exchange on the wire (hybrid mode): anonymous, range-gated, peer to peer.

Each agent declares a queryable on the grid cell it stands in and one on ``exchange/all``.
At its exchange phase it asks the 9 cells around it; peers within the radius answer with
their thresholds and expert state, and fuse the asker's offer at their next tick
boundary. After a death it asks everyone and fuses D = A. See docs/protocol.md for the
readings, and agents/knowledge.py for the mathematics.

Threads: Zenoh runs ``_on_query`` on its own threads; everything else runs on the agent's
main thread. They share the snapshots and the pending offers under one condition lock.
"""

from __future__ import annotations

import logging
import math
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import zenoh

from agents.knowledge import Offer, fuse, order_offers
from swarm.config import SwarmConfig
from swarm.drops import DropCounter
from swarm.keys import RobotKeys, WorldKeys
from swarm.messages import (
    ExchangeAnswer,
    ExchangeEvent,
    ExchangeQuery,
    MessageError,
    SenseFrame,
    decode,
)

if TYPE_CHECKING:
    from agents.core import AgentCore

log = logging.getLogger("swarm.exchange")

SNAPSHOTS_KEPT = 50  # ticks of history a peer can answer from


@dataclass(frozen=True)
class Snapshot:
    """An agent's state as of one tick: what it answers queries of that tick with."""

    tick: int
    thresholds: tuple[float, ...]
    expert: float
    x: float
    y: float


class KnowledgeExchange:
    """The :class:`~agents.core.ThresholdExchange` of hybrid mode, over Zenoh."""

    def __init__(
        self,
        session: zenoh.Session,
        world: WorldKeys,
        robot: RobotKeys,
        cfg: SwarmConfig,
        rng_for: Callable[[str], Any],
        drops: DropCounter,
    ) -> None:
        self.session = session
        self.world = world
        self.cfg = cfg.exchange
        self.dt = cfg.world.dt
        self.rng = rng_for("exchange")
        self.period_ticks = max(1, round(self.cfg.period_s / self.dt))
        # Each agent asks at its own phase, so that two neighbours rarely ask each other
        # in the same tick (which would fuse the pair twice).
        self.phase = rng_for("exchange-phase").randrange(self.period_ticks)
        self.drops = drops
        self.events = session.declare_publisher(
            robot.exchange_events, congestion_control=zenoh.CongestionControl.BLOCK
        )
        self.lock = threading.Condition()
        self.snapshots: OrderedDict[int, Snapshot] = OrderedDict()
        self.pending: list[Offer] = []
        self.answered: set[tuple[int, bytes]] = set()
        self.death_pending = False
        self.cells: list[tuple[tuple[int, int], Any]] = []  # the current cell last
        self.all_queryable = session.declare_queryable(
            world.exchange_all, self._on_query_for(world.exchange_all)
        )
        self.closed = False

    # ---- ThresholdExchange ---------------------------------------------------------------

    def on_frame(self, core: AgentCore, frame: SenseFrame) -> None:
        """At the tick boundary: fuse the offers that askers left during the last tick."""
        with self.lock:
            offers, self.pending = order_offers(self.pending), []
        for offer in offers:
            self._fuse(core, frame, "peer", [offer], dropped=0)

    def on_death(self, core: AgentCore, frame: SenseFrame) -> None:
        self.death_pending = True  # asked after this frame is answered, see after_frame

    def after_frame(self, core: AgentCore, frame: SenseFrame) -> None:
        """The agent's state as of this tick is final: publish it, then ask if it is time."""
        snap = Snapshot(
            frame.tick, tuple(core.thresholds), core.expert.value, frame.odom.x, frame.odom.y
        )
        with self.lock:
            self.snapshots[frame.tick] = snap
            while len(self.snapshots) > SNAPSHOTS_KEPT:
                self.snapshots.popitem(last=False)
            self.answered = {a for a in self.answered if a[0] > frame.tick - SNAPSHOTS_KEPT}
            self.lock.notify_all()
        self._move_to(self._cell(snap.x, snap.y))
        if self.death_pending:
            self.death_pending = False
            offers, dropped = self._ask("all", snap)
            self._fuse(core, frame, "death", offers, dropped, always=True)
        elif frame.tick % self.period_ticks == self.phase:
            offers, dropped = self._ask("range", snap)
            if offers or dropped:
                self._fuse(core, frame, "asker", offers, dropped)

    # ---- fusion --------------------------------------------------------------------------

    def _fuse(
        self,
        core: AgentCore,
        frame: SenseFrame,
        role: str,
        offers: list[Offer],
        dropped: int,
        always: bool = False,
    ) -> None:
        """New thresholds from D = {itself} + offers; the agent's own offer comes first.

        With no valid offer (only bad answers) nothing is fused, but the event still says
        how many answers were dropped."""
        before = tuple(core.thresholds)
        if not offers and not always:
            if dropped:
                event = ExchangeEvent(frame.tick, frame.time, role, 0, before, before, (), dropped)
                self.events.put(event.encode())
            return
        own = Offer((before[0], before[1]), core.expert.value)
        result = fuse([own, *order_offers(offers)], self.rng, self.cfg)
        core.thresholds = list(result.thresholds)
        core.exchanges += 1
        event = ExchangeEvent(
            frame.tick,
            frame.time,
            role,
            len(offers),
            before,
            tuple(result.thresholds),
            tuple(result.weights),
            dropped,
        )
        self.events.put(event.encode())

    # ---- asking --------------------------------------------------------------------------

    def _cell(self, x: float, y: float) -> tuple[int, int]:
        size = self.cfg.radius if self.cfg.radius > 0 else 1.0
        return math.floor(x / size), math.floor(y / size)

    def _ask(self, scope: str, snap: Snapshot) -> tuple[list[Offer], int]:
        """Ask and collect the answers that validate; return them and the dropped count."""
        query = ExchangeQuery(snap.tick, scope, snap.thresholds, snap.expert, snap.x, snap.y)
        payload = query.encode()
        if scope == "all":
            keys = [self.world.exchange_all]
        else:
            ci, cj = self._cell(snap.x, snap.y)
            keys = [
                self.world.exchange_cell(ci + di, cj + dj) for di in (-1, 0, 1) for dj in (-1, 0, 1)
            ]
        handlers = [
            self.session.get(
                key,
                payload=payload,
                target=zenoh.QueryTarget.ALL,
                consolidation=zenoh.ConsolidationMode.NONE,
                timeout=self.cfg.timeout_s,
                allowed_destination=zenoh.Locality.REMOTE,
            )
            for key in keys
        ]
        offers: list[Offer] = []
        dropped = 0
        for handler in handlers:
            for reply in handler:
                if reply.ok is None:
                    continue  # a timeout or an error reply: that peer is left out
                try:
                    answer = decode(ExchangeAnswer, reply.ok.payload.to_bytes())
                    if answer.tick != snap.tick:
                        raise MessageError(f"answer for tick {answer.tick}, asked {snap.tick}")
                except MessageError as exc:
                    dropped += 1
                    self.drops.drop("invalid exchange answer", str(reply.ok.key_expr), str(exc))
                    continue
                offers.append(Offer((answer.thresholds[0], answer.thresholds[1]), answer.expert))
        return offers, dropped

    # ---- answering -----------------------------------------------------------------------

    def _move_to(self, cell: tuple[int, int]) -> None:
        """Declare the queryable of the cell we stand in; keep the last one for a tick, so
        that a query routed by where we stood a moment ago still finds us."""
        if self.cells and self.cells[-1][0] == cell:
            while len(self.cells) > 1:
                self.cells.pop(0)[1].undeclare()
            return
        key = self.world.exchange_cell(*cell)
        self.cells.append((cell, self.session.declare_queryable(key, self._on_query_for(key))))
        while len(self.cells) > 2:
            self.cells.pop(0)[1].undeclare()

    def _on_query_for(self, key: str) -> Callable[[zenoh.Query], None]:
        def on_query(query: zenoh.Query) -> None:
            try:
                self._answer(query, key)
            finally:
                query.drop()

        return on_query

    def _answer(self, query: zenoh.Query, key: str) -> None:
        """Runs on a Zenoh thread. Answers from the state as of the query's tick."""
        payload = query.payload.to_bytes() if query.payload is not None else b""
        try:
            asked = decode(ExchangeQuery, payload)
        except MessageError as exc:
            self.drops.drop("invalid exchange query", key, str(exc))
            return
        with self.lock:
            latest = max(self.snapshots) if self.snapshots else 0
            if asked.tick > latest + SNAPSHOTS_KEPT or asked.tick < latest - SNAPSHOTS_KEPT:
                self.drops.drop("exchange query out of time", key, f"tick {asked.tick}")
                return
            if (asked.tick, payload) in self.answered:
                return  # the same query through a second cell
            self.answered.add((asked.tick, payload))
            # In lockstep our own frame of that tick is being answered right now.
            self.lock.wait_for(
                lambda: self.closed or (self.snapshots and max(self.snapshots) >= asked.tick),
                timeout=self.cfg.timeout_s,
            )
            if not self.snapshots or self.closed:
                return
            snap = self.snapshots.get(asked.tick) or self.snapshots[max(self.snapshots)]
            if asked.scope == "range":
                if math.hypot(asked.x - snap.x, asked.y - snap.y) > self.cfg.radius:
                    return
                self.pending.append(Offer((asked.thresholds[0], asked.thresholds[1]), asked.expert))
        answer = ExchangeAnswer(asked.tick, snap.thresholds, snap.expert)
        query.reply(key, answer.encode())

    def undeclare(self) -> None:
        """Stop answering and undeclare everything (a peer waiting on us gives up)."""
        with self.lock:
            self.closed = True
            self.lock.notify_all()
        for _, queryable in self.cells:
            queryable.undeclare()
        self.cells = []
        self.all_queryable.undeclare()
        self.events.undeclare()

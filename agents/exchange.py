"""The knowledge exchange on the wire (hybrid mode): anonymous, range-gated, peer to peer.

Each agent declares queryables on the grid cells it stands in or near (within
:data:`CELL_MARGIN`) and one on ``exchange/all``. At its exchange phase it asks the 9 cells
around it; peers within the radius answer with their thresholds and expert state, and
fuse the asker's offer at their next tick boundary. After a death it asks everyone and
fuses D = A. See docs/protocol.md for the readings, and agents/knowledge.py for the
mathematics.

Agents hosted in the same process (:class:`LocalPeers`) ask each other directly, with
the same answers: a transport query leaves out its own session's queryables.

Threads: the transport runs ``_on_query`` on its own threads; everything else runs on the
host's main thread. They share the snapshots and the pending offers under one lock.
"""

from __future__ import annotations

import logging
import math
import threading
from collections import OrderedDict
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NamedTuple

from agents.knowledge import Offer, fuse, order_offers
from swarm.bus import Bus
from swarm.config import SwarmConfig
from swarm.drops import DropCounter
from swarm.keys import RobotKeys, WorldKeys
from swarm.messages import (
    ExchangeAnswer,
    ExchangeEvent,
    ExchangeQuery,
    MessageError,
    decode,
)

if TYPE_CHECKING:
    from agents.core import AgentCore
    from agents.frames import FrameView

log = logging.getLogger("swarm.exchange")

SNAPSHOTS_KEPT = 50  # ticks of history a peer can answer from
# Queryables cover every cell within this distance (m) of the agent: more than it can
# move in a tick, so that the cell it stands in at the next tick is declared before the
# tick begins, and an asker in range always finds it.
CELL_MARGIN = 0.25
# A peer fuses an asker's offer at its next tick boundary. One that waited longer (the
# peer got no frames for a while: a cut network) is dropped: the two may have parted.
OFFER_MAX_AGE_TICKS = 2


class LocalPeers:
    """The exchanges of agents hosted in one process: they answer each other in memory."""

    def __init__(self) -> None:
        self.members: list[KnowledgeExchange] = []


_new = tuple.__new__


class Snapshot(NamedTuple):
    """An agent's state as of one tick: what it answers queries of that tick with (a
    named tuple: one is made by every agent at every tick)."""

    tick: int
    thresholds: tuple[float, ...]
    expert: float
    x: float
    y: float


class KnowledgeExchange:
    """The :class:`~agents.core.ThresholdExchange` of hybrid mode, over Zenoh."""

    def __init__(
        self,
        bus: Bus,
        world: WorldKeys,
        robot: RobotKeys,
        cfg: SwarmConfig,
        rng_for: Callable[[str], Any],
        drops: DropCounter,
        local: LocalPeers | None = None,
    ) -> None:
        self.bus = bus
        self.world = world
        self.cfg = cfg.exchange
        self.dt = cfg.world.dt
        self.rng = rng_for("exchange")
        self.period_ticks = max(1, round(self.cfg.period_s / self.dt))
        # Each agent asks at its own phase, so that two neighbours rarely ask each other
        # in the same tick (which would fuse the pair twice).
        self.phase = rng_for("exchange-phase").randrange(self.period_ticks)
        self.drops = drops
        self.events = bus.publisher(robot.exchange_events)
        self.local = local if local is not None else LocalPeers()
        self.local.members.append(self)
        # The condition's own lock, taken directly where nobody waits (a tick's share):
        # the condition's context manager is a Python call around it.
        self._mutex = threading.RLock()
        self.lock = threading.Condition(self._mutex)
        self.snapshots: OrderedDict[int, Snapshot] = OrderedDict()
        self.pending: list[tuple[int, Offer]] = []  # (the asker's tick, its offer)
        self.answered: set[tuple[int, bytes]] = set()
        self._answered_from = math.inf  # the oldest tick in answered: pruned only past it
        self.death_pending = False
        self.waiting = 0  # transport threads waiting for a snapshot, under the lock
        self.cells: dict[tuple[int, int], Any] = {}  # cell -> its queryable
        self._cells_span: tuple[tuple[int, int], tuple[int, int]] | None = None  # of cells
        self._same_cells: tuple[float, float, float, float] | None = None  # see _area_of
        self.all_queryable = bus.queryable(
            world.exchange_all, self._on_query_for(world.exchange_all)
        )
        self.closed = False

    # ---- ThresholdExchange ---------------------------------------------------------------

    def on_frame(self, core: AgentCore, frame: FrameView) -> None:
        """At the tick boundary: fuse the offers that askers left during the last tick."""
        if not self.pending:
            return  # most ticks: no offer (appended to and replaced only under the lock)
        with self.lock:
            pending, self.pending = self.pending, []
        fresh = [offer for tick, offer in pending if tick >= frame.tick - OFFER_MAX_AGE_TICKS]
        for _ in range(len(pending) - len(fresh)):
            self.drops.drop("stale exchange offer", "exchange", "held up longer than its range")
        offers = order_offers(fresh)
        for offer in offers:
            self._fuse(core, frame, "peer", [offer], dropped=0)

    def on_new_world(self, core: AgentCore) -> None:
        with self.lock:
            self.snapshots.clear()
            self.pending = []
            self.answered = set()
            self._answered_from = math.inf
        self.death_pending = False

    def on_death(self, core: AgentCore, frame: FrameView) -> None:
        self.death_pending = True  # asked after this frame is answered, see ask

    def share(self, core: AgentCore, frame: FrameView) -> None:
        """The agent's state as of this tick is final: answer queries of this tick from it."""
        self.share_at(core, frame.tick, frame.x, frame.y)

    def share_at(self, core: AgentCore, tick: int, x: float, y: float) -> None:
        """:meth:`share` of the frame of ``tick`` at (``x``, ``y``) (a batched host's,
        which makes no view of the frame). Every agent shares at every tick: what is
        left of it in Python is kept to a few steps."""
        # Snapshot(...), without the named tuple's Python-level constructor
        snap = _new(Snapshot, (tick, core.threshold_pair(), core.expert.value, x, y))
        snapshots = self.snapshots
        with self._mutex:
            snapshots[tick] = snap
            if len(snapshots) > SNAPSHOTS_KEPT:
                while len(snapshots) > SNAPSHOTS_KEPT:
                    snapshots.popitem(last=False)
            oldest = tick - SNAPSHOTS_KEPT
            if self._answered_from <= oldest:  # most ticks: nothing in it is that old
                self.answered = {a for a in self.answered if a[0] > oldest}
                self._answered_from = min((a[0] for a in self.answered), default=math.inf)
            if self.waiting:
                self.lock.notify_all()
        box = self._same_cells
        if box is None or not (box[0] <= x < box[1] and box[2] <= y < box[3]):
            self._move_to(x, y)

    def ask(self, core: AgentCore, frame: FrameView) -> None:
        """Ask, if it is time (after every hosted agent has shared its state of the tick)."""
        if not self.death_pending and frame.tick % self.period_ticks != self.phase:
            return
        with self.lock:
            snap = self.snapshots.get(frame.tick)
        if snap is None:
            return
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
        frame: FrameView,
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
        offers: list[Offer] = []
        for peer in self.local.members:
            if peer is not self:
                answer = peer._answer_query(query, payload, wait=False)
                if answer is not None:
                    offers.append(Offer(tuple(answer.thresholds), answer.expert))
        if scope == "all":
            keys = [self.world.exchange_all]
        else:
            ci, cj = self._cell(snap.x, snap.y)
            keys = [
                self.world.exchange_cell(ci + di, cj + dj) for di in (-1, 0, 1) for dj in (-1, 0, 1)
            ]
        dropped = 0
        for key, data in self.bus.query(keys, payload, self.cfg.timeout_s, remote_only=True):
            try:
                answer = decode(ExchangeAnswer, data)
                if answer.tick != snap.tick:
                    raise MessageError(f"answer for tick {answer.tick}, asked {snap.tick}")
            except MessageError as exc:
                dropped += 1
                self.drops.drop("invalid exchange answer", key, str(exc))
                continue
            offers.append(Offer((answer.thresholds[0], answer.thresholds[1]), answer.expert))
        return offers, dropped

    # ---- answering -----------------------------------------------------------------------

    def _move_to(self, x: float, y: float) -> None:
        """Declare the queryables of the cells within CELL_MARGIN of (x, y); the new ones
        before the old ones go, so that the cell we stand in is never left undeclared."""
        box = self._same_cells
        if box is not None and box[0] <= x < box[1] and box[2] <= y < box[3]:
            return  # most ticks: well within the area of the same cells as before
        m = CELL_MARGIN
        lo, hi = self._cell(x - m, y - m), self._cell(x + m, y + m)
        if (lo, hi) == self._cells_span:
            self._same_cells = self._area_of(lo, hi)
            return  # the same cells as at the last tick
        wanted = {(i, j) for i in range(lo[0], hi[0] + 1) for j in range(lo[1], hi[1] + 1)}
        for cell in sorted(wanted - self.cells.keys()):
            key = self.world.exchange_cell(*cell)
            self.cells[cell] = self.bus.queryable(key, self._on_query_for(key))
        for cell in sorted(self.cells.keys() - wanted):
            self.cells.pop(cell).undeclare()
        self._cells_span = (lo, hi)  # only once all of them are declared
        self._same_cells = self._area_of(lo, hi)

    def _area_of(
        self, lo: tuple[int, int], hi: tuple[int, int]
    ) -> tuple[float, float, float, float]:
        """(x0, x1, y0, y1): where the agent may stand and still have the cells ``lo`` to
        ``hi`` within CELL_MARGIN, shrunk by far more than a rounding error, so that
        inside it :meth:`_move_to` would compute the same span."""
        size = self.cfg.radius if self.cfg.radius > 0 else 1.0
        m, eps = CELL_MARGIN, 1e-9
        return (
            max(lo[0] * size + m, hi[0] * size - m) + eps,
            min((lo[0] + 1) * size + m, (hi[0] + 1) * size - m) - eps,
            max(lo[1] * size + m, hi[1] * size - m) + eps,
            min((lo[1] + 1) * size + m, (hi[1] + 1) * size - m) - eps,
        )

    def _on_query_for(self, key: str) -> Callable[[bytes], bytes | None]:
        def on_query(payload: bytes) -> bytes | None:
            """Runs on a transport thread."""
            try:
                asked = decode(ExchangeQuery, payload)
            except MessageError as exc:
                self.drops.drop("invalid exchange query", key, str(exc))
                return None
            answer = self._answer_query(asked, payload, wait=True, key=key)
            return answer.encode() if answer is not None else None

        return on_query

    def _answer_query(
        self, asked: ExchangeQuery, payload: bytes, wait: bool, key: str = "local"
    ) -> ExchangeAnswer | None:
        """Answer from the state as of the query's tick, or not at all (out of range, a
        query already answered through another cell, or no state of that tick)."""
        with self.lock:
            latest = max(self.snapshots) if self.snapshots else 0
            if asked.tick > latest + SNAPSHOTS_KEPT or asked.tick < latest - SNAPSHOTS_KEPT:
                self.drops.drop("exchange query out of time", key, f"tick {asked.tick}")
                return None
            if (asked.tick, payload) in self.answered:
                return None  # the same query through a second cell
            self.answered.add((asked.tick, payload))
            self._answered_from = min(self._answered_from, asked.tick)
            if wait:
                # In lockstep our own frame of that tick may be being answered right now.
                self.waiting += 1
                try:
                    self.lock.wait_for(
                        lambda: (
                            self.closed or (self.snapshots and max(self.snapshots) >= asked.tick)
                        ),
                        timeout=self.cfg.timeout_s,
                    )
                finally:
                    self.waiting -= 1
            if not self.snapshots or self.closed:
                return None
            snap = self.snapshots.get(asked.tick) or self.snapshots[max(self.snapshots)]
            if abs(snap.tick - asked.tick) > OFFER_MAX_AGE_TICKS:
                return None  # no state of about that tick (we were cut off): where were we?
            if asked.scope == "range":
                if math.hypot(asked.x - snap.x, asked.y - snap.y) > self.cfg.radius:
                    return None
                # A peer in range fuses the asker's offer too (not after a death: D = A
                # changes only the newcomer).
                offer = Offer((asked.thresholds[0], asked.thresholds[1]), asked.expert)
                self.pending.append((asked.tick, offer))
        return ExchangeAnswer(asked.tick, snap.thresholds, snap.expert)

    def undeclare(self) -> None:
        """Stop answering and undeclare everything (a peer waiting on us gives up)."""
        with self.lock:
            self.closed = True
            self.lock.notify_all()
        for queryable in self.cells.values():
            queryable.undeclare()
        self.cells = {}
        self._cells_span = None
        self._same_cells = None
        if self in self.local.members:
            self.local.members.remove(self)
        self.all_queryable.undeclare()
        self.events.undeclare()

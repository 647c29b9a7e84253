"""The one queue a part's thread takes everything it receives from.

Zenoh runs subscription callbacks on its own threads; they only enqueue. The owner's
thread takes items with :meth:`Inbox.get`, which blocks without polling and can be woken
by :meth:`Inbox.wake` (for a signal or a stop request).

A lockstep tick is one sample each way, and over Zenoh its cost is mostly the passing of
it: Zenoh's receiving thread hands it to a callback thread, which takes the interpreter's
lock to enqueue it and wakes the owner, which takes the lock in turn. So one subscription
of an inbox, the one that carries the tick, may be a *channel* instead
(:meth:`Inbox.attach_channel`): Zenoh's receiving thread pushes its samples into a FIFO
in Rust, and the owner's thread blocks on that FIFO itself, with the lock released. The
other subscriptions keep their callbacks; an item of theirs, or a :meth:`Inbox.wake`,
that comes while the owner blocks on the channel wakes it with a *wake*: a DELETE sample
on the channel's key that only this session sees. A timer thread sends the wake that ends
a blocked :meth:`Inbox.get` whose timeout is up, to within :data:`TIMER_PERIOD_S`.
"""

from __future__ import annotations

import contextlib
import logging
import math
import queue
import threading
import time
from collections import deque
from collections.abc import Callable, Collection
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

import zenoh

log = logging.getLogger("swarm")

# How often the timer thread looks whether a get blocked on a channel is past its timeout,
# while one waits with a timeout: such timeouts end up to this late, so a channel is for
# parts whose timeouts are seconds (a lockstep part's), never for a real-time schedule.
TIMER_PERIOD_S = 0.02
# With no timeout to watch, the timer waits this long at most, to see its session closed.
TIMER_IDLE_S = 1.0
# The attachment of a wake: a DELETE sample that carries it wakes an owner; any other
# DELETE is an item, as it is through a callback.
WAKE = b"swarm-inbox-wake"


def is_wake(sample: zenoh.Sample) -> bool:
    attachment = sample.attachment
    return attachment is not None and attachment.to_bytes() == WAKE


class Inbound(NamedTuple):
    """One item of an inbox: where it came from and its bytes."""

    tag: str
    key: str
    payload: bytes
    alive: bool  # False for a liveliness DELETE (or a sample DELETE)
    carried: Any = None  # in process: what the payload decodes to (see Publisher.put_with)


class SampleChannel(Protocol):
    """The receiving end of a subscription's FIFO (a ``zenoh.handlers.Handler``)."""

    def try_recv(self) -> zenoh.Sample | None: ...

    def recv(self) -> zenoh.Sample: ...


@dataclass(eq=False)
class _Channel:
    """An attached channel: its tag, its FIFO, how to wake the owner blocked on it, whether
    its session is open, what must live as long as it does, and how many items it gave."""

    tag: str
    fifo: SampleChannel
    wake: Callable[[], None]
    alive: Callable[[], bool]
    keep: object
    items: int = 0

    def item(self, sample: zenoh.Sample) -> Inbound | None:
        """The sample as an item; None for a wake."""
        key, payload = str(sample.key_expr), sample.payload.to_bytes()
        if sample.kind == zenoh.SampleKind.PUT:
            self.items += 1
            return Inbound(self.tag, key, payload, True)
        if is_wake(sample):
            return None
        self.items += 1
        return Inbound(self.tag, key, payload, False)

    def take(self) -> Inbound | None:
        """The next item in the FIFO now, past any wakes; None if there is none."""
        while (sample := self.fifo.try_recv()) is not None:
            item = self.item(sample)
            if item is not None:
                return item
        return None


class Inbox:
    """One blocking queue fed by any number of subscriptions (and at most one channel).

    Items of a ``quiet`` tag do not wake the owner: they wait, in order, for its next
    :meth:`get`, which returns them before anything else. For an owner that only keeps
    the books (the monitor of ``swarm run``): in process, waking it for every sample
    handed the interpreter's lock to it hundreds of times a second, which cost an
    in-process run a fifth of its speed.

    Items of different subscriptions come in no set order, over Zenoh as in the queue.
    """

    def __init__(self, quiet: Collection[str] = (), carried: Collection[str] = ()) -> None:
        """``carried``: the tags whose items the owner takes by their carried object when
        there is one (swarm.carried); in process, their publishers may then leave the
        bytes unmade."""
        self._queue: queue.SimpleQueue[Inbound] = queue.SimpleQueue()
        self._quiet_tags = frozenset(quiet)
        self._carried_tags = frozenset(carried)
        self._quiet: deque[Inbound] = deque()  # appends and pops are thread-safe
        # In process, the parts that feed this inbox may run in its owner's thread: this
        # is called before the owner waits on an empty inbox (see agents/scheduler.py).
        self.on_idle: Callable[[], None] | None = None
        self._channel: _Channel | None = None
        self._detached_items = 0  # what detached channels gave
        self._timing = threading.Event()  # set when an owner blocks with a timeout
        # While the owner blocks on the channel: until when (inf: no timeout), else None.
        # Set before the owner's last look at the queue, so that an item put after that
        # look sees it and wakes the owner.
        self._blocked_until: float | None = None

    # ---- feeding -------------------------------------------------------------------------

    def callback(self, tag: str) -> Callable[[zenoh.Sample], None]:
        put = self.sink(tag)
        delete = zenoh.SampleKind.DELETE

        def on_sample(sample: zenoh.Sample) -> None:
            alive = sample.kind != delete
            if alive or not is_wake(sample):  # another subscription's wake is not an item
                put(Inbound(tag, str(sample.key_expr), sample.payload.to_bytes(), alive))

        return on_sample

    def sink(self, tag: str) -> Callable[[Inbound], None]:
        """What :meth:`put` does with the items of ``tag``, looked up once."""
        return self._quiet.append if tag in self._quiet_tags else self._enqueue

    def takes_carried(self, tag: str) -> bool:
        return tag in self._carried_tags

    def put(self, item: Inbound) -> None:
        if item.tag in self._quiet_tags:
            self._quiet.append(item)
        else:
            self._enqueue(item)

    def wake(self, tag: str = "wake") -> None:
        self._enqueue(Inbound(tag, "", b"", True))

    def _enqueue(self, item: Inbound) -> None:
        self._queue.put(item)
        if self._blocked_until is not None:
            self._blocked_until = None  # one wake for a burst; the owner sets it again
            channel = self._channel
            if channel is not None:
                with contextlib.suppress(zenoh.ZError):  # detached meanwhile: no owner blocks
                    channel.wake()

    # ---- the channel ---------------------------------------------------------------------

    @property
    def has_channel(self) -> bool:
        return self._channel is not None

    @property
    def channel_items(self) -> int:
        """How many items this inbox's channels have given (for the parts' end logs)."""
        channel = self._channel
        return self._detached_items + (channel.items if channel is not None else 0)

    def attach_channel(
        self,
        tag: str,
        fifo: SampleChannel,
        wake: Callable[[], None],
        alive: Callable[[], bool] = lambda: True,
        keep: object = None,
    ) -> None:
        """Take ``tag``'s items from ``fifo``, blocking on it when the inbox is empty.
        ``wake()`` must put a DELETE sample with the attachment :data:`WAKE` into
        ``fifo``; ``alive()`` says whether its session is open (the timer thread ends
        when it is not, or when the channel is detached). ``keep``: what must live while
        the channel does (a Zenoh subscriber with a channel is undeclared once dropped,
        unlike one with a callback, which its declarer may drop). One channel per inbox."""
        if self._channel is not None:
            raise ValueError(f"this inbox takes {self._channel.tag!r} from a channel already")
        channel = _Channel(tag, fifo, wake, alive, keep)
        self._channel = channel
        self._timer = threading.Thread(
            target=self._time, args=(channel,), name="swarm-inbox-timer", daemon=True
        )
        self._timer.start()

    def detach_channel(self, undeclare: Callable[[], None]) -> None:
        """Stop taking from the channel: ``undeclare()`` its subscription, then move what
        it still holds into the queue (the owner's thread calls this)."""
        channel = self._channel
        self._channel = None
        self._timing.set()  # the timer sees it at once
        with contextlib.suppress(zenoh.ZError):  # undeclared already (its session closed)
            undeclare()
        if channel is None:
            return
        while True:
            try:
                sample = channel.fifo.try_recv()
            except zenoh.ZError:  # closed, and empty
                break
            if sample is None:
                break
            item = channel.item(sample)
            if item is not None:
                self._queue.put(item)
        self._detached_items += channel.items

    def _time(self, channel: _Channel) -> None:
        """The timer thread: wake an owner blocked on ``channel`` past its timeout. It
        looks every :data:`TIMER_PERIOD_S` while the owner waits with one, and otherwise
        sleeps until the owner does (or :data:`TIMER_IDLE_S`, to see its session end)."""
        timing = self._timing
        while self._channel is channel and channel.alive():
            until = self._blocked_until
            if until is None or until == math.inf:
                timing.clear()
                if self._blocked_until in (None, math.inf):  # else it was set meanwhile
                    timing.wait(TIMER_IDLE_S)
                continue
            time.sleep(TIMER_PERIOD_S)
            if self._blocked_until == until and time.monotonic() >= until:
                try:
                    channel.wake()
                except zenoh.ZError:  # the session is closing
                    return

    # ---- taking --------------------------------------------------------------------------

    def drain(self) -> list[Inbound]:
        """Everything queued right now, without blocking."""
        items = []
        while self._quiet:
            items.append(self._quiet.popleft())
        queued = self._queue
        while not queued.empty():  # only the owner takes: what is there stays there
            items.append(queued.get_nowait())
        channel = self._channel
        if channel is not None:
            while (item := channel.take()) is not None:
                items.append(item)
        return items

    def idle(self) -> None:
        """Let the parts run that wait for this inbox's owner (nothing over Zenoh)."""
        if self.on_idle is not None:
            self.on_idle()

    def get(self, timeout: float | None = None) -> Inbound | None:
        if self._quiet:
            return self._quiet.popleft()
        channel = self._channel
        if channel is not None:
            return self._get_from_channel(channel, timeout)
        if self.on_idle is not None and self._queue.empty():
            self.on_idle()
        try:
            return self._queue.get(timeout=timeout)
        except queue.Empty:
            return self._quiet.popleft() if self._quiet else None

    def _get_from_channel(self, channel: _Channel, timeout: float | None) -> Inbound | None:
        queued = self._queue
        until = math.inf if timeout is None else time.monotonic() + timeout
        while True:
            if not queued.empty():
                return queued.get_nowait()
            item = channel.take()
            if item is not None:
                return item
            if timeout is not None and (timeout <= 0 or time.monotonic() >= until):
                return self._quiet.popleft() if self._quiet else None
            self._blocked_until = until
            if timeout is not None and not self._timing.is_set():
                self._timing.set()
            try:
                if queued.empty():
                    item = channel.item(channel.fifo.recv())  # None: woken
            except zenoh.ZError as exc:  # its subscription is gone: the queue alone, then
                self._detached_items += channel.items
                log.warning(
                    "the %s channel closed (%s); its inbox waits on its queue", channel.tag, exc
                )
                self._channel = None
                left = None if timeout is None else max(0.0, until - time.monotonic())
                return self.get(left)
            finally:
                self._blocked_until = None
            if item is not None:
                return item

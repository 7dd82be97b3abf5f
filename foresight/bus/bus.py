"""The callback -> asyncio bridge: one Zenoh session per process, used from one event loop.

Zenoh runs callbacks on its own threads. Ours only hand off: they copy the key and the payload bytes
out of the sample and `Inbox.push` them (a deque append); no Zenoh call, no blocking, no decoding
there. The loop is woken (`call_soon_threadsafe`) only when its consumer waits for what just
arrived: an *urgent* item (a tick, a liveliness change, a query), or the n-th item of a batch it
asked for. A fleet tick is a burst of messages per process; waking the loop once per burst instead
of once per message is most of the cost of a message on a loaded 2-core machine. Everything else
(put, get, declarations, replies) happens on the loop thread.

`Bus.ring` subscriptions go further: their samples stay in a Zenoh ring channel (Rust side, no Python on
the receive thread at all) until the loop drains them. The lockstep protocol uses them for the world's
cell states, which always arrive before the tick that wakes the robot (docs/protocol.md, section 8).

Queries: a `Query` stays valid while we hold it, so it is handed to the loop like a sample and
answered there (`IncomingQuery.reply`), then dropped (finalized) so the querier is not left
hanging; an unanswered query is dropped when the bus closes.
"""

from __future__ import annotations

import asyncio
import collections
import logging
from collections.abc import Callable
from typing import Any, NamedTuple

import zenoh

from foresight.core.errors import ForesightError

from .config import BusConfig
from .protocol import Receiver

__all__ = ["Bus", "BusError", "Inbox", "IncomingQuery", "Ring", "Sample"]

log = logging.getLogger(__name__)
_BLOCK, _DROP = zenoh.CongestionControl.BLOCK, zenoh.CongestionControl.DROP
_MAX_PUBLISHERS = 4096  # declared publishers kept per session (one per key and congestion mode)


class BusError(ForesightError, RuntimeError):
    """The session could not be opened or used."""


class Sample(NamedTuple):
    """A delivered sample. kind: "put", or "delete" (a liveliness token went away)."""

    key: str
    payload: bytes
    kind: str = "put"


class IncomingQuery:
    """A query handed to the loop: answer with `reply` (any number of times), then `close`."""

    __slots__ = ("_query", "key", "payload")

    def __init__(self, query: zenoh.Query, key: str, payload: bytes) -> None:
        self._query: zenoh.Query | None = query
        self.key, self.payload = key, payload

    def reply(self, key: str, payload: bytes) -> None:
        """Send one reply (on the loop thread); nothing once closed."""
        if self._query is not None:
            self._query.reply(key, payload)

    def close(self) -> None:
        """Finalize the query (the querier's get ends); idempotent."""
        if self._query is not None:
            q, self._query = self._query, None
            q.drop()  # type: ignore[no-untyped-call]  # zenoh's stub leaves drop() untyped


def _release(fut: asyncio.Future[None]) -> None:
    if not fut.done():
        fut.set_result(None)


class Inbox:
    """Items handed over from Zenoh threads (`push`) or the loop (`offer`), consumed on the
    loop with `wait` + `drain` (batches) or `get` (one at a time). Bounded: overflow is
    counted and dropped (a stalled consumer must not grow memory without limit)."""

    def __init__(self, maxsize: int = 100_000) -> None:
        self.maxsize = maxsize
        self.overflow = 0
        self.oversize = 0  # payloads over the subscription's max_payload, dropped unqueued
        self._items: collections.deque[Any] = collections.deque()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._waiter: asyncio.Future[None] | None = None
        self._want = 0  # > 0 while the consumer waits: wake at this many items (or an urgent one)
        self._urgent = False  # an urgent item arrived since the last drain
        self._scheduled = False  # a wake-up is on its way to the loop

    def bind(self, loop: asyncio.AbstractEventLoop) -> None:
        """The loop that a push wakes (set by the subscription that feeds this inbox)."""
        self._loop = loop

    def push(self, item: Any, urgent: bool = True) -> None:
        """Any thread. Appends; wakes the loop if its consumer is waiting for this."""
        if len(self._items) >= self.maxsize:
            self.overflow += 1
            if isinstance(item, IncomingQuery) and self._loop is not None:
                self._call_soon(item.close)  # finalize the query on the loop, not here
            return
        self._items.append(item)
        if urgent:
            self._urgent = True
        want = self._want
        if want and not self._scheduled and (urgent or len(self._items) >= want):
            self._scheduled = True
            self._call_soon(self._wake)

    def offer(self, item: Any) -> None:
        """From the loop thread (or any thread): an urgent item."""
        self.push(item, True)

    def _call_soon(self, fn: Callable[[], None]) -> None:
        loop = self._loop
        if loop is None:  # unbound: nobody to wake
            self._scheduled = False
            return
        try:
            loop.call_soon_threadsafe(fn)
        except RuntimeError:  # the loop is closed (shutting down)
            self._scheduled = False

    def _wake(self) -> None:  # on the loop
        self._scheduled = False
        if self._waiter is not None:
            _release(self._waiter)

    def __len__(self) -> int:
        return len(self._items)

    async def wait(self, deadline: float | None = None, want: int = 1) -> bool:
        """Until `want` items are queued or an urgent one has arrived since the last drain
        (True), or the loop clock passes `deadline` (False). Does not take anything."""
        loop = asyncio.get_running_loop()
        self._loop = loop
        want = max(1, want)
        while not (self._urgent or len(self._items) >= want):
            if deadline is not None and loop.time() >= deadline:
                return False
            fut = self._waiter = loop.create_future()
            self._want = want  # armed: from now on a push that satisfies us wakes the loop
            timer = loop.call_at(deadline, _release, fut) if deadline is not None else None
            try:
                if not (self._urgent or len(self._items) >= want):  # pushed before we armed
                    await fut
            finally:
                self._want = 0
                self._waiter = None
                if timer is not None:
                    timer.cancel()
        return True

    def drain(self) -> list[Any]:
        """Take everything queued (possibly nothing)."""
        self._urgent = False  # before taking: an urgent push racing with us stays flagged
        out = []
        pop = self._items.popleft
        try:
            while True:
                out.append(pop())
        except IndexError:
            return out

    async def next_batch(self, deadline: float | None = None, want: int = 1) -> list[Any]:
        """`wait` then `drain`: [] once the deadline passed with nothing queued."""
        await self.wait(deadline, want)
        return self.drain()

    async def get(self) -> Any:
        """The next item, waiting as long as it takes (on the loop)."""
        while not self._items:
            await self.wait(None, 1)
        item = self._items.popleft()
        if not self._items:
            self._urgent = False
        return item

    def get_nowait(self) -> Any:
        """The next item; raises asyncio.QueueEmpty if there is none."""
        try:
            return self._items.popleft()
        except IndexError:
            raise asyncio.QueueEmpty from None

    def __aiter__(self) -> Inbox:
        return self

    async def __anext__(self) -> Any:
        return await self.get()


def _sample_handoff(inbox: Receiver, urgent: bool, max_payload: int | None = None) -> Callable[[zenoh.Sample], None]:
    push, put, delete = inbox.push, zenoh.SampleKind.PUT, "delete"

    def on_sample(s: zenoh.Sample) -> None:
        if max_payload is not None and len(s.payload) > max_payload:
            inbox.oversize += 1  # never copied nor queued: junk cannot fill memory with big payloads
            return
        push(Sample(str(s.key_expr), s.payload.to_bytes(), "put" if s.kind == put else delete), urgent)
    return on_sample


def _query_handoff(inbox: Inbox) -> Callable[[zenoh.Query], None]:
    def on_query(q: zenoh.Query) -> None:
        inbox.push(IncomingQuery(q, str(q.key_expr), q.payload.to_bytes() if q.payload is not None else b""))
    return on_query


def _direct(fn: Callable[[Any], None]) -> zenoh.handlers.Callback[Any]:
    """Run the hand-off on Zenoh's own receive thread (indirect=False) instead of an extra
    Python thread per callback (the default): one hop less per sample. It holds the GIL
    only to copy the key and payload and append them; zenoh-python releases the GIL in its
    blocking calls, so a loop thread inside `put` cannot starve it."""
    return zenoh.handlers.Callback(fn, indirect=False)


class Ring:
    """A subscription whose samples wait in a bounded Zenoh ring channel (the oldest are
    dropped when it is full) until `drain` takes them, on the loop thread."""

    __slots__ = ("_bus", "_sub", "key")

    def __init__(self, bus: Bus, sub: Any, key: str) -> None:
        self._bus, self._sub, self.key = bus, sub, key

    def drain(self) -> list[Sample]:
        """Every sample queued since the last drain, oldest first (on the loop; [] once undeclared)."""
        out: list[Sample] = []
        sub = self._sub
        if sub is None:
            return out
        while (s := sub.try_recv()) is not None:
            out.append(Sample(str(s.key_expr), s.payload.to_bytes()))
        return out

    def undeclare(self) -> None:
        """End the subscription now rather than when the bus closes; idempotent."""
        if self._sub is not None:
            sub, self._sub = self._sub, None
            self._bus._entities.remove(sub)
            sub.undeclare()


class Bus:
    """`async with Bus(BusConfig(...)) as bus:` one session, closed on exit. Declared entities
    are owned by the bus and undeclared on exit; `subscribe` etc. return a handle whose
    `undeclare()` releases one earlier."""

    def __init__(self, config: BusConfig) -> None:
        self.config = config
        self._session: zenoh.Session | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._entities: list[Any] = []
        self._publishers: dict[tuple[str, bool], zenoh.Publisher] = {}

    async def __aenter__(self) -> Bus:
        self._loop = asyncio.get_running_loop()
        try:
            # Blocking, but nothing else runs yet; opening from the loop thread keeps
            # every Zenoh call on one thread.
            self._session = zenoh.open(self.config.zenoh_config())
        except zenoh.ZError as e:
            hint = " (a router refuses wrong or missing credentials this way too)" if self.config.mode == "client" else ""
            raise BusError(f"cannot open a {self.config.describe()} session: {e}{hint}") from e
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Undeclare everything and close the session (a close that times out is logged, not raised)."""
        for ent in reversed(self._entities):
            try:
                ent.undeclare()
            except zenoh.ZError:
                pass
        self._entities.clear()
        self._publishers.clear()  # undeclared above, with the other entities
        if self._session is not None:
            s, self._session = self._session, None
            try:
                s.close()  # type: ignore[no-untyped-call]  # untyped in zenoh's stub
            except zenoh.ZError as e:  # "close operation timed out" under churn
                log.warning("zenoh session close: %s", e)

    @property
    def session(self) -> zenoh.Session:
        """The open zenoh.Session; raises BusError before open or after close."""
        if self._session is None:
            raise BusError("the bus is not open")
        return self._session

    @property
    def loop(self) -> asyncio.AbstractEventLoop:
        """The event loop the bus was opened on: every hand-off wakes it."""
        if self._loop is None:
            raise BusError("the bus is not open")
        return self._loop

    @property
    def zid(self) -> str:
        """This session's Zenoh id (hex)."""
        return str(self.session.zid())

    # -- pub/sub ----------------------------------------------------------------------
    def subscribe(self, keyexpr: str, inbox: Receiver, urgent: bool = True, max_payload: int | None = None) -> _Handle:
        """Samples go to `inbox`; urgent ones wake a waiting consumer at once, the others
        only count towards the batch it waits for (`Inbox.wait(want=...)`). A payload over
        max_payload bytes (the kind's wire limit) is counted (`Inbox.oversize`) and dropped."""
        inbox.bind(self.loop)
        sub = self.session.declare_subscriber(keyexpr, _direct(_sample_handoff(inbox, urgent, max_payload)))
        return self._own(sub)

    def ring(self, keyexpr: str, capacity: int = 64) -> Ring:
        """A subscription drained by the loop (`Ring.drain`), never waking it."""
        sub = self.session.declare_subscriber(keyexpr, zenoh.handlers.RingChannel(capacity))
        self._entities.append(sub)
        return Ring(self, sub, keyexpr)

    def put(self, key: str, payload: bytes, drop: bool = False) -> None:
        """BLOCK by default: in lockstep a dropped move costs a whole deadline. drop=True
        (the realtime clock's periodic samples: a newer one follows anyway): DROP, so that
        one slow subscriber's full queue never stalls the router's forwarding to the rest."""
        pub = self._publishers.get((key, drop))
        if pub is None:
            if len(self._publishers) >= _MAX_PUBLISHERS:  # keys without end (not ours): no cache
                self.session.put(key, payload, congestion_control=_DROP if drop else _BLOCK)
                return
            # A declared publisher resolves the key and its routes once, not on every put:
            # a robot puts to the same few keys every tick.
            pub = self.session.declare_publisher(key, congestion_control=_DROP if drop else _BLOCK)
            self._publishers[(key, drop)] = pub
            self._entities.append(pub)
        pub.put(payload)

    # -- query/reply -----------------------------------------------------------------
    def queryable(self, keyexpr: str, inbox: Inbox) -> _Handle:
        """Queries on `keyexpr` go to `inbox` as IncomingQuery, to answer on the loop."""
        inbox.bind(self.loop)
        return self._own(self.session.declare_queryable(keyexpr, _direct(_query_handoff(inbox))))

    async def get(self, selector: str, payload: bytes | None = None, timeout: float = 5.0) -> list[Sample]:
        """All replies to one query (errors come back with kind "error")."""
        inbox = Inbox()
        inbox.bind(self.loop)
        done = object()

        def on_reply(r: zenoh.Reply) -> None:
            ok, err = r.ok, r.err
            if ok is not None:
                inbox.push(Sample(str(ok.key_expr), ok.payload.to_bytes()))
            elif err is not None:
                inbox.push(Sample(selector, err.payload.to_bytes(), "error"))

        def on_done() -> None:
            inbox.push(done)

        self.session.get(selector, zenoh.handlers.Callback(on_reply, on_done, indirect=False),
                         payload=payload, timeout=timeout)
        out: list[Sample] = []
        async with asyncio.timeout(timeout + 5.0):  # zenoh ends the query at `timeout`
            while (item := await inbox.get()) is not done:
                out.append(item)
        return out

    # -- liveliness -------------------------------------------------------------------
    def declare_token(self, key: str) -> _Handle:
        """A liveliness token, held until undeclared or the bus closes (an unreferenced
        token would be withdrawn at once, so the bus keeps it)."""
        return self._own(self.session.liveliness().declare_token(key))

    def watch_liveliness(self, keyexpr: str, inbox: Inbox, history: bool = True) -> _Handle:
        """Token appearances ("put") and disappearances ("delete") as Samples in `inbox`."""
        inbox.bind(self.loop)
        sub = self.session.liveliness().declare_subscriber(
            keyexpr, _direct(_sample_handoff(inbox, True)), history=history)
        return self._own(sub)

    def _own(self, ent: Any) -> _Handle:
        self._entities.append(ent)
        return _Handle(self, ent)


class _Handle:
    __slots__ = ("_bus", "_ent")

    def __init__(self, bus: Bus, ent: Any) -> None:
        self._bus, self._ent = bus, ent

    def undeclare(self) -> None:
        if self._ent is not None:
            ent, self._ent = self._ent, None
            self._bus._entities.remove(ent)
            ent.undeclare()

"""The callback -> asyncio bridge: one Zenoh session per process, used from one event loop.

Zenoh runs callbacks on its own threads. Ours only hand off: they copy the key and the
payload bytes out of the sample and `loop.call_soon_threadsafe(inbox.offer, item)`;
no Zenoh call, no blocking, no decoding there. Everything else (put, get, declarations,
replies) happens on the loop thread.

Queries: a `Query` stays valid while we hold it, so it is handed to the loop like a
sample and answered there (`IncomingQuery.reply`), then dropped (finalized) so the
querier is not left hanging; an unanswered query is dropped when the bus closes.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable
from typing import Any, NamedTuple

import zenoh

from .config import BusConfig

__all__ = ["Bus", "BusError", "Inbox", "IncomingQuery", "Sample"]

log = logging.getLogger(__name__)


class BusError(RuntimeError):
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
        self._query, self.key, self.payload = query, key, payload

    def reply(self, key: str, payload: bytes) -> None:
        if self._query is not None:
            self._query.reply(key, payload)

    def close(self) -> None:
        if self._query is not None:
            q, self._query = self._query, None
            q.drop()


class Inbox:
    """An asyncio.Queue fed from Zenoh threads. Bounded: overflow is counted and dropped
    (a stalled consumer must not grow memory without limit)."""

    def __init__(self, maxsize: int = 100_000) -> None:
        self.queue: asyncio.Queue[Any] = asyncio.Queue(maxsize)
        self.overflow = 0

    def offer(self, item: Any) -> None:  # runs on the loop thread
        try:
            self.queue.put_nowait(item)
        except asyncio.QueueFull:
            self.overflow += 1
            if isinstance(item, IncomingQuery):
                item.close()

    async def get(self) -> Any:
        return await self.queue.get()

    def get_nowait(self) -> Any:
        return self.queue.get_nowait()

    def __aiter__(self):
        return self

    async def __anext__(self) -> Any:
        return await self.queue.get()


def _sample_handoff(loop: asyncio.AbstractEventLoop, inbox: Inbox) -> Callable[[zenoh.Sample], None]:
    def on_sample(s: zenoh.Sample) -> None:
        item = Sample(str(s.key_expr), s.payload.to_bytes(),
                      "put" if s.kind == zenoh.SampleKind.PUT else "delete")
        try:
            loop.call_soon_threadsafe(inbox.offer, item)
        except RuntimeError:  # the loop is closed: we are shutting down
            pass
    return on_sample


def _query_handoff(loop: asyncio.AbstractEventLoop, inbox: Inbox) -> Callable[[zenoh.Query], None]:
    def on_query(q: zenoh.Query) -> None:
        item = IncomingQuery(q, str(q.key_expr), q.payload.to_bytes() if q.payload is not None else b"")
        try:
            loop.call_soon_threadsafe(inbox.offer, item)
        except RuntimeError:
            pass
    return on_query


def _direct(fn: Callable[[Any], None]) -> zenoh.handlers.Callback:
    """Run the hand-off on Zenoh's own receive thread (indirect=False) instead of an extra
    Python thread per callback (the default): one hop less per sample. It holds the GIL
    only to copy the key and payload and schedule onto the loop; zenoh-python releases the
    GIL in its blocking calls, so a loop thread inside `put` cannot starve it."""
    return zenoh.handlers.Callback(fn, indirect=False)


class Bus:
    """`async with Bus(BusConfig(...)) as bus:` one session, closed on exit.

    Declared entities are owned by the bus and undeclared on exit; `subscribe` etc.
    return a handle whose `undeclare()` releases one earlier.
    """

    def __init__(self, config: BusConfig) -> None:
        self.config = config
        self._session: zenoh.Session | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._entities: list[Any] = []

    async def __aenter__(self) -> Bus:
        self._loop = asyncio.get_running_loop()
        try:
            # Blocking, but nothing else runs yet; opening from the loop thread keeps
            # every Zenoh call on one thread.
            self._session = zenoh.open(self.config.zenoh_config())
        except zenoh.ZError as e:
            raise BusError(f"cannot open a {self.config.mode} session ({self.config.connect or self.config.listen}): {e}") from e
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        for ent in reversed(self._entities):
            try:
                ent.undeclare()
            except zenoh.ZError:
                pass
        self._entities.clear()
        if self._session is not None:
            s, self._session = self._session, None
            try:
                s.close()
            except zenoh.ZError as e:  # "close operation timed out" under churn
                log.warning("zenoh session close: %s", e)

    @property
    def session(self) -> zenoh.Session:
        if self._session is None:
            raise BusError("the bus is not open")
        return self._session

    @property
    def zid(self) -> str:
        return str(self.session.zid())

    # -- pub/sub ----------------------------------------------------------------------
    def subscribe(self, keyexpr: str, inbox: Inbox) -> _Handle:
        sub = self.session.declare_subscriber(keyexpr, _direct(_sample_handoff(self._loop, inbox)))
        return self._own(sub)

    def put(self, key: str, payload: bytes) -> None:
        # BLOCK, not DROP: in lockstep a dropped move costs a whole deadline.
        self.session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)

    # -- query/reply -----------------------------------------------------------------
    def queryable(self, keyexpr: str, inbox: Inbox) -> _Handle:
        return self._own(self.session.declare_queryable(keyexpr, _direct(_query_handoff(self._loop, inbox))))

    async def get(self, selector: str, payload: bytes | None = None, timeout: float = 5.0) -> list[Sample]:
        """All replies to one query (errors come back with kind "error")."""
        inbox = Inbox()
        loop = self._loop
        done = object()

        def on_reply(r: zenoh.Reply) -> None:
            item = (Sample(str(r.ok.key_expr), r.ok.payload.to_bytes()) if r.ok is not None
                    else Sample(selector, r.err.payload.to_bytes(), "error"))
            try:
                loop.call_soon_threadsafe(inbox.offer, item)
            except RuntimeError:
                pass

        def on_done() -> None:
            try:
                loop.call_soon_threadsafe(inbox.offer, done)
            except RuntimeError:
                pass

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
        sub = self.session.liveliness().declare_subscriber(
            keyexpr, _direct(_sample_handoff(self._loop, inbox)), history=history)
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

"""What a node asks of its bus: `BusLike`, the one type `Bus`, `FaultyBus` and the tests'
`FakeBus` (tests/fakes.py) share, and the handles its declarations return.

Structural (`typing.Protocol`): nothing derives from these; mypy checks every bus against
them where it is made to stand for one (the bottom of this module for `Bus` and
`FaultyBus`, tests/fakes.py for the fake). The members are exactly what agent/, world/ and
the orchestrator's views call on the bus they are given; opening and closing a session
(`async with Bus(...)`) stays with whoever owns it. This module imports no zenoh: the
types it names are only looked up by the type checker.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    import asyncio

    from .bus import Inbox, Sample

__all__ = ["BusLike", "Handle", "Receiver", "RingLike"]


class Handle(Protocol):
    """A declaration (subscription, queryable, token): held until undeclared or the bus closes."""

    def undeclare(self) -> None:
        """Release the declaration now, before the bus closes."""
        ...


class RingLike(Handle, Protocol):
    """A subscription whose samples wait until the loop drains them (`Bus.ring`)."""

    @property
    def key(self) -> str:
        """The key expression subscribed to."""
        ...

    def drain(self) -> list[Sample]:
        """Everything queued since the last drain, oldest first (possibly nothing)."""
        ...


class Receiver(Protocol):
    """Where a subscription hands its samples (from a Zenoh thread): an `Inbox`, or what
    stands in front of one (foresight/bus/faults.py)."""

    oversize: int  # payloads over the subscription's max_payload, dropped before the hand-off

    def bind(self, loop: asyncio.AbstractEventLoop) -> None:
        """The loop to wake when an item arrives."""
        ...

    def push(self, item: Any, urgent: bool = True) -> None:
        """Any thread: queue `item`; urgent ones wake a waiting consumer."""
        ...


class BusLike(Protocol):
    """A node's session with the run, as the node sees it (the methods' doc is `Bus`'s)."""

    def put(self, key: str, payload: bytes, drop: bool = False) -> None:
        """Publish `payload` on `key`; drop=True: may be dropped under congestion."""
        ...

    def subscribe(self, keyexpr: str, inbox: Receiver, urgent: bool = True,
                  max_payload: int | None = None) -> Handle:
        """Samples on `keyexpr` go to `inbox`."""
        ...

    def ring(self, keyexpr: str, capacity: int = 64) -> RingLike:
        """A subscription whose samples wait until drained."""
        ...

    def queryable(self, keyexpr: str, inbox: Inbox) -> Handle:
        """Queries on `keyexpr` go to `inbox`."""
        ...

    async def get(self, selector: str, payload: bytes | None = None, timeout: float = 5.0) -> list[Sample]:
        """All replies to one query."""
        ...

    def declare_token(self, key: str) -> Handle:
        """A liveliness token on `key`."""
        ...

    def watch_liveliness(self, keyexpr: str, inbox: Inbox, history: bool = True) -> Handle:
        """Token appearances and disappearances on `keyexpr`, to `inbox`."""
        ...


if TYPE_CHECKING:  # for mypy only: the real bus and the faulty one are BusLike
    from .bus import Bus
    from .faults import FaultyBus

    def _both_are_buses(bus: Bus, faulty: FaultyBus) -> tuple[BusLike, BusLike]:
        return bus, faulty

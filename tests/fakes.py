"""Stand-ins for a node's surroundings: `FakeBus` (a foresight.bus.BusLike, checked by mypy:
records what a node declares and puts; delivers only what a test queues in a ring,
`FakeBus.deliver`, or answers to a query, `FakeBus.answer`) and `ManualClock`
(foresight.bus.clock: time moves when the test says)."""

from __future__ import annotations

import asyncio
import heapq
import itertools
from typing import TYPE_CHECKING

from foresight.bus import Inbox, IncomingQuery, Receiver, Sample

if TYPE_CHECKING:
    from foresight.bus import BusLike
    from foresight.bus.clock import Clock


class FakeHandle:
    """A declaration: listed in its bus's `declared` until undeclared."""

    def __init__(self, bus: FakeBus, kind: str, key: str) -> None:
        self.bus, self.kind, self.key = bus, kind, key
        bus.declared.append((kind, key))

    def undeclare(self) -> None:
        self.bus.declared.remove((self.kind, self.key))


class FakeRing(FakeHandle):
    """A ring subscription: tests append Samples to `queued`; drain() takes them."""

    def __init__(self, bus: FakeBus, key: str) -> None:
        super().__init__(bus, "ring", key)
        self.queued: list[Sample] = []

    def drain(self) -> list[Sample]:
        out, self.queued = self.queued, []
        return out


class FakeBus:
    """A bus that sends nothing: see the module doc."""

    def __init__(self) -> None:
        self.declared: list[tuple[str, str]] = []
        self.puts: list[tuple[str, bytes]] = []
        self.rings: dict[str, FakeRing] = {}
        self.answers: dict[str, list[bytes]] = {}
        self.inboxes: dict[str, Receiver] = {}  # key expression -> the inbox it was subscribed with

    def subscribe(self, keyexpr: str, inbox: Receiver, urgent: bool = True,
                  max_payload: int | None = None) -> FakeHandle:
        self.inboxes[keyexpr] = inbox
        return FakeHandle(self, "sub", keyexpr)

    def answer(self, keyexpr: str, payload: bytes) -> None:
        """A reply to the next get on keyexpr."""
        self.answers.setdefault(keyexpr, []).append(payload)

    async def get(self, selector: str, payload: bytes | None = None, timeout: float = 5.0) -> list[Sample]:
        return [Sample(selector, p) for p in self.answers.pop(selector, [])]

    def ring(self, keyexpr: str, capacity: int = 64) -> FakeRing:
        ring = self.rings[keyexpr] = FakeRing(self, keyexpr)
        return ring

    def deliver(self, sample: Sample) -> None:
        """Queue a sample in the ring whose key it is (as the router would)."""
        self.rings[sample.key].queued.append(sample)

    def queryable(self, keyexpr: str, inbox: Inbox) -> FakeHandle:
        return FakeHandle(self, "queryable", keyexpr)

    def watch_liveliness(self, keyexpr: str, inbox: Inbox, history: bool = True) -> FakeHandle:
        return FakeHandle(self, "liveliness", keyexpr)

    def declare_token(self, key: str) -> FakeHandle:
        return FakeHandle(self, "token", key)

    def put(self, key: str, payload: bytes, drop: bool = False) -> None:
        self.puts.append((key, bytes(payload)))

    def subs(self, kind: str = "sub") -> list[str]:
        return sorted(k for kd, k in self.declared if kd == kind)


class FakeQuery(IncomingQuery):
    """A query whose replies are kept (`replies`) and whose closing is noted (`closed`)."""

    def __init__(self, key: str, payload: bytes) -> None:
        super().__init__(None, key, payload)  # type: ignore[arg-type]  # no zenoh query behind it
        self.replies: list[tuple[str, bytes]] = []
        self.closed = False

    def reply(self, key: str, payload: bytes) -> None:
        self.replies.append((key, payload))

    def close(self) -> None:
        self.closed = True


class ManualClock:
    """A foresight.bus.clock.Clock whose time moves only in `advance`. `advance(dt)` moves it in
    steps to every due sleeper and returns once the node has run as far as it can at the new
    time (every task is waiting again: on this clock, or on its inbox)."""

    def __init__(self, start: float = 1000.0) -> None:
        self.t = start
        self._sleepers: list[tuple[float, int, asyncio.Future[None]]] = []
        self._order = itertools.count()

    def now(self) -> float:
        return self.t

    async def sleep_until(self, t: float) -> None:
        if t <= self.t:
            await asyncio.sleep(0)
            return
        fut: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        heapq.heappush(self._sleepers, (t, next(self._order), fut))
        await fut

    async def settle(self, rounds: int = 50) -> None:
        """Let every ready task run (the loop's own scheduling; no time passes)."""
        for _ in range(rounds):
            await asyncio.sleep(0)

    async def advance(self, dt: float) -> None:
        end = self.t + dt
        await self.settle()
        while self._sleepers and self._sleepers[0][0] <= end:
            t, _, fut = heapq.heappop(self._sleepers)
            self.t = max(self.t, t)
            if not fut.done():
                fut.set_result(None)
            await self.settle()
        self.t = end
        await self.settle()


if TYPE_CHECKING:  # for mypy (pyproject.toml checks this file): the fakes are what they stand for
    def _is_a_bus(bus: FakeBus) -> BusLike:
        return bus

    def _is_a_clock(clock: ManualClock) -> Clock:
        return clock

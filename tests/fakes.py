"""Stand-ins for a node's surroundings: `FakeBus` (foresight.bus.Bus: records what a node declares
and puts; delivers only what a test queues in a ring, `FakeBus.deliver`, or answers to a
query, `FakeBus.answer`) and `ManualClock` (foresight.bus.clock: time moves when the test says)."""

from __future__ import annotations

import asyncio
import heapq
import itertools

from foresight.bus import IncomingQuery, Sample


class FakeHandle:
    def __init__(self, bus, kind, key):
        self.bus, self.kind, self.key = bus, kind, key
        bus.declared.append((kind, key))

    def undeclare(self):
        self.bus.declared.remove((self.kind, self.key))


class FakeRing(FakeHandle):
    """A ring subscription: tests append Samples to `queued`; drain() takes them."""

    def __init__(self, bus, key):
        super().__init__(bus, "ring", key)
        self.queued = []

    def drain(self):
        out, self.queued = self.queued, []
        return out


class FakeBus:
    def __init__(self):
        self.declared: list[tuple[str, str]] = []
        self.puts: list[tuple[str, bytes]] = []
        self.rings: dict[str, FakeRing] = {}
        self.answers: dict[str, list[bytes]] = {}
        self.inboxes: dict[str, object] = {}  # key expression -> the inbox it was subscribed with

    def subscribe(self, keyexpr, inbox, urgent=True):
        self.inboxes[keyexpr] = inbox
        return FakeHandle(self, "sub", keyexpr)

    def answer(self, keyexpr, payload):
        """A reply to the next get on keyexpr."""
        self.answers.setdefault(keyexpr, []).append(payload)

    async def get(self, selector, payload=None, timeout=5.0):
        return [Sample(selector, p) for p in self.answers.pop(selector, [])]

    def ring(self, keyexpr, capacity=64):
        ring = self.rings[keyexpr] = FakeRing(self, keyexpr)
        return ring

    def deliver(self, sample):
        """Queue a sample in the ring whose key it is (as the router would)."""
        self.rings[sample.key].queued.append(sample)

    def queryable(self, keyexpr, inbox):
        return FakeHandle(self, "queryable", keyexpr)

    def watch_liveliness(self, keyexpr, inbox, history=True):
        return FakeHandle(self, "liveliness", keyexpr)

    def declare_token(self, key):
        return FakeHandle(self, "token", key)

    def put(self, key, payload, drop=False):
        self.puts.append((key, bytes(payload)))

    def subs(self, kind="sub"):
        return sorted(k for kd, k in self.declared if kd == kind)


class FakeQuery(IncomingQuery):
    def __init__(self, key, payload):
        super().__init__(None, key, payload)
        self.replies: list[tuple[str, bytes]] = []
        self.closed = False

    def reply(self, key, payload):
        self.replies.append((key, payload))

    def close(self):
        self.closed = True


class ManualClock:
    """A foresight.bus.clock.Clock whose time moves only in `advance`. `advance(dt)` moves it in
    steps to every due sleeper and returns once the node has run as far as it can at the new
    time (every task is waiting again: on this clock, or on its inbox)."""

    def __init__(self, start: float = 1000.0) -> None:
        self.t = start
        self._sleepers: list[tuple[float, int, asyncio.Future]] = []
        self._order = itertools.count()

    def now(self) -> float:
        return self.t

    async def sleep_until(self, t: float) -> None:
        if t <= self.t:
            await asyncio.sleep(0)
            return
        fut = asyncio.get_running_loop().create_future()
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

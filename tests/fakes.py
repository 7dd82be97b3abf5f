"""A stand-in for core.bus.Bus: records what a node declares and puts; delivers only what a
test queues in a ring (`FakeBus.deliver`)."""

from __future__ import annotations

from core.bus import IncomingQuery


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

    def subscribe(self, keyexpr, inbox, urgent=True):
        return FakeHandle(self, "sub", keyexpr)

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

"""A stand-in for core.bus.Bus: records what a node declares and puts, delivers nothing."""

from __future__ import annotations

from core.bus import IncomingQuery


class FakeHandle:
    def __init__(self, bus, kind, key):
        self.bus, self.kind, self.key = bus, kind, key
        bus.declared.append((kind, key))

    def undeclare(self):
        self.bus.declared.remove((self.kind, self.key))


class FakeBus:
    def __init__(self):
        self.declared: list[tuple[str, str]] = []
        self.puts: list[tuple[str, bytes]] = []

    def subscribe(self, keyexpr, inbox):
        return FakeHandle(self, "sub", keyexpr)

    def queryable(self, keyexpr, inbox):
        return FakeHandle(self, "queryable", keyexpr)

    def watch_liveliness(self, keyexpr, inbox, history=True):
        return FakeHandle(self, "liveliness", keyexpr)

    def declare_token(self, key):
        return FakeHandle(self, "token", key)

    def put(self, key, payload):
        self.puts.append((key, bytes(payload)))

    def subs(self):
        return sorted(k for kind, k in self.declared if kind == "sub")


class FakeQuery(IncomingQuery):
    def __init__(self, key, payload):
        super().__init__(None, key, payload)
        self.replies: list[tuple[str, bytes]] = []
        self.closed = False

    def reply(self, key, payload):
        self.replies.append((key, payload))

    def close(self):
        self.closed = True

"""Message faults in a node's own bus layer: drop or delay a share of what it sends or receives.

`FaultyBus(bus, windows, seed, now)` wraps a bus (any `BusLike`: a `Bus`, or a test's fake). Each window applies from tick `from`
to tick `until` (exclusive; None = to the end) of the node's clock `now()`:

- ``drop_out`` / ``drop_in``: probability that a put / a delivered sample is dropped;
- ``delay_out`` / ``delay_in``: seconds by which a put / a delivered sample is held back.

Outgoing: `put` (moves, readies). Incoming: samples of `subscribe` and `ring`
subscriptions (ticks, respawn orders, cell states). Liveliness and queries (joining) are
never touched: a fault plan's `kill` / `stop` act on those. Drops are drawn from one
seeded `random.Random` per node, so a plan replays the same decisions for the same
arrival order. A delayed put is re-issued from the loop (`call_later`); a delayed sample
is handed to the inbox later (on the loop), or kept back in a ring until it is due.
"""

from __future__ import annotations

import asyncio
import random
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import zenoh

from .bus import BusError, Inbox, Sample
from .protocol import BusLike, Handle, Receiver, RingLike

__all__ = ["FaultCounters", "FaultWindow", "FaultyBus", "windows_from_json"]


@dataclass(frozen=True, kw_only=True)
class FaultWindow:
    """Faults from tick `start` to `until` (exclusive; None: to the end): drop
    probabilities in [0, 1], delays in seconds. Raises ValueError out of range."""

    start: int
    until: int | None = None
    drop_out: float = 0.0
    drop_in: float = 0.0
    delay_out: float = 0.0
    delay_in: float = 0.0

    def __post_init__(self) -> None:
        for k in ("drop_out", "drop_in"):
            if not 0.0 <= getattr(self, k) <= 1.0:
                raise ValueError(f"{k} must be in [0, 1], got {getattr(self, k)}")
        for k in ("delay_out", "delay_in"):
            if not 0.0 <= getattr(self, k) <= 3600.0:
                raise ValueError(f"{k} must be in [0, 3600] s, got {getattr(self, k)}")
        if self.start < 0 or (self.until is not None and self.until <= self.start):
            raise ValueError(f"need 0 <= from < until, got {self.start}, {self.until}")

    def active(self, t: int) -> bool:
        """Whether tick `t` falls in the window."""
        return self.start <= t and (self.until is None or t < self.until)


_KEYS = {"from", "until", "drop_out", "drop_in", "delay_out", "delay_in"}


def windows_from_json(spec: dict[str, Any]) -> tuple[list[FaultWindow], int]:
    """{"seed": int, "windows": [{"from", "until", "drop_out", ...}, ...]} -> (windows, seed)."""
    if not isinstance(spec, dict) or set(spec) - {"seed", "windows"}:
        raise ValueError(f"fault spec must be {{seed, windows}}, got {spec!r:.200}")
    out = []
    for w in spec.get("windows", []):
        if not isinstance(w, dict) or set(w) - _KEYS or "from" not in w:
            raise ValueError(f"bad fault window {w!r:.200} (keys: {sorted(_KEYS)})")
        out.append(FaultWindow(start=int(w["from"]), until=w.get("until"),
                               **{k: float(w[k]) for k in _KEYS - {"from", "until"} if k in w}))
    return out, int(spec.get("seed", 0))


class FaultCounters:
    """What a FaultyBus did: messages dropped and delayed, each way (a robot's stats report them)."""

    def __init__(self) -> None:
        self.dropped_out = self.dropped_in = self.delayed_out = self.delayed_in = 0

    def as_dict(self) -> dict[str, int]:
        """dropped_out, dropped_in, delayed_out, delayed_in."""
        return dict(self.__dict__)


class FaultyBus:
    """The `BusLike` interface, with faults. What faults leave alone goes to the inner bus:
    the rest of `BusLike` explicitly, anything else (a test fake's extras) by name."""

    def __init__(self, bus: BusLike, windows: Iterable[FaultWindow], seed: int, now: Callable[[], int]) -> None:
        self._bus = bus
        self._windows = list(windows)
        self._rng = random.Random(seed)
        self._now = now
        self.counters = FaultCounters()

    if not TYPE_CHECKING:  # hidden from mypy, which then sees whether BusLike is all here
        def __getattr__(self, name: str) -> Any:
            return getattr(self._bus, name)

    def _window(self) -> FaultWindow | None:
        t = self._now()
        for w in self._windows:
            if w.active(t):
                return w
        return None

    def _drop(self, p: float) -> bool:
        return p > 0.0 and self._rng.random() < p

    # -- outgoing --------------------------------------------------------------------
    def put(self, key: str, payload: bytes, drop: bool = False) -> None:
        """The inner put, unless the window drops it or holds it back `delay_out` s (on the loop)."""
        w = self._window()
        if w is not None:
            if self._drop(w.drop_out):
                self.counters.dropped_out += 1
                return
            if w.delay_out > 0.0:
                self.counters.delayed_out += 1
                asyncio.get_running_loop().call_later(w.delay_out, self._late_put, key, payload, drop)
                return
        self._bus.put(key, payload, drop)

    def _late_put(self, key: str, payload: bytes, drop: bool) -> None:
        try:
            self._bus.put(key, payload, drop)
        except (zenoh.ZError, BusError):  # the session closed in between: lost, like a drop
            self.counters.dropped_out += 1

    # -- incoming --------------------------------------------------------------------
    def subscribe(self, keyexpr: str, inbox: Receiver, urgent: bool = True,
                  max_payload: int | None = None) -> Handle:
        """The inner subscribe, its samples dropped or delayed on their way to `inbox`."""
        return self._bus.subscribe(keyexpr, _FaultyInbox(self, inbox), urgent, max_payload)

    def ring(self, keyexpr: str, capacity: int = 64) -> _FaultyRing:
        """The inner ring, its samples dropped or held back as they are drained."""
        return _FaultyRing(self, self._bus.ring(keyexpr, capacity))

    # -- untouched: joining and liveliness (a fault plan's kill / stop act on those) ----
    def queryable(self, keyexpr: str, inbox: Inbox) -> Handle:
        """The inner bus's, untouched."""
        return self._bus.queryable(keyexpr, inbox)

    async def get(self, selector: str, payload: bytes | None = None, timeout: float = 5.0) -> list[Sample]:
        """The inner bus's, untouched (joining is never faulted)."""
        return await self._bus.get(selector, payload, timeout)

    def declare_token(self, key: str) -> Handle:
        """The inner bus's, untouched."""
        return self._bus.declare_token(key)

    def watch_liveliness(self, keyexpr: str, inbox: Inbox, history: bool = True) -> Handle:
        """The inner bus's, untouched."""
        return self._bus.watch_liveliness(keyexpr, inbox, history)


class _FaultyInbox:
    """Stands between a subscription's hand-off (on a Zenoh thread) and the real inbox."""

    def __init__(self, fb: FaultyBus, inbox: Receiver) -> None:
        self._fb, self._inbox = fb, inbox
        self._loop: asyncio.AbstractEventLoop | None = None

    @property
    def oversize(self) -> int:
        """The real inbox's count: what the hand-off drops for size is dropped before us."""
        return self._inbox.oversize

    @oversize.setter
    def oversize(self, n: int) -> None:
        self._inbox.oversize = n

    def bind(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop
        self._inbox.bind(loop)

    def push(self, item: Any, urgent: bool = True) -> None:
        fb = self._fb
        w = fb._window()
        if w is not None:
            if fb._drop(w.drop_in):
                fb.counters.dropped_in += 1
                return
            if w.delay_in > 0.0 and self._loop is not None:
                fb.counters.delayed_in += 1
                try:  # a hand-off: the loop schedules the late delivery
                    self._loop.call_soon_threadsafe(self._loop.call_later, w.delay_in, self._inbox.push, item, urgent)
                except RuntimeError:
                    pass
                return
        self._inbox.push(item, urgent)


class _FaultyRing:
    """A ring subscription whose samples are dropped or held back as they are drained."""

    def __init__(self, fb: FaultyBus, ring: RingLike) -> None:
        self._fb, self._ring = fb, ring
        self._held: list[tuple[float, Sample]] = []  # (due, sample), delayed deliveries
        self.key = ring.key

    def drain(self) -> list[Sample]:
        fb, now = self._fb, time.monotonic()
        out = [s for due, s in self._held if due <= now]
        self._held = [(due, s) for due, s in self._held if due > now]
        for s in self._ring.drain():
            w = fb._window()
            if w is not None and fb._drop(w.drop_in):
                fb.counters.dropped_in += 1
            elif w is not None and w.delay_in > 0.0:
                fb.counters.delayed_in += 1
                self._held.append((now + w.delay_in, s))
            else:
                out.append(s)
        return out

    def undeclare(self) -> None:
        self._ring.undeclare()

"""What the orchestrator knows of a run from the bus alone: ticks, events, liveliness.

One monitor for both ways in: `launch` (which also supervises the processes it started,
replaces lost robots and runs fault plans) and `attach` (which also keeps a record of a
fleet someone else started). Both feed it every sample they receive; it validates each
(wire.decode), counts and drops what is malformed, drops what is stale or repeated (a
tick not newer than the last one; an event whose natural id was seen: a robot collides at
most once a tick, is lost once and joins once, since ids are never reused) and tells its
owner about the rest through three hooks. With an EventStore, every new event is
committed to it as it comes, and a monitor started on the same store carries on the same
record (what it hears again counts as a duplicate). Pages of the world's event log
(docs/protocol.md section 15) go through the same checks and the same natural ids: an
event both heard and read from the log is stored once. `catch_up(bus)` reads that log
from where this record had got to: the one way both launch and attach learn what they
missed (attach on starting, on the world's token appearing and on the end tick; launch
when the world's token comes back after it was gone).
"""

from __future__ import annotations

import collections
import logging
import time
from collections.abc import Callable
from typing import Any

from foresight import wire
from foresight.bus import Bus, Sample

from .events import EventStore

__all__ = ["LOG_TIMEOUT", "RunMonitor"]

log = logging.getLogger("monitor")

LOG_TIMEOUT = 5.0  # s: one page of the world's event log
RECENT = 3.0  # s of the world's clock over which `world_rate` is measured
RECENT_MIN = 1.0  # s: a shorter span says nothing yet (the first periods' jitter)

EventHook = Callable[[str, dict[str, Any]], None]


class RunMonitor:
    """The state of one run as heard on the bus; `handle(sample)` for every sample.

    Hooks: on_tick(msg) for every new tick (the end tick too), on_event(kind, record) for
    every new collision / lost / joined event (record: the message without its envelope,
    plus "event" and "sent_time"), on_liveliness(role, ident, alive) for every token change.
    """

    def __init__(self, run: str, *, clock: Callable[[], float] = time.monotonic,
                 on_tick: Callable[[wire.TickMsg], None] | None = None, on_event: EventHook | None = None,
                 on_liveliness: Callable[[str, str, bool], None] | None = None,
                 store: EventStore | None = None) -> None:
        self.run = wire.check_run_id(run)
        self.store = store
        self.clock = clock
        self.on_tick, self.on_event, self.on_liveliness = on_tick, on_event, on_liveliness
        # liveliness
        self.robots_alive: set[int] = set()
        self.robots_seen: set[int] = set()
        self.alive_max = 0
        self.world_seen = False
        self.world_alive = False
        self.world_gone_at: float | None = None
        # ticks
        self.tick: int | None = None
        self.ticks_seen = 0
        self.tick_gaps = 0
        self.first_tick: int | None = None
        self.first_tick_time: float | None = None
        self.last_tick_time: float | None = None
        self.active_first: int | None = None
        self.active_last: int | None = None
        self.active_ids: set[int] = set()
        self.recent: collections.deque[tuple[int, float]] = collections.deque()  # (t, world's stamp), RECENT s
        self.ended = False
        self.end_time: float | None = None
        # events, by natural id
        self.collisions: dict[tuple[int, int], dict[str, Any]] = {}
        self.collision_messages = 0  # every collision message heard, repeats included
        self.lost: dict[int, dict[str, Any]] = {}
        self.joined: dict[int, dict[str, Any]] = {}
        self.duplicates = 0  # repeats heard live (a live copy of what the log gave first is none)
        self.from_log = 0  # events first learned from the world's event log (missed live)
        self.log_known = 0  # entries of the log already known (heard live, or read before)
        # Read from the log, not yet heard live: the live copy may still be on its way (the
        # subscription is made before the log is read, so the two overlap) and is no repeat.
        self._logged_first: set[Any] = set()
        self.live_after_log = 0
        self.malformed = 0
        self._logged: set[str] = set()
        self._log_position = 0  # without a store: how far the world's event log is read
        self._query_seq = 0
        self.restored = 0  # events an earlier monitor of this run had stored
        if store is not None:  # a monitor started again carries on the same record
            for rec in store.events():
                self._stores[rec["event"]][self._ident(rec["event"], rec)] = rec
                self.restored += 1

    @property
    def _stores(self) -> dict[str, dict[Any, dict[str, Any]]]:
        return {"collision": self.collisions, "lost": self.lost, "joined": self.joined}

    @staticmethod
    def _ident(kind: str, msg: wire.EventMsg | dict[str, Any]) -> Any:
        return (msg["tick"], msg["robot"]) if kind == "collision" else msg["robot"]

    # -- inbound ---------------------------------------------------------------------
    def handle(self, item: Sample) -> None:
        """One sample from the bus: liveliness, a tick or an event (malformed: counted, logged
        once per kind)."""
        try:
            key = wire.parse_key(self.run, item.key)
        except wire.WireError as e:
            self._bad("key", e)
            return
        try:
            if key.kind == "alive":
                self._liveliness(*key.args, alive=item.kind == "put")
            elif key.kind == "tick":
                self._tick(wire.decode("tick", item.payload))
            elif key.kind == "event":
                self._event(key.args[0], wire.decode(key.args[0], item.payload))
        except wire.WireError as e:
            self._bad(key.kind if key.kind != "event" else key.args[0], e)

    def _bad(self, what: str, err: Exception) -> None:
        self.malformed += 1
        if what not in self._logged:
            self._logged.add(what)
            log.warning("dropped a malformed %s message (counting further ones silently): %s", what, err)

    def _liveliness(self, role: str, ident: str, *, alive: bool) -> None:
        if role == "robot":
            if not ident.isdigit():
                raise wire.WireError(f"robot token with a non-numeric id {ident!r}")
            rid = int(ident)
            if alive:
                self.robots_alive.add(rid)
                self.robots_seen.add(rid)
                self.alive_max = max(self.alive_max, len(self.robots_alive))
            else:
                self.robots_alive.discard(rid)
        elif role == "world":
            self.world_alive = alive
            if alive:
                self.world_seen = True
                self.world_gone_at = None
            elif self.world_gone_at is None:
                self.world_gone_at = self.clock()
        if self.on_liveliness is not None:
            self.on_liveliness(role, ident, alive)

    def _tick(self, msg: wire.TickMsg) -> None:
        t = msg["t"]
        if self.tick is not None and t <= self.tick:
            self.duplicates += 1  # not newer than the last one: stale or replayed
            return
        now = self.clock()
        if msg["end"]:
            self.ended, self.end_time, self.tick = True, now, t
        else:
            if self.tick is not None and t != self.tick + 1:
                self.tick_gaps += t - self.tick - 1
            self.tick = t
            self.ticks_seen += 1
            self.recent.append((t, msg["time"]))
            while len(self.recent) > 2 and self.recent[1][1] <= msg["time"] - RECENT:
                self.recent.popleft()  # the window covers RECENT s, or the last two ticks
            if self.first_tick is None:
                self.first_tick = t
            ids = [rid for cell in msg["cells"] for rid in cell.robots]
            self.active_ids.update(ids)
            self.active_last = len(ids)
            if self.first_tick_time is None:
                self.first_tick_time = now
                self.active_first = len(ids)
            self.last_tick_time = now
        if self.on_tick is not None:
            self.on_tick(msg)

    @property
    def log_position(self) -> int:
        """How many entries of the world's event log are read and stored (kept in the
        store, if there is one: a monitor started again carries on from there)."""
        return self.store.log_position() if self.store is not None else self._log_position

    def _set_log_position(self, n: int) -> None:
        if self.store is not None:
            self.store.set_log_position(n)
        else:
            self._log_position = n

    async def catch_up(self, bus: Bus) -> None:
        """Read the world's event log from `log_position` to its end, page by page; every
        entry goes through the same checks as a live event (handled once, by natural id;
        on_event is told of each new one). No answer (no world yet, or it has gone):
        nothing to read now. Subscribe to the events first, so nothing falls in between."""
        key, pos, reset = wire.event_log_key(self.run), self.log_position, False
        while True:
            self._query_seq += 1
            query = wire.encode("event_query", seq=self._query_seq, time=time.time(), since=pos, limit=wire.MAX_PAGE)
            try:
                replies = await bus.get(key, query, timeout=LOG_TIMEOUT)
            except TimeoutError:
                log.warning("the world's event log did not answer within %.0f s", LOG_TIMEOUT)
                return
            got = next((g for r in replies if r.kind == "put" and r.key == key
                        and (g := self.log_page(r.payload, pos)) is not None), None)
            if got is None:
                return
            nxt, total = got
            if total < pos and not reset:  # a position from another log (another world of this run id)
                log.warning("the world's event log holds %d events, fewer than the %d read: reading it from 0",
                            total, pos)
                pos, reset = 0, True
                continue
            if nxt > pos:
                self._set_log_position(nxt)  # after the events it covers are stored
            if nxt >= total or nxt == pos:
                if self.from_log:
                    log.info("event log read to %d: %d events missed live so far", nxt, self.from_log)
                return
            pos = nxt

    def log_page(self, payload: bytes, since: int) -> tuple[int, int] | None:
        """One reply of the world's event log to a query from position `since`: each entry
        validated as its kind (a malformed one is counted and dropped) and stored if new.
        Returns (the position after the page, the log's total), or None for a malformed page."""
        try:
            page = wire.decode("event_page", payload)
            if page["since"] != since:
                raise wire.WireError(f"event_page: asked from {since}, got a page from {page['since']}")
        except wire.WireError as e:
            self._bad("event_page", e)
            return None
        for entry in page["events"]:
            try:
                self._event(entry.kind, wire.decode(entry.kind, entry.payload), live=False)
            except wire.WireError as e:
                self._bad(f"logged {entry.kind}", e)
        return since + len(page["events"]), page["total"]

    def _event(self, kind: str, msg: wire.EventMsg, live: bool = True) -> None:
        if kind == "collision" and live:
            self.collision_messages += 1
        store, ident = self._stores[kind], self._ident(kind, msg)
        if ident in store:
            if not live:
                self.log_known += 1
            elif ident in self._logged_first:
                self._logged_first.discard(ident)
                self.live_after_log += 1
            else:
                self.duplicates += 1
            return
        if not live:
            self.from_log += 1
            self._logged_first.add(ident)
        rec = {"event": kind, **{k: list(v) if isinstance(v, tuple) else v for k, v in msg.items()
                                 if k not in ("v", "seq", "time")}, "sent_time": msg["time"]}
        store[ident] = rec
        if self.store is not None:
            self.store.add(kind, rec)  # committed before anyone is told
        if self.on_event is not None:
            self.on_event(kind, rec)

    # -- what it adds up to ----------------------------------------------------------
    def ticks_per_second(self) -> float | None:
        """The observed tick rate between the first and the last tick seen."""
        span = (self.last_tick_time or 0.0) - (self.first_tick_time or 0.0)
        return (self.ticks_seen - 1) / span if self.ticks_seen > 1 and span > 0 else None

    def world_rate(self) -> float | None:
        """The world's periods per second over its last RECENT s (or its last two ticks, if
        further apart), by the stamps of its own ticks (the world's clock: what the launcher's
        own delays do not change); None while they span less than RECENT_MIN s. A tick
        dropped on the way counts all the same (by its number)."""
        if len(self.recent) < 2:
            return None
        (t0, s0), (t1, s1) = self.recent[0], self.recent[-1]
        return (t1 - t0) / (s1 - s0) if s1 - s0 >= RECENT_MIN else None

    def sorted_events(self, kind: str) -> list[dict[str, Any]]:
        """The events of `kind` heard or restored, in (tick, robot) order."""
        return sorted(self._stores[kind].values(), key=lambda e: (e["tick"], e["robot"]))

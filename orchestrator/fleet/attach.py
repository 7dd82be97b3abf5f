"""Attach to a running fleet (e.g. a compose fleet) as a Zenoh client and record the run.

`foresight attach --run RUN --connect tcp/HOST:PORT --out DIR [--config-json F]
[--world-dir D] [--ready-file F] [--timeout S]`: its options are
foresight.core.nodeopts.AttachOptions (names, helps and defaults), its bus a BusConfig.

It starts nothing: the router, the world and the agents are someone else's processes
(containers of compose.yaml, or the host processes of tests/integration/test_compose_topology.py).
It watches liveliness (`swarm/<run>/alive/*/*`, with history, so attaching late still sees
who is there), the world's ticks and its events (docs/protocol.md, sections 2 and 7) and
writes `<out>/<run>/`:

- `provenance.json` at the start (foresight.core.provenance, plus the router and the config),
- `events.jsonl` as things happen: every collision/lost/joined event as the world sent it,
  liveliness changes, the first and the end tick, each with the local receive time,
- `summary.json` at the end, atomically: the bus-side counts (collisions, agents seen, lost,
  replaced, ticks, observed tick rate) and, when the world's own record is readable
  (`--world-dir`, a shared volume in compose), its mean potential and a cross-check.

Events are also stored, as they come, in `events.sqlite` (orchestrator/fleet/events.py,
keyed by each event's natural id), and what attach missed while it was not there (killed,
started again: `foresight attach` on the same `--out` carries on the same record) it reads
from the world's event log (`swarm/<run>/events/log`, docs/protocol.md section 15): it
subscribes first, then reads the log from where it had got to, on starting, whenever the
world's token appears (the world came up, or a router restart made it blink) and on the
end tick. Nothing is missing and nothing is stored twice.

The run is over when the world publishes the end tick; attach then waits (bounded) for the
world's liveliness token to go, so that the world has written world.json. If the world's
token goes without an end tick and does not come back within `world_grace` (a router
restart makes every token blink), the summary says "world lost".

Exit codes: 0 the run completed, 1 the timeout passed, 2 cannot connect / bad arguments,
3 the world went away before the end, 130 stopped by a signal (a summary is written in
every case but 2).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import time
from collections.abc import Callable
from typing import Any

from foresight import wire
from foresight.bus import (
    Bus,
    BusConfig,
    Inbox,
)
from foresight.core.nodeopts import AttachOptions
from foresight.core.params import Config
from foresight.core.provenance import provenance
from foresight.rundir import RunDir

from .events import EventStore
from .monitor import RunMonitor

__all__ = ["EXIT_CODES", "Attach", "attach", "attach_async"]

log = logging.getLogger("attach")

EVENTS_DB = RunDir.EVENTS_DB  # the durable record (orchestrator/fleet/events.py)
EXIT_CODES = {"complete": 0, "timeout": 1, "world lost": 3, "interrupted": 130}


class Attach:
    """One attached run: a RunMonitor fed from the bus, a record of what it hears;
    `run_async()` drives it until the run ends. Of `opts` it uses the run, out, world_dir,
    timeout, world_grace and linger; config (the run's Config, for the summary) is read from
    opts.config_json by the caller, and on_ready (called once subscribed) is the caller's."""

    def __init__(self, bus_config: BusConfig, opts: AttachOptions, *, config: Config | None = None,
                 on_ready: Callable[[], None] | None = None) -> None:
        self.bus_config = bus_config
        self.run = wire.check_run_id(opts.run)
        self.rd = RunDir(opts.out / self.run)  # its files: foresight/rundir.py
        self.run_dir = self.rd.path
        self.cfg = config
        self.world_dir = opts.world_dir
        self.timeout = opts.timeout if opts.timeout > 0 else None
        self.world_grace = opts.world_grace
        self.linger = opts.linger
        self.on_ready = on_ready
        self.inbox = Inbox()
        self.store: EventStore | None = None  # opened with the run directory, in run_async
        self.mon: RunMonitor = RunMonitor(self.run)
        self._events: Any = None
        self._t0 = 0.0
        self._last_log = 0.0
        self._catch_up_due = True  # read the world's event log before the next sample
        self.status = "interrupted"

    @property
    def ended(self) -> bool:
        """Whether the world's end tick has been heard."""
        return self.mon.ended

    # -- the loop --------------------------------------------------------------------
    async def run_async(self) -> dict[str, Any]:
        """Record the run until it ends (complete, world lost, timeout): config and provenance,
        the event store, then the bus. Returns the summary (also in summary.json)."""
        loop = asyncio.get_running_loop()
        rd = self.rd.create(exist_ok=True)
        with contextlib.suppress(FileNotFoundError):
            (rd / rd.SUMMARY).unlink()  # a summary here is always this attach's
        if self.cfg is not None:
            rd.write_json(rd.CONFIG, self.cfg.to_dict())
        rd.write_json(rd.PROVENANCE, provenance(
            run=self.run, mode="lockstep", role="attach", router=list(self.bus_config.connect),
            config=self.cfg.to_dict() if self.cfg is not None else None,
            image_revision=os.environ.get("FORESIGHT_REVISION")))
        self._t0 = loop.time()
        # started again on the same run directory (after a crash, a kill): carry on the same
        # record. The store has every event once; events.jsonl is appended to.
        self.store = EventStore(rd / rd.EVENTS_DB)
        self.mon = RunMonitor(self.run, clock=lambda: asyncio.get_running_loop().time(),
                              on_tick=self._on_tick, on_event=lambda kind, rec: self._record(rec),
                              on_liveliness=self._on_liveliness, store=self.store)
        if self.mon.restored:
            log.info("carrying on the record of run %s: %d events stored before", self.run, self.mon.restored)
        self._events = rd.open_events(append=True)  # closed in the finally below
        try:
            async with Bus(self.bus_config) as bus:
                bus.subscribe(wire.tick_key(self.run), self.inbox)
                bus.subscribe(wire.event_sub(self.run), self.inbox)
                bus.watch_liveliness(wire.alive_sub(self.run, "*"), self.inbox)
                bus.declare_token(wire.alive_key(self.run, "orchestrator", 0))
                log.info("attached to run %s via %s", self.run, ", ".join(self.bus_config.connect))
                if self.on_ready is not None:
                    self.on_ready()
                self.status = await self._pump(bus)
        finally:
            self._events.close()
        return self.finish()

    def close(self) -> None:
        """Close the event store (idempotent)."""
        if self.store is not None:
            self.store.close()
            self.store = None

    async def _pump(self, bus: Bus) -> str:
        loop = asyncio.get_running_loop()
        mon = self.mon
        hard = self._t0 + self.timeout if self.timeout is not None else None
        while True:
            if self._catch_up_due:  # subscribed already: what is put meanwhile waits in the inbox
                self._catch_up_due = False
                await self._catch_up(bus)
            now = loop.time()
            end_by = mon.end_time + self.linger if mon.end_time is not None else None
            lost_by = mon.world_gone_at + self.world_grace if mon.world_gone_at is not None and not mon.ended else None
            if mon.ended and (not mon.world_alive or (end_by is not None and now >= end_by)):
                return "complete"  # the world has exited (its world.json is written) or lingered
            if lost_by is not None and now >= lost_by:
                return "world lost"
            if hard is not None and now >= hard:
                return "timeout"
            wake = [t for t in (hard, end_by, lost_by) if t is not None]
            try:
                async with asyncio.timeout(max(0.0, min(wake) - now) if wake else None):
                    item = await self.inbox.get()
            except TimeoutError:
                continue
            mon.handle(item)
            self._progress()

    async def _catch_up(self, bus: Bus) -> None:
        """What was missed, from the world's event log (RunMonitor.catch_up), from the
        position stored in events.sqlite."""
        await self.mon.catch_up(bus)

    # -- the record ------------------------------------------------------------------
    def _record(self, rec: dict[str, Any]) -> None:
        rec = {"recv_time": round(time.time(), 6), **rec}
        self._events.write(rec)  # flushed

    def _on_liveliness(self, role: str, ident: str, alive: bool) -> None:
        if role == "world" and alive:
            self._catch_up_due = True  # it came up, or came back (a router restart): read what was missed
        self._record({"event": "liveliness", "role": role, "id": ident, "alive": alive})

    def _on_tick(self, msg: wire.TickMsg) -> None:
        mon = self.mon
        if msg["end"]:
            self._catch_up_due = True  # a last look at the log before the world exits
            self._record({"event": "end", "tick": msg["t"]})
            log.info("the world ended the run at tick %d", msg["t"])
        elif mon.ticks_seen == 1:
            self._record({"event": "start", "tick": msg["t"], "active": mon.active_first})

    def _progress(self) -> None:
        now = time.monotonic()
        if now - self._last_log >= 5.0:
            self._last_log = now
            mon = self.mon
            log.info("tick %s  collisions %d  robots alive %d  lost %d", "-" if mon.tick is None else mon.tick,
                     len(mon.collisions), len(mon.robots_alive), len(mon.lost))

    # -- the result ------------------------------------------------------------------
    def _world_record(self) -> dict[str, Any] | None:
        if self.world_dir is None:
            return None
        world = RunDir(self.world_dir)
        try:
            return world.read_world()
        except (OSError, ValueError) as e:  # RunDirError: not JSON
            log.warning("the world's record %s is not readable: %s", world / world.WORLD, e)
            return None

    def finish(self) -> dict[str, Any]:
        """Write summary.json (atomically) and return it."""
        world = self._world_record()
        cfg, mon = self.cfg, self.mon
        rate = mon.ticks_per_second()

        def param(section: str, key: str, world_key: str) -> Any:
            if cfg is not None:
                return getattr(getattr(cfg, section), key)
            return world.get(world_key) if world else None

        collisions, lost, joined = (mon.sorted_events(k) for k in ("collision", "lost", "joined"))
        summary: dict[str, Any] = {
            "run": self.run, "status": self.status,
            "method": param("run", "method", "method"), "robots": param("run", "robots", "robots"),
            "obstacles": param("obstacles", "count", "obstacles"), "steps": param("run", "steps", "steps"),
            "seed": param("run", "seed", "seed"), "mode": "lockstep",
            "collisions": len(collisions),
            "mean_potential": world.get("mean_potential") if world else None,
            "agents_seen": len(mon.robots_seen), "agent_ids": sorted(mon.robots_seen),
            "agents_alive_max": mon.alive_max, "agents_alive_at_end": len(mon.robots_alive),
            "agents_active_first_tick": mon.active_first, "agents_active_last_tick": mon.active_last,
            "agents_active_ever": len(mon.active_ids),
            "agents_lost": len(lost), "agents_replaced": len(joined), "lost": lost, "joined": joined,
            "ticks": mon.tick if mon.ended else (mon.tick + 1 if mon.tick is not None else 0),
            "first_tick": mon.first_tick, "ticks_seen": mon.ticks_seen, "tick_gaps": mon.tick_gaps,
            "ended": mon.ended,
            "ticks_per_second": round(rate, 2) if rate else None,
            "startup_seconds": round(mon.first_tick_time - self._t0, 3) if mon.first_tick_time else None,
            "wall_seconds": round(asyncio.get_running_loop().time() - self._t0, 3),
            "router": list(self.bus_config.connect),
            "malformed": mon.malformed, "duplicates": mon.duplicates, "inbox_overflow": self.inbox.overflow,
            "world_record": None, "events": self.rd.EVENTS, "events_db": EVENTS_DB,
            "events_restored": mon.restored, "events_from_log": mon.from_log, "log_known": mon.log_known,
            "live_after_log": mon.live_after_log,
            "log_position": self.store.log_position() if self.store is not None else 0,
            "provenance": self.rd.PROVENANCE,
        }
        if world is not None and self.world_dir is not None:  # a world record is read from world_dir
            summary["world_record"] = {
                "path": str(self.world_dir / RunDir.WORLD), "collisions": world.get("collisions"),
                "ticks": world.get("ticks"), "agents_lost": len(world.get("lost", [])),
                "agents_replaced": len(world.get("joined", [])),
                "ticks_per_second": world.get("ticks_per_second"),
                "agrees": (world.get("collisions") == summary["collisions"]
                           and world.get("ticks") == summary["ticks"]
                           and len(world.get("lost", [])) == summary["agents_lost"]
                           and len(world.get("joined", [])) == summary["agents_replaced"]),
            }
        path = self.rd.write_json(self.rd.SUMMARY, summary)
        log.info("run %s: %s, %d ticks, %d collisions, %d agents seen, %d lost -> %s", self.run, self.status,
                 summary["ticks"], summary["collisions"], summary["agents_seen"], summary["agents_lost"],
                 path)
        return summary


async def attach_async(bus: str | BusConfig, opts: AttachOptions, *, config: Config | None = None,
                       on_ready: Callable[[], None] | None = None) -> dict[str, Any]:
    """See `attach`. Cancelling it (SIGTERM in `main`) still writes the summary: "interrupted"
    (and the cancellation goes on) before the end tick, "complete" (and it returns) after it."""
    bc = bus if isinstance(bus, BusConfig) else BusConfig(mode="client", connect=(bus,))
    a = Attach(bc, opts, config=config, on_ready=on_ready)
    try:
        return await a.run_async()
    except asyncio.CancelledError:
        if a._events is None:  # stopped before the run directory was set up
            raise
        if not a.ended:
            a.status = "interrupted"
            a.finish()
            raise
        # stopped while waiting for the world to exit (e.g. compose stopping everything):
        # the run itself is over and fully recorded
        a.status = "complete"
        return a.finish()
    finally:
        a.close()


def attach(bus: str | BusConfig, opts: AttachOptions, *, config: Config | None = None,
           on_ready: Callable[[], None] | None = None) -> dict[str, Any]:
    """Attach to the fleet of run `opts.run` and record it in `<opts.out>/<opts.run>/` until the
    world ends the run; return the summary. bus: the router's endpoint (a Zenoh client,
    multicast off, BusConfig's defaults) or the whole BusConfig; config: the run's Config, for
    the summary; on_ready: called once subscribed. Blocks; runs its own loop."""
    return asyncio.run(attach_async(bus, opts, config=config, on_ready=on_ready))

"""Attach to a running fleet (e.g. a compose fleet) as a Zenoh client and record the run.

`foresight attach --run RUN --connect tcp/HOST:PORT --out DIR [--config-json F]
[--world-dir D] [--ready-file F] [--timeout S]`

It starts nothing: the router, the world and the agents are someone else's processes
(containers of compose.yaml, or the host processes of tests/integration/test_compose_topology.py).
It watches liveliness (`swarm/<run>/alive/*/*`, with history, so attaching late still sees
who is there), the world's ticks and its events (docs/protocol.md, sections 2 and 7) and
writes `<out>/<run>/`:

- `provenance.json` at the start (orchestrator.provenance, plus the router and the config),
- `events.jsonl` as things happen: every collision/lost/joined event as the world sent it,
  liveliness changes, the first and the end tick, each with the local receive time,
- `summary.json` at the end, atomically: the bus-side counts (collisions, agents seen, lost,
  replaced, ticks, observed tick rate) and, when the world's own record is readable
  (`--world-dir`, a shared volume in compose), its mean potential and a cross-check.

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
import json
import logging
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from core import wire
from core.bus import (
    Bus,
    BusConfig,
    Inbox,
    Sample,
)
from core.params import Config
from core.provenance import provenance

__all__ = ["EXIT_CODES", "Attach", "attach", "attach_async"]

log = logging.getLogger("attach")

EXIT_CODES = {"complete": 0, "timeout": 1, "world lost": 3, "interrupted": 130}


class Attach:
    """The state of one attached run; `run_async()` drives it until the run ends."""

    def __init__(self, bus_config: BusConfig, run_id: str, out_dir: Path, *, config: Config | None = None,
                 world_dir: Path | None = None, timeout: float | None = None, world_grace: float = 5.0,
                 linger: float = 30.0, on_ready: Callable[[], None] | None = None) -> None:
        self.bus_config = bus_config
        self.run = wire.check_run_id(run_id)
        self.run_dir = Path(out_dir) / self.run
        self.cfg = config
        self.world_dir = Path(world_dir) if world_dir is not None else None
        self.timeout = timeout if timeout and timeout > 0 else None
        self.world_grace = world_grace
        self.linger = linger
        self.on_ready = on_ready
        self.inbox = Inbox()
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
        self.active_first: int | None = None
        self.active_last: int | None = None
        self.active_ids: set[int] = set()
        self.first_tick_time: float | None = None
        self.last_tick_time: float | None = None
        self.ended = False
        self.end_time: float | None = None
        # events (deduplicated by what makes them unique: a robot collides at most once a
        # tick, is lost once and joins once per id, since ids are never reused)
        self.collisions: dict[tuple[int, int], dict[str, Any]] = {}
        self.lost: dict[int, dict[str, Any]] = {}
        self.joined: dict[int, dict[str, Any]] = {}
        self.duplicates = 0
        self.malformed = 0
        self._logged: set[str] = set()
        self._events = None
        self._t0 = 0.0
        self._last_log = 0.0
        self.status = "interrupted"

    # -- the loop --------------------------------------------------------------------
    async def run_async(self) -> dict[str, Any]:
        loop = asyncio.get_running_loop()
        self.run_dir.mkdir(parents=True, exist_ok=True)
        with contextlib.suppress(FileNotFoundError):
            (self.run_dir / "summary.json").unlink()  # a summary here is always this attach's
        if self.cfg is not None:
            (self.run_dir / "config.json").write_text(json.dumps(self.cfg.to_dict(), indent=1))
        (self.run_dir / "provenance.json").write_text(json.dumps(provenance(
            run=self.run, mode="lockstep", role="attach", router=list(self.bus_config.connect),
            config=self.cfg.to_dict() if self.cfg is not None else None,
            image_revision=os.environ.get("FORESIGHT_REVISION")), indent=1))
        self._t0 = loop.time()
        self._events = open(self.run_dir / "events.jsonl", "w")  # closed in the finally below
        try:
            async with Bus(self.bus_config) as bus:
                bus.subscribe(wire.tick_key(self.run), self.inbox)
                bus.subscribe(wire.event_sub(self.run), self.inbox)
                bus.watch_liveliness(wire.alive_sub(self.run, "*"), self.inbox)
                bus.declare_token(wire.alive_key(self.run, "orchestrator", 0))
                log.info("attached to run %s via %s", self.run, ", ".join(self.bus_config.connect))
                if self.on_ready is not None:
                    self.on_ready()
                self.status = await self._pump()
        finally:
            self._events.close()
        return self.finish()

    async def _pump(self) -> str:
        loop = asyncio.get_running_loop()
        hard = self._t0 + self.timeout if self.timeout is not None else None
        while True:
            now = loop.time()
            if self.ended and (not self.world_alive or now >= self.end_time + self.linger):
                return "complete"  # the world has exited (its world.json is written) or lingered
            if not self.ended and self.world_gone_at is not None and now >= self.world_gone_at + self.world_grace:
                return "world lost"
            if hard is not None and now >= hard:
                return "timeout"
            wake = [t for t in (hard,
                                self.end_time + self.linger if self.ended else None,
                                self.world_gone_at + self.world_grace
                                if self.world_gone_at is not None and not self.ended else None)
                    if t is not None]
            try:
                async with asyncio.timeout(max(0.0, min(wake) - now) if wake else None):
                    item = await self.inbox.get()
            except TimeoutError:
                continue
            self._handle(item)
            self._progress()

    # -- inbound ---------------------------------------------------------------------
    def _bad(self, what: str, err: Exception) -> None:
        self.malformed += 1
        if what not in self._logged:
            self._logged.add(what)
            log.warning("dropped a malformed %s message (counting further ones silently): %s", what, err)

    def _record(self, rec: dict[str, Any]) -> None:
        rec = {"recv_time": round(time.time(), 6), **rec}
        self._events.write(json.dumps(rec) + "\n")
        self._events.flush()

    def _handle(self, item: Sample) -> None:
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

    def _liveliness(self, role: str, ident: str, *, alive: bool) -> None:
        now = asyncio.get_running_loop().time()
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
                self.world_gone_at = now
        self._record({"event": "liveliness", "role": role, "id": ident, "alive": alive})

    def _tick(self, msg: dict[str, Any]) -> None:
        t = msg["t"]
        if self.tick is not None and t <= self.tick:
            self.duplicates += 1  # not newer than the last one: stale or replayed
            return
        now = asyncio.get_running_loop().time()
        if msg["end"]:
            self.ended = True
            self.end_time = now
            self.tick = t
            self._record({"event": "end", "tick": t})
            log.info("the world ended the run at tick %d", t)
            return
        if self.tick is not None and t != self.tick + 1:
            self.tick_gaps += t - self.tick - 1
        self.tick = t
        self.ticks_seen += 1
        if self.first_tick is None:
            self.first_tick = t
        ids = [rid for cell in msg["cells"] for rid in cell[2]]
        self.active_ids.update(ids)
        self.active_last = len(ids)
        if self.first_tick_time is None:
            self.first_tick_time = now
            self.active_first = len(ids)
            self._record({"event": "start", "tick": t, "active": len(ids)})
        self.last_tick_time = now

    def _event(self, kind: str, msg: dict[str, Any]) -> None:
        rec = {k: v for k, v in msg.items() if k not in ("v", "seq", "time")}
        if kind == "collision":
            store, ident = self.collisions, (msg["tick"], msg["robot"])
        elif kind == "lost":
            store, ident = self.lost, msg["robot"]
        else:
            store, ident = self.joined, msg["robot"]
        if ident in store:
            self.duplicates += 1
            return
        rec = {"event": kind, **{k: list(v) if isinstance(v, tuple) else v for k, v in rec.items()},
               "sent_time": msg["time"]}
        store[ident] = rec
        self._record(rec)

    def _progress(self) -> None:
        now = time.monotonic()
        if now - self._last_log >= 5.0:
            self._last_log = now
            log.info("tick %s  collisions %d  robots alive %d  lost %d",
                     "-" if self.tick is None else self.tick, len(self.collisions), len(self.robots_alive),
                     len(self.lost))

    # -- the result ------------------------------------------------------------------
    def _world_record(self) -> dict[str, Any] | None:
        if self.world_dir is None:
            return None
        path = self.world_dir / "world.json"
        try:
            return json.loads(path.read_text())
        except (OSError, ValueError) as e:
            log.warning("the world's record %s is not readable: %s", path, e)
            return None

    def finish(self) -> dict[str, Any]:
        """Write summary.json (atomically) and return it."""
        world = self._world_record()
        cfg = self.cfg
        span = (self.last_tick_time or 0.0) - (self.first_tick_time or 0.0)
        rate = (self.ticks_seen - 1) / span if self.ticks_seen > 1 and span > 0 else None

        def param(section: str, key: str, world_key: str) -> Any:
            if cfg is not None:
                return getattr(getattr(cfg, section), key)
            return world.get(world_key) if world else None

        collisions = sorted(self.collisions.values(), key=lambda e: (e["tick"], e["robot"]))
        lost = sorted(self.lost.values(), key=lambda e: (e["tick"], e["robot"]))
        joined = sorted(self.joined.values(), key=lambda e: (e["tick"], e["robot"]))
        summary: dict[str, Any] = {
            "run": self.run, "status": self.status,
            "method": param("run", "method", "method"), "robots": param("run", "robots", "robots"),
            "obstacles": param("obstacles", "count", "obstacles"), "steps": param("run", "steps", "steps"),
            "seed": param("run", "seed", "seed"), "mode": "lockstep",
            "collisions": len(collisions),
            "mean_potential": world.get("mean_potential") if world else None,
            "agents_seen": len(self.robots_seen), "agent_ids": sorted(self.robots_seen),
            "agents_alive_max": self.alive_max, "agents_alive_at_end": len(self.robots_alive),
            "agents_active_first_tick": self.active_first, "agents_active_last_tick": self.active_last,
            "agents_active_ever": len(self.active_ids),
            "agents_lost": len(lost), "agents_replaced": len(joined), "lost": lost, "joined": joined,
            "ticks": self.tick if self.ended else (self.tick + 1 if self.tick is not None else 0),
            "first_tick": self.first_tick, "ticks_seen": self.ticks_seen, "tick_gaps": self.tick_gaps,
            "ended": self.ended,
            "ticks_per_second": round(rate, 2) if rate else None,
            "startup_seconds": round(self.first_tick_time - self._t0, 3) if self.first_tick_time else None,
            "wall_seconds": round(asyncio.get_running_loop().time() - self._t0, 3),
            "router": list(self.bus_config.connect),
            "malformed": self.malformed, "duplicates": self.duplicates, "inbox_overflow": self.inbox.overflow,
            "world_record": None, "events": "events.jsonl", "provenance": "provenance.json",
        }
        if world is not None:
            summary["world_record"] = {
                "path": str(self.world_dir / "world.json"), "collisions": world.get("collisions"),
                "ticks": world.get("ticks"), "agents_lost": len(world.get("lost", [])),
                "agents_replaced": len(world.get("joined", [])),
                "ticks_per_second": world.get("ticks_per_second"),
                "agrees": (world.get("collisions") == summary["collisions"]
                           and world.get("ticks") == summary["ticks"]
                           and len(world.get("lost", [])) == summary["agents_lost"]
                           and len(world.get("joined", [])) == summary["agents_replaced"]),
            }
        tmp = self.run_dir / "summary.json.tmp"
        tmp.write_text(json.dumps(summary, indent=1))
        os.replace(tmp, self.run_dir / "summary.json")
        log.info("run %s: %s, %d ticks, %d collisions, %d agents seen, %d lost -> %s", self.run, self.status,
                 summary["ticks"], summary["collisions"], summary["agents_seen"], summary["agents_lost"],
                 self.run_dir / "summary.json")
        return summary


async def attach_async(router_endpoint: str, run_id: str, out_dir: str | Path, *,
                       config: Config | None = None, world_dir: str | Path | None = None,
                       lease_ms: int = 3000, timeout: float | None = None, world_grace: float = 5.0,
                       linger: float = 30.0, on_ready: Callable[[], None] | None = None,
                       bus_config: BusConfig | None = None) -> dict[str, Any]:
    """See `attach`. Cancelling it (SIGTERM in `main`) still writes the summary: "interrupted"
    (and the cancellation goes on) before the end tick, "complete" (and it returns) after it."""
    bc = bus_config or BusConfig(mode="client", connect=(router_endpoint,), lease_ms=lease_ms)
    a = Attach(bc, run_id, Path(out_dir), config=config, world_dir=world_dir, timeout=timeout,
               world_grace=world_grace, linger=linger, on_ready=on_ready)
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


def attach(router_endpoint: str, run_id: str, out_dir: str | Path, **kw: Any) -> dict[str, Any]:
    """Attach to the fleet of run `run_id` behind the router at `router_endpoint` (a Zenoh
    client, multicast off), record it in `<out_dir>/<run_id>/` until the world ends the run,
    and return the summary. Keywords: config (the run's Config, for the summary), world_dir
    (where the world writes world.json, to cross-check), lease_ms, timeout (s, None: none),
    world_grace, linger (s), on_ready (called once subscribed). Blocks; runs its own loop."""
    return asyncio.run(attach_async(router_endpoint, run_id, out_dir, **kw))

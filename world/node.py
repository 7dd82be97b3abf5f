"""The world process: lockstep clock, obstacles, collision judge, joins, respawns.

One asyncio task drives everything from one inbox (moves, readies, liveliness, join
queries all land there), so the state machine has no locks. The arithmetic lives in
world/sim.py; this file is the protocol (docs/protocol.md, "The tick").

Per tick the world sends one message per occupied cell (the poses of the robots and the
states of the obstacles in it) and then the tick; it wakes once the expected moves are in
(`Inbox.wait(want=...)`), not once per move.
"""

from __future__ import annotations

import asyncio
import json
import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from core import wire
from core.bus import Bus, BusConfig, Inbox, IncomingQuery, Sample
from core.params import Config

from .sim import WorldSim

__all__ = ["WorldNode", "WorldOptions"]

log = logging.getLogger("world")


@dataclass(frozen=True, kw_only=True)
class WorldOptions:
    """Deadlines in seconds. A robot whose move misses `move_deadline` stays where it was
    (and is told so); after `max_missed` misses in a row it is dropped from the run."""

    run: str
    bus: BusConfig
    cfg: Config
    out: Path | None = None
    move_deadline: float = 5.0
    pose_deadline: float = 2.0  # announced to agents; must be below move_deadline
    ready_deadline: float = 5.0
    startup_timeout: float = 120.0
    max_missed: int = 2
    cell_size: float | None = None  # default: sensing range * (1 + 1e-6), see protocol.md
    # > 0: after a loss, the next tick waits up to this long for a replacement to join (the
    # orchestrator starts one); the clock is logical, so pausing it keeps the swarm's size.
    refill_timeout: float = 0.0

    def __post_init__(self) -> None:
        wire.check_run_id(self.run)
        if not 0 < self.pose_deadline < self.move_deadline:
            raise ValueError("need 0 < pose_deadline < move_deadline")


@dataclass
class Counters:
    malformed: int = 0
    stale: int = 0
    duplicate: int = 0
    unexpected: int = 0
    move_misses: int = 0
    logged: set[str] = field(default_factory=set)


class WorldNode:
    def __init__(self, opts: WorldOptions, bus: Bus) -> None:
        self.o = opts
        self.bus = bus
        self.run_id = opts.run
        self.cfg = opts.cfg
        self.sim = WorldSim(opts.cfg)
        self.cell_size = opts.cell_size or opts.cfg.robot.sensing_range * (1.0 + 1e-6)
        self.inbox = Inbox()
        self.c = Counters()
        self.seqs = wire.SeqTracker()
        self.keys = wire.KeyCache(self.run_id)
        self.seq = 0
        self.moves: dict[int, np.ndarray] = {}
        self.readies: set[int] = set()
        self.pending_activation: list[int] = []
        self.missed: dict[int, int] = {}
        self.refill_until: float | None = None
        self.events: list[dict[str, Any]] = []
        self.frames: list[np.ndarray] = []
        self.tick_seconds: list[float] = []
        self.tick_starts: list[float] = []  # loop clock when each tick was published
        self.mode = "lockstep"
        self.summary_extra: dict[str, Any] = {}  # more fields for world.json (the realtime clock's)
        self.reply_extra: dict[str, Any] = {}  # optional join-reply fields (the realtime clock's)
        self._events_file = None

    # -- helpers ---------------------------------------------------------------------
    def _send(self, key: str, kind: str, drop: bool = False, **fields: Any) -> None:
        self.seq += 1
        self.bus.put(key, wire.encode(kind, seq=self.seq, time=time.time(), **fields), drop)

    def _bad(self, what: str, err: Exception) -> None:
        self.c.malformed += 1
        if what not in self.c.logged:  # log once per kind of garbage
            self.c.logged.add(what)
            log.warning("dropped a malformed %s message (counting further ones silently): %s", what, err)

    def _event(self, kind: str, **fields: Any) -> None:
        self._send(wire.event_key(self.run_id, kind), kind, **fields)
        rec = {"event": kind, **{k: (list(v) if isinstance(v, tuple) else v) for k, v in fields.items()}}
        self.events.append(rec)
        if self._events_file is not None:
            self._events_file.write(json.dumps(rec) + "\n")
            self._events_file.flush()

    async def _pump(self, done: Callable[[], bool], deadline: float,
                    want: Callable[[], int] = lambda: 1) -> bool:
        """Handle inbox items until done() or the loop clock passes `deadline`. want(): how
        many more items can make done() true (the loop sleeps until that many are queued,
        or an urgent one arrives: liveliness, a join)."""
        inbox = self.inbox
        while not done():
            in_time = await inbox.wait(deadline, want())
            for item in inbox.drain():  # at the deadline too: what came in counts
                self._dispatch(item)
            if not in_time:
                return done()
        return True

    # -- inbound ---------------------------------------------------------------------
    def _dispatch(self, item: Any) -> None:
        if isinstance(item, IncomingQuery):
            try:
                self._answer_join(item)
            finally:
                item.close()
            return
        assert isinstance(item, Sample)
        try:
            key = self.keys.parse(item.key)
        except wire.WireError as e:
            self._bad("key", e)
            return
        try:
            if key.kind == "alive":
                self._liveliness(key, item.kind == "put")
            elif key.kind == "move":
                self._move(key.args[0], wire.decode("move", item.payload))
            elif key.kind == "ready":
                msg = wire.decode("ready", item.payload)
                if msg["id"] == key.args[0] and msg["t"] == self.sim.t:
                    self.readies.add(msg["id"])
                else:
                    self.c.stale += 1
            else:
                self.c.unexpected += 1
        except wire.WireError as e:
            self._bad(key.kind, e)

    def _move(self, rid: int, msg: dict[str, Any]) -> None:
        if msg["id"] != rid:
            raise wire.WireError(f"move on key of robot {rid} claims id {msg['id']}")
        if not self.seqs.accept(("robot", rid), msg["seq"]):
            self.c.duplicate += 1
        elif msg["t"] != self.sim.t or rid not in self.sim.pos:
            self.c.stale += 1
        elif rid in self.moves:
            self.c.duplicate += 1
        else:
            self.moves[rid] = np.array(msg["pos"], dtype=float)

    def _liveliness(self, key: wire.Key, alive: bool) -> None:
        role, ident = key.args
        if role != "robot" or not ident.isdigit():
            return
        rid = int(ident)
        if alive:
            if rid in self.sim.reserved:
                if self.sim.started:
                    self.pending_activation.append(rid)  # takes part from the next tick
                else:
                    self.sim.activate(rid)
        elif rid in self.sim.pos or rid in self.sim.reserved:
            self._lose(rid, "liveliness")

    def _lose(self, rid: int, reason: str) -> None:
        self.sim.remove(rid)
        self.moves.pop(rid, None)
        self.missed.pop(rid, None)
        self.seqs.forget([("robot", rid)])
        if self.o.refill_timeout > 0 and self.sim.started and self.refill_until is None:
            self.refill_until = asyncio.get_running_loop().time() + self.o.refill_timeout
        log.info("robot %d lost at tick %d (%s)", rid, self.sim.t, reason)
        self._event("lost", tick=self.sim.t, robot=rid, reason=reason)

    def _answer_join(self, q: IncomingQuery) -> None:
        def reply(ok: bool, error: str = "", rid: int = 0, pos=(0.0, 0.0)) -> None:
            self.seq += 1
            q.reply(wire.join_key(self.run_id), wire.encode(
                "join_reply", seq=self.seq, time=time.time(), ok=ok, error=error, id=rid,
                pos=[float(pos[0]), float(pos[1])], t=self.sim.t + int(self.sim.started),
                m=self.sim.m, cell_size=self.cell_size, config=self.cfg.to_dict(),
                pose_deadline=self.o.pose_deadline, steps=self.cfg.run.steps, **self.reply_extra))
        try:
            req = wire.decode("join_request", q.payload)
        except wire.WireError as e:
            self._bad("join_request", e)
            reply(False, f"malformed join request: {e}")
            return
        try:
            rid, pos = self.sim.join(req["want"])
        except ValueError as e:
            reply(False, str(e))
            return
        log.info("robot %d joins (pid %d on %s) at %s", rid, req["pid"], req["host"], pos)
        reply(True, rid=rid, pos=pos)

    # -- the run ---------------------------------------------------------------------
    async def run(self) -> dict[str, Any]:
        o, bus, run = self.o, self.bus, self.run_id
        loop = asyncio.get_running_loop()
        if o.out is not None:
            o.out.mkdir(parents=True, exist_ok=True)
            self._events_file = open(o.out / "events.jsonl", "w")  # closed in the finally below
        try:
            bus.subscribe(wire.move_sub(run), self.inbox, urgent=False)
            bus.subscribe(wire.ready_sub(run), self.inbox, urgent=False)
            bus.watch_liveliness(wire.alive_sub(run, "robot"), self.inbox)
            bus.queryable(wire.join_key(run), self.inbox)
            bus.declare_token(wire.alive_key(run, "world", 0))
            t0 = loop.time()
            n = self.sim.n
            ok = await self._pump(lambda: len(self.sim.pos) >= n, t0 + o.startup_timeout)
            if not ok:
                log.warning("startup: %d of %d robots after %.0f s; starting without the rest",
                            len(self.sim.pos), n, o.startup_timeout)
                for rid in range(n):
                    if rid not in self.sim.pos:
                        self.sim.remove(rid)
                        self._event("lost", tick=0, robot=rid, reason="never joined")
            startup = loop.time() - t0
            self.sim.start()
            self.frames.append(self.sim.positions(n))
            t_run = loop.time()
            respawns: list[list[float]] = []
            for _ in range(self.cfg.run.steps):
                # Yield once per tick: with no robot left a tick awaits nothing, and a loop
                # that never yields never runs a cancellation (the stop signals) either.
                await asyncio.sleep(0)
                ts = loop.time()
                respawns = await self._tick(respawns)
                self.tick_seconds.append(loop.time() - ts)
            run_seconds = loop.time() - t_run
            self._send(wire.tick_key(run), "tick", t=self.sim.t, end=True, cells=[], respawns=[])
            return self._summary(startup, run_seconds)
        finally:
            if self._events_file is not None:
                self._events_file.close()

    async def _tick(self, respawns: list) -> list:
        """One tick; returns the respawns decided at its end ([id, x, y], ascending id)."""
        o, sim, run = self.o, self.sim, self.run_id
        loop = asyncio.get_running_loop()
        t = sim.t
        if self.refill_until is not None:  # wait (bounded) for replacements of lost robots
            await self._pump(lambda: len(sim.pos) + len(self.pending_activation) >= sim.n, self.refill_until)
            self.refill_until = None
        for rid in self.pending_activation:
            if sim.activate(rid):
                self._event("joined", tick=t, robot=rid, pos=[float(v) for v in sim.pos[rid]])
        self.pending_activation.clear()
        # 1. the state at t, cell by cell, then the tick (it tells robots which cells to expect)
        cells = self._publish_cells(t)
        self.moves = {}
        self.tick_starts.append(loop.time())
        self._send(wire.tick_key(run), "tick", t=t, end=False, respawns=respawns, cells=cells)
        # 2. every robot's move for t, or the deadline (a dead robot is removed at once)
        await self._pump(lambda: sim.pos.keys() <= self.moves.keys(), loop.time() + o.move_deadline,
                         lambda: len(sim.pos.keys() - self.moves.keys()))
        for rid in sorted(sim.pos.keys() - self.moves.keys()):
            self.c.move_misses += 1
            self.missed[rid] = self.missed.get(rid, 0) + 1
            if self.missed[rid] >= o.max_missed:
                self._lose(rid, "deadline")
            else:  # it stays where it was: the next cell states say so
                log.warning("robot %d missed the move deadline at tick %d", rid, t)
        for rid in self.moves:
            self.missed[rid] = 0
        # 3. judge, step the obstacles, respawn the hit robots
        hits = sim.advance(self.moves)
        for h in hits:
            self._event("collision", tick=h.tick, robot=h.robot, obstacle=h.obstacle, pos=list(h.respawn))
        respawns = [[h.robot, *h.respawn] for h in hits if h.robot in sim.pos]
        if respawns:
            # the new life must have re-subscribed to its new cells before tick t + 1
            self.readies = set()
            for rid, x, y in respawns:
                self._send(wire.respawn_key(run, rid), "respawn", t=sim.t, id=rid, pos=[x, y])
            want = {r[0] for r in respawns}
            await self._pump(lambda: want & sim.pos.keys() <= self.readies, loop.time() + o.ready_deadline,
                             lambda: len((want & sim.pos.keys()) - self.readies))
        self.frames.append(sim.positions(max(sim.n, sim.next_id)))
        return respawns

    def _publish_cells(self, t: int, robots: bool = True, drop: bool = False,
                       times: dict[int, float] | None = None) -> list[list]:
        """Put one `cell` message per occupied cell (ascending (cx, cy)); returns the tick's
        `cells` list [[cx, cy, robot ids, obstacle ids], ...]. robots=False (the realtime
        clock without relay, where robots read each other's own pose messages): the messages
        carry the obstacles only, and only cells with obstacles get one; the returned list
        still has the robots. times: robot id -> pose sample time, sent as `robot_time`."""
        sim, size = self.sim, self.cell_size
        by_cell: dict[tuple[int, int], tuple[list, list, list, list]] = {}
        ids = sorted(sim.pos)
        if ids:
            pos = np.array([sim.pos[i] for i in ids], dtype=float)
            cxy = np.floor(pos / size).astype(np.int64).tolist()  # == wire.cell_of, vectorized
            for rid, (x, y), (cx, cy) in zip(ids, pos.tolist(), cxy, strict=True):
                c = by_cell.get((cx, cy)) or by_cell.setdefault((cx, cy), ([], [], [], []))
                c[0].append(rid)
                c[1].extend((x, y))
        if sim.m:
            obs = np.asarray(sim.obstacle_pos, dtype=float)
            cxy = np.floor(obs / size).astype(np.int64).tolist()
            for j, ((x, y), (cx, cy)) in enumerate(zip(obs.tolist(), cxy, strict=True)):
                c = by_cell.get((cx, cy)) or by_cell.setdefault((cx, cy), ([], [], [], []))
                c[2].append(j)
                c[3].extend((x, y))
        out = []
        for (cx, cy), (rob, rxy, obs_, oxy) in sorted(by_cell.items()):
            if robots:
                extra = {} if times is None else {"robot_time": [times[i] for i in rob]}
                self._send(wire.cell_key(self.run_id, (cx, cy)), "cell", drop=drop, t=t, cx=cx, cy=cy,
                           robots=rob, robot_xy=rxy, obstacles=obs_, obstacle_xy=oxy, **extra)
            elif obs_:
                self._send(wire.cell_key(self.run_id, (cx, cy)), "cell", drop=drop, t=t, cx=cx, cy=cy,
                           robots=[], robot_xy=[], obstacles=obs_, obstacle_xy=oxy)
            out.append([cx, cy, rob, obs_])
        return out

    def _summary(self, startup: float, run_seconds: float) -> dict[str, Any]:
        sim = self.sim
        width = max(len(f) for f in self.frames)
        traj = np.full((len(self.frames), width, 2), np.nan)
        for k, f in enumerate(self.frames):
            traj[k, :len(f)] = f
        collisions = [e for e in self.events if e["event"] == "collision"]
        summary = {
            "run": self.run_id, "method": self.cfg.run.method, "robots": sim.n, "obstacles": sim.m,
            "steps": self.cfg.run.steps, "seed": self.cfg.run.seed, "mode": self.mode,
            "ticks": sim.t, "collisions": len(collisions),
            "mean_potential": float(np.mean([v for _, v in sim.potential])) if sim.potential else None,
            "lost": [e for e in self.events if e["event"] == "lost"],
            "joined": [e for e in self.events if e["event"] == "joined"],
            "startup_seconds": round(startup, 3), "run_seconds": round(run_seconds, 3),
            "ticks_per_second": round(sim.t / run_seconds, 2) if run_seconds > 0 else None,
            "max_tick_seconds": round(max(self.tick_seconds), 4) if self.tick_seconds else None,
            "tick_p50_ms": _pct_ms(self.tick_seconds, 0.50), "tick_p99_ms": _pct_ms(self.tick_seconds, 0.99),
            "max_tick_gap_seconds": (round(float(np.max(np.diff(self.tick_starts))), 4)
                                     if len(self.tick_starts) > 1 else None),
            "cell_size": self.cell_size,
            "move_deadline": self.o.move_deadline, "pose_deadline": self.o.pose_deadline,
            "malformed": self.c.malformed, "stale": self.c.stale, "duplicate": self.c.duplicate,
            "unexpected": self.c.unexpected, "move_misses": self.c.move_misses,
            "inbox_overflow": self.inbox.overflow, "pid": os.getpid(), **self.summary_extra,
        }
        if self.o.out is not None:
            np.savez(self.o.out / "trajectory.npz", robots=traj,
                     potential=np.array(sim.potential, dtype=float).reshape(-1, 2),
                     tick_starts=np.array(self.tick_starts) - (self.tick_starts[0] if self.tick_starts else 0.0),
                     tick_seconds=np.array(self.tick_seconds))
            (self.o.out / "world.json").write_text(json.dumps(summary, indent=1))
        return summary


def _pct_ms(xs: list[float], q: float) -> float | None:
    if not xs:
        return None
    ys = sorted(xs)
    return round(1e3 * ys[min(len(ys) - 1, int(q * len(ys)))], 3)

"""The world on the realtime clock: obstacles on the world's own period, robots on theirs.

Every node keeps its own wall-clock period (default 10 Hz); nobody waits for anybody. Robots
publish their own `pose` under their cell, stamped with their own clock. Per world period k
the world steps the obstacles once (the lockstep model, one step per period), judges every
robot that reported a new pose since the last period, publishes the state of every occupied
cell (obstacles, and with `relay` the robots' newest poses with their sample times) and then
`tick` k (for monitors; robots only look at its `end`). Joins, liveliness and events are
those of the lockstep world.

Relay (the default) makes a pose one delivery (to the world) plus one cell state per
subscriber per period, instead of one delivery to every robot whose cells cover it; at
N = 80 that fan-out (~40 robots per pose) overloaded this 2-core machine at 10 Hz.

The judge is the lockstep one on what the world knows: a robot's last two reported
positions against the obstacles' last two states, as if both had moved linearly over the
period. A hit orders a respawn (a new life); poses of the old life still in flight are
ignored. A robot that stays silent for `silent_timeout` is dropped (`lost`, reason
`silent`); a killed one at once, through liveliness.
"""

from __future__ import annotations

import asyncio
import logging
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from core import wire
from core.bus import Bus

from .node import WorldNode, WorldOptions

__all__ = ["RealtimeOptions", "RealtimeWorld"]

log = logging.getLogger("world")


@dataclass(frozen=True, kw_only=True)
class RealtimeOptions:
    rate: float = 10.0  # world periods per second (and the robots' control rate)
    expire: float = 0.5  # s: robots forget a neighbour not heard from for this long
    silent_timeout: float = 2.0  # s: the world drops a robot not heard from for this long
    # True: the world relays every robot's newest pose in its cell states, once per period,
    # so a pose goes to one subscriber (the world) instead of to every robot whose cells
    # cover it (~40 at N = 80): fewer deliveries, one world period more data age.
    # False: robots subscribe to each other's pose cells directly.
    relay: bool = True

    def __post_init__(self) -> None:
        if not 0.1 <= self.rate <= 1000:
            raise ValueError(f"rate must be in [0.1, 1000] Hz, got {self.rate}")
        if self.expire <= 0 or self.silent_timeout <= 0:
            raise ValueError("expire and silent_timeout must be > 0")


class RealtimeWorld(WorldNode):
    def __init__(self, opts: WorldOptions, rt: RealtimeOptions, bus: Bus) -> None:
        super().__init__(opts, bus)
        self.rt = rt
        self.mode = "realtime"
        self.reply_extra = {"clock": "realtime", "rate": rt.rate, "expire": rt.expire, "relay": rt.relay}
        self.pose_time: dict[int, float] = {}  # robot -> sample time (its clock) of the pose we hold
        self.heard: dict[int, tuple[float, int]] = {}  # robot -> (loop time heard, life)
        self.life: dict[int, int] = {}  # robot -> the life the world expects
        self.judged: dict[int, np.ndarray] = {}  # robot -> position at the last judge
        self.lateness: list[float] = []  # s each world period started after its due time

    def _dispatch(self, item: Any) -> None:
        if getattr(item, "key", "").startswith(f"swarm/{self.run_id}/pose/"):
            try:
                key = self.keys.parse(item.key)
                self._pose(key.args, wire.decode("pose", item.payload))
            except wire.WireError as e:
                self._bad("pose", e)
            return
        super()._dispatch(item)

    def _pose(self, args: tuple[int, int, int], msg: dict[str, Any]) -> None:
        cx, cy, rid = args
        if msg["id"] != rid or wire.cell_of(msg["pos"], self.cell_size) != (cx, cy):
            raise wire.WireError(f"pose of robot {msg['id']} at {msg['pos']} on the key of {args}")
        if rid not in self.sim.pos:
            self.c.unexpected += 1  # not (or no longer) part of the run
            return
        if not self.seqs.accept(("robot", rid), msg["seq"]):
            self.c.duplicate += 1
            return
        if msg["life"] < self.life.get(rid, 1):
            self.c.stale += 1  # the old life, before our respawn order arrived
            return
        self.life[rid] = msg["life"]
        self.heard[rid] = (asyncio.get_running_loop().time(), msg["life"])
        self.moves[rid] = np.array(msg["pos"], dtype=float)  # the newest pose since the last judge
        self.pose_time[rid] = msg["time"]

    async def run(self) -> dict[str, Any]:
        o, bus, run, sim = self.o, self.bus, self.run_id, self.sim
        loop = asyncio.get_running_loop()
        if o.out is not None:
            o.out.mkdir(parents=True, exist_ok=True)
            self._events_file = open(o.out / "events.jsonl", "w")  # closed in the finally below
        try:
            bus.subscribe(wire.pose_all(run), self.inbox, urgent=False)
            bus.subscribe(wire.ready_sub(run), self.inbox, urgent=False)
            bus.watch_liveliness(wire.alive_sub(run, "robot"), self.inbox)
            bus.queryable(wire.join_key(run), self.inbox)
            bus.declare_token(wire.alive_key(run, "world", 0))
            t0 = loop.time()
            n = sim.n
            if not await self._pump(lambda: len(sim.pos) >= n, t0 + o.startup_timeout):
                for rid in range(n):
                    if rid not in sim.pos:
                        sim.remove(rid)
                        self._event("lost", tick=0, robot=rid, reason="never joined")
            startup = loop.time() - t0
            sim.start()
            self.frames.append(sim.positions(n))
            period = 1.0 / self.rt.rate
            t_run = due = loop.time()
            for k in range(self.cfg.run.steps):
                self.lateness.append(max(0.0, loop.time() - due))
                self.tick_starts.append(loop.time())
                self._period(k)
                due += period
                if loop.time() > due + period:  # fell behind by a whole period: do not burst
                    due = loop.time()
                self.moves = {}
                # poses pile up (they only count at the next period: no wake-up for each);
                # liveliness and joins wake the world at once
                await self._pump(lambda: False, due, lambda: 1 << 30)
                self.tick_seconds.append(loop.time() - self.tick_starts[-1])
            run_seconds = loop.time() - t_run
            self._send(wire.tick_key(run), "tick", t=sim.t, end=True, cells=[], respawns=[])
            self.summary_extra = {"rate": self.rt.rate, "expire": self.rt.expire,
                                  "world_lateness_ms_p99": _p(self.lateness, 0.99)}
            return self._summary(startup, run_seconds)
        finally:
            if self._events_file is not None:
                self._events_file.close()

    def _period(self, k: int) -> None:
        sim, now = self.sim, asyncio.get_running_loop().time()
        for rid in self.pending_activation:
            if sim.activate(rid):
                self.life[rid] = 1
                self.heard[rid] = (now, 1)
                self.pose_time[rid] = time.time()
                self._event("joined", tick=sim.t, robot=rid, pos=[float(v) for v in sim.pos[rid]])
        self.pending_activation.clear()
        for rid, (heard, _) in list(self.heard.items()):
            if rid in sim.pos and now - heard > self.rt.silent_timeout:
                self._lose(rid, "silent")
                self.heard.pop(rid, None)
        before, after = sim.step_obstacles()
        hits = []
        for rid in sorted(self.moves):
            if rid not in sim.pos:
                continue
            a = self.judged.get(rid, sim.pos[rid])
            b = self.moves[rid]
            sim.pos[rid] = b
            hit = sim.judge(rid, a, b, before, after)
            if hit is not None:
                hits.append(hit)
                self.life[rid] = self.life.get(rid, 1) + 1
            self.judged[rid] = sim.pos[rid].copy()
        for h in hits:
            self.pose_time[h.robot] = time.time()  # the new life starts here, now
            self._event("collision", tick=h.tick, robot=h.robot, obstacle=h.obstacle, pos=list(h.respawn))
            self._send(wire.respawn_key(self.run_id, h.robot), "respawn", t=h.tick, id=h.robot, pos=list(h.respawn))
        # periodic samples (the next period brings newer ones): dropped under congestion
        # rather than stalling the router (core.bus.Bus.put)
        if self.rt.relay:
            wall = time.time()
            times = {rid: self.pose_time.get(rid, wall) for rid in sim.pos}
            cells = self._publish_cells(sim.t, robots=True, drop=True, times=times)
        else:
            cells = self._publish_cells(sim.t, robots=False, drop=True)
        self._send(wire.tick_key(self.run_id), "tick", drop=True, t=k, end=False, respawns=[], cells=cells)
        self.frames.append(sim.positions(max(sim.n, sim.next_id)))


def _p(xs: list[float], q: float) -> float | None:
    if not xs:
        return None
    ys = sorted(xs)
    return round(1e3 * ys[min(len(ys) - 1, int(q * len(ys)))], 3)

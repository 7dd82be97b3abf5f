"""The world on the lockstep clock: its tick drives everyone (docs/protocol.md, "The tick").

Per tick the world sends the view of every cell holding a robot (the states of the occupied
cells around it: `WorldSession.publish_cells`) and then the tick; it wakes once the expected
moves are in (`Inbox.wait(want=...)`), not once per move. A robot whose move misses the move
deadline stays where it was (and the next cell states say so); after `max_missed` misses in
a row it is dropped. Then the world judges, steps the obstacles and orders the respawns, and
waits (up to the ready deadline) until every respawned robot has refocused.
"""

from __future__ import annotations

import asyncio
import logging
from typing import Any

import numpy as np

from foresight import wire

from .session import WorldSession

__all__ = ["LockstepWorld"]

log = logging.getLogger("world")


class LockstepWorld:
    """The lockstep world's loop: registers as the session's sink and runs the ticks."""

    def __init__(self, session: WorldSession) -> None:
        self.s = session
        self.moves: dict[int, np.ndarray] = {}  # robot -> its move for the current tick
        self.missed: dict[int, int] = {}  # robot -> move deadlines missed in a row
        session.sink = self

    # -- what the session hands us ---------------------------------------------------
    def move(self, rid: int, msg: wire.MoveMsg) -> None:
        """Robot rid's move for the current tick: the first one counts (an invalid one holds the
        robot where it is); stale and repeated moves are only counted."""
        # Keyed by tick, not by seq: the first move of robot rid for tick t counts, any
        # other is a duplicate; a seq (anyone can forge a huge one) locks nobody out.
        s = self.s
        if msg["t"] != s.sim.t or rid not in s.sim.pos:
            s.c.stale += 1
        elif rid in self.moves:
            s.c.duplicate += 1
        elif s.roster.judge(rid, s.sim.pos[rid], msg["pos"]):
            self.moves[rid] = np.array(msg["pos"], dtype=float)
        elif rid in s.sim.pos:  # held at its last pose for this tick (not a missed move)
            self.moves[rid] = s.sim.pos[rid].copy()

    def pose(self, args: tuple[int, int, int], msg: wire.PoseMsg) -> None:
        """Counted as unexpected: poses belong to the realtime clock."""
        self.s.c.unexpected += 1  # the realtime clock's message

    def forget(self, rid: int) -> None:
        """Drop robot rid's pending move and its missed-deadline count."""
        self.moves.pop(rid, None)
        self.missed.pop(rid, None)

    # -- the run ---------------------------------------------------------------------
    async def run(self) -> None:
        """Run cfg.run.steps ticks, timing each into the record."""
        s = self.s
        respawns: list[list[Any]] = []
        for _ in range(s.cfg.run.steps):
            # Yield once per tick: with no robot left a tick awaits nothing, and a loop
            # that never yields never runs a cancellation (the stop signals) either.
            await asyncio.sleep(0)
            ts = s.clock.now()
            respawns = await self.tick(respawns)
            s.record.tick_seconds.append(s.clock.now() - ts)

    def summary_extra(self) -> dict[str, Any]:
        """Nothing: lockstep adds no figures to world.json."""
        return {}

    async def tick(self, respawns: list[list[Any]]) -> list[list[Any]]:
        """One tick; returns the respawns decided at its end ([id, x, y], ascending id)."""
        s, o, sim, clock = self.s, self.s.o, self.s.sim, self.s.clock
        roster = s.roster
        t = sim.t
        if roster.lost_at is not None and o.refill_timeout > 0:  # wait (bounded) for replacements of lost robots
            await s.pump(lambda: len(sim.pos) + len(roster.pending_activation) >= sim.n, roster.lost_at + o.refill_timeout)
        roster.lost_at = None
        roster.activate_pending()
        # 1. the state at t, cell by cell, then the tick (it tells robots which cells to expect)
        cells = s.publish_cells(t)
        self.moves = {}
        s.record.tick_starts.append(clock.now())
        s.send_tick(t, cells, respawns)
        # 2. every robot's move for t, or the deadline (a dead robot is removed at once)
        await s.pump(lambda: sim.pos.keys() <= self.moves.keys(), clock.now() + o.move_deadline,
                     lambda: len(sim.pos.keys() - self.moves.keys()))
        for rid in sorted(sim.pos.keys() - self.moves.keys()):
            s.c.move_misses += 1
            self.missed[rid] = self.missed.get(rid, 0) + 1
            if self.missed[rid] >= o.max_missed:
                roster.lose(rid, "deadline")
            else:  # it stays where it was: the next cell states say so
                log.warning("robot %d missed the move deadline at tick %d", rid, t)
        for rid in self.moves:
            self.missed[rid] = 0
        # 3. judge, step the obstacles, respawn the hit robots
        hits = sim.advance(self.moves)
        for h in hits:
            s.event("collision", tick=h.tick, robot=h.robot, obstacle=h.obstacle, pos=list(h.respawn))
        respawns = [[h.robot, *h.respawn] for h in hits if h.robot in sim.pos]
        if respawns:
            # the new life must have re-subscribed to its new cells before tick t + 1
            roster.readies = set()
            for rid, x, y in respawns:
                s.order_respawn(sim.t, rid, (x, y))
            want = {r[0] for r in respawns}
            await s.pump(lambda: want & sim.pos.keys() <= roster.readies, clock.now() + o.ready_deadline,
                         lambda: len((want & sim.pos.keys()) - roster.readies))
        s.record.frames.append(sim.positions(max(sim.n, sim.next_id)))
        return respawns

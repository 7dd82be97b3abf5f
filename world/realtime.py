"""The world on the realtime clock: obstacles on the world's own period, robots on theirs.

Every node keeps its own wall-clock period (default 10 Hz); nobody waits for anybody. Robots
publish their own `pose` under their cell, stamped with their own clock. Per world period k
the world steps the obstacles once (the lockstep model, one step per period), judges every
robot that reported a new pose since the last period, publishes the state of every occupied
cell (obstacles, and with `relay` the robots' newest poses with their sample times) and then
`tick` k (for monitors; robots only look at its `end`). Joins, liveliness and events are
those of the lockstep world (world/session.py).

Relay (the default) makes a pose one delivery (to the world) plus one cell state per
subscriber per period, instead of one delivery to every robot whose cells cover it; at
N = 80 that fan-out (~40 robots per pose) overloaded this 2-core machine at 10 Hz.

The judge is the lockstep one on what the world knows: a robot's last two reported
positions against the obstacles' last two states, as if both had moved linearly over the
period. A hit orders a respawn (a new life); poses of the old life still in flight are
ignored. A robot is lost only when it is gone: its liveliness token has been gone for
`alive_grace` (reason `liveliness`, world/roster.py: a token back within it costs nothing),
or the world has taken no pose of any life from it for `silent_timeout` (reason `silent`).
Both are measured on `awake`, the session's clock less the world's own stalls (each world
period counts at most 1 / rate s), so a world that was starved or blocked for seconds does
not blame its robots for what it could not read meanwhile. A late pose is never a loss:
overload degrades (older data, a lower rate, reported in world.json and the launcher's
summary), it drops nobody alive.

Every time here is the session's clock (`WorldSession.clock`, foresight/bus/clock.py): the loop's
monotonic clock by default, a test's own clock when it drives the world period by period.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from foresight import wire
from foresight.core.stats import pct_ms

from .session import WorldSession

__all__ = ["RealtimeWorld"]

log = logging.getLogger("world")

MAX_SEQ_JUMP = 1000  # how far ahead of a robot's last pose seq its next one may be
WARN_EVERY = 10.0  # s of the world's clock between two overload warnings in its log


class RealtimeWorld:
    """The realtime world's loop: registers as the session's sink and runs one world period
    per 1 / rate seconds."""

    def __init__(self, session: WorldSession) -> None:
        self.s = session
        self.moves: dict[int, np.ndarray] = {}  # robot -> its newest pose since the last judge
        self.pose_time: dict[int, float] = {}  # robot -> sample time (its clock) of the pose we hold
        self.heard: dict[int, tuple[float, int]] = {}  # robot -> (`awake` time heard, life)
        self.life: dict[int, int] = {}  # robot -> the life the world expects
        self.judged: dict[int, np.ndarray] = {}  # robot -> position at the last judge
        self.lateness: list[float] = []  # s each world period started after its due time
        self.stalled = 0.0  # s the world's periods ran over their length, in all (see `awake`)
        self.started: float | None = None  # clock time the current world period started
        self.poses_taken: dict[int, int] = {}  # robot -> poses taken (its rate, as the world hears it)
        self.since: dict[int, float] = {}  # robot -> clock time it takes part from
        self.warned: float | None = None  # clock time of the last overload warning
        session.sink = self
        if session.o.alive_grace > 0:  # a vanished token waits its grace on our on-time clock
            session.roster.grace_clock = self.awake

    def awake(self) -> float:
        """The clock a robot's silence is measured on: the session's, less the world's own
        stalls. Every world period counts at most 1 / rate s: one that started late because
        the world was starved of CPU or blocked does not make its robots silent for the poses
        the world could not read meanwhile (nor while the current period runs over)."""
        now = self.s.clock.now()
        if self.started is not None:
            now = min(now, self.started + 1.0 / self.s.o.rate)
        return now - self.stalled

    # -- what the session hands us ---------------------------------------------------
    def move(self, rid: int, msg: wire.MoveMsg) -> None:
        """Counted as unexpected: moves belong to the lockstep clock."""
        self.s.c.unexpected += 1  # the lockstep clock's message

    def pose(self, args: tuple[int, int, int], msg: wire.PoseMsg) -> None:
        """Robot rid's pose: kept for the next judge if it is new (seq), of the current life
        and a move an honest robot can make since the last pose taken. A pose of an older
        life still says the robot is there (it has not had our respawn order yet)."""
        s, rid = self.s, args[2]
        if rid not in s.sim.pos:
            s.c.unexpected += 1  # not (or no longer) part of the run
            return
        # seq orders a robot's poses, but may jump at most MAX_SEQ_JUMP ahead: a forged huge
        # seq is an invalid move, not a new high-water mark that makes the real poses replays
        last_seq = s.seqs.last.get(("robot", rid))
        gap = msg["seq"] - (last_seq or 0)  # the first: seq counts what the robot sent, a bound on its steps
        if gap <= 0:
            s.c.duplicate += 1
            s.seqs.dropped += 1
            return
        if msg["life"] < self.life.get(rid, 1):
            s.c.stale += 1  # the old life, before our respawn order arrived
            self.heard[rid] = (self.awake(), msg["life"])
            return
        # realtime poses may be dropped on the way: a pose may be up to `gap` steps (its
        # seq's distance from the last one we took) from the last pose we hold
        last = self.moves.get(rid, s.sim.pos[rid]) if msg["life"] == self.life.get(rid, 1) else s.sim.pos[rid]
        if gap > MAX_SEQ_JUMP:
            s.roster.invalid(rid, f"seq jumped by {gap}")
            return
        if not s.roster.judge(rid, last, msg["pos"], steps=gap):
            return  # held at the last pose we took
        s.seqs.last[("robot", rid)] = msg["seq"]
        self.life[rid] = msg["life"]
        self.heard[rid] = (self.awake(), msg["life"])
        self.poses_taken[rid] = self.poses_taken.get(rid, 0) + 1
        self.moves[rid] = np.array(msg["pos"], dtype=float)
        self.pose_time[rid] = msg["time"]

    def forget(self, rid: int) -> None:
        """Drop robot rid's pending pose (and its silence: it is out of the run)."""
        self.moves.pop(rid, None)
        self.heard.pop(rid, None)

    # -- the run ---------------------------------------------------------------------
    async def run(self) -> None:
        """Run cfg.run.steps world periods on absolute deadlines, handling the inbox between them."""
        s, clock = self.s, self.s.clock
        period = 1.0 / s.o.rate
        due = clock.now()
        for k in range(s.cfg.run.steps):
            start = clock.now()
            if self.started is not None:  # what the last period ran over its length: no silence
                self.stalled += max(0.0, start - self.started - period)
            self.started = start
            self.lateness.append(max(0.0, start - due))  # before the skip below: a stall shows
            if start > due + period:  # fell behind by a whole period: do not burst
                self._warn(k, start)
                due = start
            s.record.tick_starts.append(start)
            self.period(k)
            due += period
            self.moves = {}
            # poses pile up (they only count at the next period: no wake-up for each);
            # liveliness and joins wake the world at once
            await s.pump(lambda: False, due, lambda: 1 << 30)
            s.record.tick_seconds.append(clock.now() - start)

    def _warn(self, k: int, now: float) -> None:
        """Say in the log, at most every WARN_EVERY s, that the world cannot keep its rate."""
        if self.warned is not None and now - self.warned < WARN_EVERY:
            return
        self.warned = now
        log.warning("overloaded: world period %d started %.0f ms late, %.1f s behind in all so far (not "
                    "counted as any robot's silence); the run goes on at the rate it can keep",
                    k, 1e3 * self.lateness[-1], self.stalled)

    def summary_extra(self) -> dict[str, Any]:
        """world.json's realtime figures: rate, expire, the silence timeout, the lateness of
        the world's periods (ms: p50 / p99 / max, and p99 alone as before), its stalls (s),
        the robots' tokens back within alive_grace (and shown again without having gone: the
        world's own link came back) and the poses taken per second per robot still in the
        run (p50 / min)."""
        o, now = self.s.o, self.s.clock.now()
        rates = sorted(self.poses_taken.get(rid, 0) / (now - t0) for rid, t0 in self.since.items()
                       if rid in self.s.sim.pos and now > t0)
        return {"rate": o.rate, "expire": o.expire, "silent_timeout": o.silent_timeout,
                "world_lateness_ms": {"p50": pct_ms(self.lateness, 0.5), "p99": pct_ms(self.lateness, 0.99),
                                      "max": pct_ms(self.lateness, 1.0)},
                "world_lateness_ms_p99": pct_ms(self.lateness, 0.99),
                "world_stalled_seconds": round(self.stalled, 3), "tokens_returned": self.s.c.tokens_returned,
                "tokens_again": self.s.c.tokens_again,
                "poses_taken_hz": {"p50": round(rates[len(rates) // 2], 3) if rates else None,
                                   "min": round(rates[0], 3) if rates else None}}

    def period(self, k: int) -> None:
        """World period k: activations, silences, one obstacle step, the judge, the cell states."""
        s, sim = self.s, self.s.sim
        now, awake = s.clock.now(), self.awake()
        if k == 0:  # the robots present at the start: silent from here if they never speak
            for rid in sim.pos:
                self.heard.setdefault(rid, (awake, 1))
                self.since.setdefault(rid, now)
        for rid in s.roster.activate_pending():
            self.life[rid] = 1
            self.heard[rid] = (awake, 1)
            self.pose_time[rid] = now
            self.since[rid] = now
        s.roster.vanished(awake)
        for rid, (heard, _) in list(self.heard.items()):
            if rid in sim.pos and awake - heard > s.o.silent_timeout:
                s.roster.lose(rid, "silent")
                self.heard.pop(rid, None)
        before, after = sim.step_obstacles()
        rids = [rid for rid in sorted(self.moves) if rid in sim.pos]
        a = np.array([self.judged.get(rid, sim.pos[rid]) for rid in rids], dtype=float).reshape(-1, 2)
        b = np.array([self.moves[rid] for rid in rids], dtype=float).reshape(-1, 2)
        for rid, p in zip(rids, b, strict=True):
            sim.pos[rid] = p
        hits = sim.judge(rids, a, b, before, after)  # all at once: one cell-list pass
        for h in hits:
            self.life[h.robot] = self.life.get(h.robot, 1) + 1
        for rid in rids:
            self.judged[rid] = sim.pos[rid].copy()
        for h in hits:
            self.pose_time[h.robot] = now  # the new life starts here, now
            s.event("collision", tick=h.tick, robot=h.robot, obstacle=h.obstacle, pos=list(h.respawn))
            s.order_respawn(h.tick, h.robot, h.respawn)
        # periodic samples (the next period brings newer ones): dropped under congestion
        # rather than stalling the router (foresight.bus.Bus.put)
        if s.o.relay:
            times = {rid: self.pose_time.get(rid, now) for rid in sim.pos}
            cells = s.publish_cells(sim.t, robots=True, drop=True, times=times)
        else:
            cells = s.publish_cells(sim.t, robots=False, drop=True)
        s.send_tick(k, cells, [], drop=True)
        s.record.frames.append(sim.positions(max(sim.n, sim.next_id)))

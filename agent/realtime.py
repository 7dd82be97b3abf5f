"""A robot on the realtime clock: its own period, samples with their sender time.

Every period (1 / rate, default 10 Hz, on absolute deadlines so it does not drift) the
robot drains what came in — the world's view of its cell (the states of the cells around it:
obstacles, and with relay the other robots' newest poses) or, without relay, the other robots' own pose messages per
cell, each pose stamped with its sender's clock — keeps the newest pose of every
neighbour and forgets those not heard from for `expire` seconds (and ignores those the
world no longer counts, per its latest tick), records a new obstacle
sample timed on the world's period grid (`_grid_time`), decides, moves, and publishes its pose under its cell.

Times are converted to steps as seconds × rate, so the predictor (foresight.core.memory,
foresight.core.prediction) sees the sample times on the scale of its parameters, and the traces
are evaluated at the decision time (with `delay.compensate`, the default; foresight/core/latency.py,
which also carries each neighbour's pose forward to it).
The robot reports its achieved control rate and the age of the data it decided on
(now - sample time of every neighbour pose and obstacle state it used), p50 / p99.

Every time here is the session's clock (`AgentSession.clock`, foresight/bus/clock.py): the
loop's monotonic clock by default, a test's own clock when it drives the loop.
"""

from __future__ import annotations

import time

import numpy as np

from foresight import wire
from foresight.bus.clock import wait_inbox
from foresight.core.latency import extrapolate
from foresight.core.stats import pct_ms

from .session import AgentSession

__all__ = ["RealtimeLoop"]

_AGES = 4096  # ages kept per robot for the percentiles (a ring of the newest)
_PHASE = 0.6180339887  # robot k starts its periods k * _PHASE periods (mod 1) after the world's first


class RealtimeLoop:
    """The realtime robot's loop: registers as the session's sink, keeps the newest pose of
    every neighbour and obstacle state, and decides once per period (`run`)."""

    def __init__(self, session: AgentSession) -> None:
        self.s = session
        self.nbrs: dict[int, tuple[float, list[float]]] = {}  # id -> (sample time, pos)
        self.prev: dict[int, tuple[float, list[float]]] = {}  # id -> the sample before (compensation)
        self.obs: tuple[int, float, dict[int, list[float]]] | None = None  # newest world period: k, time, states
        self.obs_used = -1.0  # sample time of the last obstacle state recorded
        self.epoch: float | None = None  # the world's period grid: period k holds from epoch + k / rate
        self.ages: list[float] = []
        self.expired = 0
        self.members: set[int] = set()  # the robots the world counted at its latest tick
        self.world_at: float | None = None  # clock time of the latest new tick or view from the world
        self.was_member = False
        session.sink = self

    # -- what the session hands us (on the loop): keep the newest per sender -----------
    def pose(self, args: tuple[int, int, int], msg: wire.PoseMsg) -> None:
        """A neighbour's own pose (without relay), kept if newer than the one held."""
        rid = args[2]
        if msg["id"] != rid:
            raise wire.WireError(f"pose of robot {msg['id']} on the key of robot {rid}")
        old = self.nbrs.get(rid)
        if old is None or msg["time"] > old[0]:
            self._keep(rid, old, msg["time"], msg["pos"])

    def _keep(self, rid: int, old: tuple[float, list[float]] | None, t: float, pos: list[float]) -> None:
        if old is not None:
            self.prev[rid] = old
        self.nbrs[rid] = (t, pos)

    def view(self, cell: tuple[int, int], msg: wire.ViewMsg) -> None:
        """The obstacle states of a world period, and (relay) the robots' poses newer than held."""
        cells, times = msg["cells"], msg.get("robot_time")
        self.world_at = now = self.s.clock.now()  # the world is there (see `run`)
        too_old = now - self.s.terms.expire  # a silent robot's pose, relayed again
        k = msg["t"]  # the world period: its views make one obstacle sample, timed by the first
        if any(state.obstacles for state in cells) and (self.obs is None or k > self.obs[0]):
            self.obs = (k, msg["time"], {})
        for i, (_, _, robots, xy, obstacles, oxy) in enumerate(cells):  # a CellState, unpacked (hot)
            if robots:  # relayed by the world, with their sample times
                for j, (rid, t) in enumerate(zip(robots, times[i] if times else [msg["time"]] * len(robots),
                                                 strict=True)):
                    old = self.nbrs.get(rid)
                    if t >= too_old and (old is None or t > old[0]):
                        self._keep(rid, old, t, xy[2 * j:2 * j + 2])
            if obstacles and self.obs is not None and k == self.obs[0]:
                self.obs[2].update({o: oxy[2 * j:2 * j + 2] for j, o in enumerate(obstacles)})

    # -- one period ------------------------------------------------------------------
    def control(self) -> None:
        """One control period: forget silent neighbours, record the obstacles, decide, refocus
        and publish the new pose."""
        s, r = self.s, self.s.robot
        now = s.clock.now()
        rate, expire = s.terms.rate, s.terms.expire
        for rid in [k for k, (t, _) in self.nbrs.items() if now - t > expire]:
            del self.nbrs[rid]  # not heard from: gone, stopped, or out of our cells
            self.prev.pop(rid, None)
            self.expired += 1
        if self.obs is not None and self.obs[1] > self.obs_used:
            k, t_obs, states = self.obs
            r.observe(self._grid_time(k, t_obs) * rate, *r.obstacle_arrays(states))
            self.obs_used = t_obs
        # a neighbour the world has dropped (silent too long) may wake up and talk again:
        # only robots the world still counts are sensed
        ids = sorted(k for k in self.nbrs if k != r.id and k in self.members)
        nbr = np.array([self.nbrs[k][1] for k in ids], dtype=float).reshape(len(ids), 2)
        if r.cfg.delay.compensate and ids:  # each pose moved to the present (foresight.core.latency)
            t1 = np.array([self.nbrs[k][0] for k in ids])
            t0, p0 = zip(*(self.prev.get(k, self.nbrs[k]) for k in ids), strict=True)
            nbr = extrapolate(nbr, np.array(p0, dtype=float).reshape(len(ids), 2),
                              (t1 - np.array(t0)) * rate, (now - t1) * rate, r.cfg.robot.step)
        new = r.decide(now * rate, ids, nbr)
        used = set(r.last_sensed)
        ages = [now - self.nbrs[k][0] for k in ids if k in used]
        if self.obs is not None and r.seen.any():
            ages.append(now - self.obs_used)
        self.ages.extend(ages)
        if len(self.ages) > 2 * _AGES:
            del self.ages[:-_AGES]
        for rid in used:  # when each robot's pose was last used
            s.stats.sensed_time[str(rid)] = round(now, 4)
        s.focus(r.last_pos, new)  # where the world last heard of us, and where we go
        s.send_pose(new)
        s.stats.ticks += 1

    def _grid_time(self, k: int, stamp: float) -> float:
        """When world period k's obstacle state holds. The obstacles move one step per world
        period and the world starts period k on an absolute deadline, epoch + k / rate, but
        stamps its views a little later (its lateness, >= 0, tens of ms). Timing the records
        by their stamps would put that jitter into every velocity the predictor fits (and
        compensation extrapolates it over the data's age), so the records are timed on the
        grid: the least stamp - k / rate seen is the epoch. A world that fell a whole period
        behind restarts its deadlines later; then the epoch moves up with it."""
        rate = self.s.terms.rate
        x = stamp - k / rate
        if self.epoch is None or x < self.epoch or x > self.epoch + 1.0 / rate:
            self.epoch = x
        return self.epoch + k / rate

    def _on_tick(self, tick: wire.TickMsg) -> str | None:
        """The world's latest period: who it counts. "removed" once it no longer counts us."""
        self.members = {i for cell in tick["cells"] for i in cell.robots}
        member = self.s.robot.id in self.members
        if self.was_member and not member:
            return "removed"  # dropped by the world (we were silent too long)
        self.was_member = self.was_member or member
        return None

    # -- the run ---------------------------------------------------------------------
    async def run(self) -> str:
        """The control loop after joining. Returns the exit reason."""
        s, clock = self.s, self.s.clock
        started = False
        seen_t = -1
        period = 1.0 / s.terms.rate
        due = clock.now()
        t_start = None
        try:
            while True:
                while True:  # orders (respawns), the end and the world's liveliness, until due
                    s.dispatch_all()
                    # a world whose ticks or views still come is there, whatever its token did
                    # (a lease lapsed on a busy machine): gone once its token and they both were
                    if self.world_at is None or clock.now() - self.world_at > s.o.world_grace:
                        s.check_world()
                    tick = s.latest_tick
                    if tick is not None and tick["end"]:
                        return "end"
                    if tick is not None and tick["t"] != seen_t:
                        seen_t, self.world_at = tick["t"], clock.now()
                        if (reason := self._on_tick(tick)) is not None:
                            return reason
                        if not started:
                            started = True  # the world's first period: the run is on
                            # spread the robots' phases over the period (no burst of 80 at once)
                            t_start = clock.now()
                            due = t_start + period * ((s.robot.id * _PHASE) % 1.0)
                    if started and clock.now() >= due:
                        break
                    until = due if started else clock.now() + s.o.idle_timeout
                    if not await wait_inbox(s.inbox, clock, until) and not started:
                        return "idle timeout"
                s.t = s.stats.ticks  # the clock of injected message faults: our periods
                s.collect()
                c0 = time.thread_time()
                self.control()
                s.add_cpu("step", time.thread_time() - c0)
                due += period
                if clock.now() > due + period:  # fell behind by a whole period: do not burst
                    due = clock.now() + period
                    s.stats.skipped += 1
        finally:
            self._report(t_start)

    def _report(self, t_start: float | None) -> None:
        st = self.s.stats
        if t_start is not None:
            elapsed = self.s.clock.now() - t_start
            st.control_rate_hz = round(st.ticks / elapsed, 3) if elapsed > 0 else None
        ys = sorted(self.ages)
        if ys:
            st.data_age_ms = {"p50": pct_ms(ys, 0.5), "p99": pct_ms(ys, 0.99)}
            st.data_age_sample = [round(x, 5) for x in ys[:: max(1, len(ys) // 200)]]
        st.expired = self.expired

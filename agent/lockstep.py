"""A robot on the lockstep clock: the world's tick drives it.

Per tick t the robot finds its own cell in the tick's list, waits (up to the pose deadline)
for that cell's state, which says where the world put it, then for the states of every
occupied cell within its sensing range, decides, refocuses, and sends its move for t + 1.
All of them come in one message, the view of its cell (the states of every occupied cell a
robot in that cell may sense). The views were sent before the tick on the same path, so
they are normally already waiting in their rings (docs/protocol.md, section 8): the robot
is woken once per tick and takes one view, not one message per cell. A newer tick arriving
meanwhile wins (the world moved on without us).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

from foresight import wire
from foresight.bus.clock import wait_inbox

from .session import AgentSession

__all__ = ["LockstepLoop"]

log = logging.getLogger("agent")
_WINDOW = 3  # keep cell states for ticks t .. t + _WINDOW (others are stale)
_POLL = (0.0005, 0.008)  # first and longest re-check interval while a cell state is late


class LockstepLoop:
    """The lockstep robot's loop: registers as the session's sink, keeps the views of ticks
    t .. t + 3 and runs one decision per tick (`run`)."""

    def __init__(self, session: AgentSession) -> None:
        self.s = session
        # t -> cell -> its state, from the views of t
        self.snaps: dict[int, dict[tuple[int, int], wire.CellState]] = {}
        self.views: dict[int, set[tuple[int, int]]] = {}  # t -> the cells whose view of t came
        self.was_member = False
        session.sink = self

    # -- what the session hands us ---------------------------------------------------
    def view(self, cell: tuple[int, int], msg: wire.ViewMsg) -> None:
        """Keep a view's cell states for its tick (a stale or repeated view is only counted)."""
        t, floor = msg["t"], self.s.t
        if not floor <= t <= floor + _WINDOW:
            self.s.stats.stale += 1
            return
        seen = self.views.setdefault(t, set())
        if cell in seen:
            self.s.stats.duplicate += 1
            return
        seen.add(cell)
        frame = self.snaps.setdefault(t, {})
        for state in msg["cells"]:  # two views of one tick agree on the cells they share
            frame.setdefault((state.cx, state.cy), state)

    def pose(self, args: tuple[int, int, int], msg: wire.PoseMsg) -> None:
        """Raises WireError: poses belong to the realtime clock."""
        raise wire.WireError("a pose on the lockstep clock")  # never subscribed: the session refuses it first

    # -- waiting ---------------------------------------------------------------------
    def _newer(self, t: int) -> bool:
        tick = self.s.latest_tick
        return tick is not None and (tick["t"] > t or tick["end"])

    async def until(self, done: Callable[[], bool], deadline: float, poll: bool) -> bool:
        """Handle inbox items (and, with poll, re-drain the rings with a short backoff)
        until done() or the session's clock passes deadline."""
        s = self.s
        step = _POLL[0]
        while not done():
            s.check_world()
            now = s.clock.now()
            if now >= deadline:
                return False
            await wait_inbox(s.inbox, s.clock, min(deadline, now + (step if poll else 1.0)))  # wake to check the world
            s.dispatch_all()
            if poll:
                s.collect()
                step = min(2 * step, _POLL[1])
        return True

    # -- the run ---------------------------------------------------------------------
    async def run(self) -> str:
        """Follow the world's ticks until the end. Returns the exit reason."""
        s = self.s
        done_t = -1

        def new_tick() -> bool:
            tick = s.latest_tick
            return tick is not None and (tick["t"] > done_t or tick["end"])

        while True:
            if not await self.until(new_tick, s.clock.now() + s.o.idle_timeout, poll=False):
                return "idle timeout"
            tick = s.latest_tick
            assert tick is not None  # new_tick() held
            if tick["end"]:
                return "end"
            done_t = tick["t"]
            if not await self.tick(tick):
                return "removed"

    async def tick(self, tick: wire.TickMsg) -> bool:
        """One tick; False when the world no longer counts us."""
        s, r, t = self.s, self.s.robot, tick["t"]
        c_tick = time.thread_time()
        if s.stats.first_tick < 0:  # the run's CPU counts from our first move's tick
            s.cpu_start = (time.process_time(), c_tick)
        s.t = t
        for k in [k for k in self.snaps if k < t]:
            del self.snaps[k]
        for k in [k for k in self.views if k < t]:
            del self.views[k]
        for new_life in tick["respawns"]:
            if new_life.id == r.id:  # normally done already, on the respawn order
                s.apply_respawn(t, (new_life.x, new_life.y))
        occupied: set[tuple[int, int]] = set()
        mine = None
        for cell in tick["cells"]:
            occupied.add((cell.cx, cell.cy))
            if mine is None and r.id in cell.robots:
                mine = (cell.cx, cell.cy)
        if mine is None:
            if self.was_member:
                log.warning("tick %d: the world no longer counts robot %d", t, r.id)
                return False
            return True  # joined mid-run, not active yet
        self.was_member = True
        s.collect()
        frame = self.snaps.setdefault(t, {})
        terms = s.terms
        deadline = s.clock.now() + terms.pose_deadline
        # where the world says we are (our move, or where we were if it was not accepted)
        if not await self.until(lambda: mine in frame or self._newer(t), deadline, poll=True):
            s.stats.pose_timeouts += 1
            return True  # we do not know where we are: sit this tick out (the world holds us)
        if self._newer(t):
            s.stats.skipped += 1  # the world moved on without us; follow it
            return True
        here = frame[mine]
        robots, robot_xy = here.robots, here.robot_xy
        i = robots.index(r.id) if r.id in robots else None
        if i is None:  # the tick puts us in this cell, its state does not: garbage
            s.malformed("cell", wire.WireError(f"tick {t}: robot {r.id} missing from the state of cell {mine}"))
            s.stats.pose_timeouts += 1
            return True
        r.place(robot_xy[2 * i:2 * i + 2])
        need = [c for c in wire.cells_covering(r.pos, terms.sensing_range, terms.cell_size) if c in occupied]
        if not await self.until(lambda: all(c in frame for c in need) or self._newer(t), deadline, poll=True):
            s.stats.pose_timeouts += 1  # go on with what arrived
        if self._newer(t):
            s.stats.skipped += 1
            return True
        ids: list[int] = []
        xy: list[float] = []
        oids: list[int] = []
        oxy: list[float] = []
        for c in need:
            state = frame.get(c)
            if state is not None:
                ids += state.robots
                xy += state.robot_xy
                oids += state.obstacles
                oxy += state.obstacle_xy
        c0 = time.thread_time()
        new = r.step_flat(t, ids, xy, oids, oxy)
        c1 = time.thread_time()
        self._note_sensed(t)
        if s.stats.first_tick < 0:
            s.stats.first_tick = t
        s.stats.last_tick = t
        s.focus(r.last_pos, new)  # the world puts us at one of the two
        c2 = time.thread_time()
        s.send_move(t, new)
        c3 = time.thread_time()
        for phase, dt in (("step", c1 - c0), ("focus", c2 - c1), ("send", c3 - c2), ("tick_before_step", c0 - c_tick)):
            s.add_cpu(phase, dt)
        s.stats.ticks += 1
        return True

    def _note_sensed(self, t: int) -> None:
        sensed = self.s.stats.sensed
        for rid in self.s.robot.last_sensed:
            k = str(rid)
            span = sensed.get(k)
            if span is None:
                sensed[k] = [t, t]
            else:
                span[1] = t

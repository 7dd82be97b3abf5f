"""Who takes part in the run, as the world decides it: ids granted on joining, robots
activated when their liveliness token shows (mid-run: from the next tick, event `joined`),
readies after a respawn order, invalid moves counted, robots lost (event `lost`). A robot
whose token vanishes is lost at once, or, with a `grace_clock` (the realtime world's), once
it has been gone `alive_grace` seconds on that clock: a token that comes back within it (a
lease that lapsed on a starved machine, a router restart) costs nothing.

`Roster` holds that state and those decisions over the world's `WorldSim` (which keeps the
positions); it sends nothing itself: events and the forgetting of a lost robot's traffic
go through its host, the session (world/session.py), which does every wire exchange.
docs/protocol.md, sections 6, 9 and 10.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from foresight import wire
from foresight.bus.clock import Clock
from foresight.core.nodeopts import WorldOptions
from foresight.core.params import Config

from .judge import judge_move
from .sim import WorldSim
from .summary import Counters

__all__ = ["Roster", "RosterHost"]

log = logging.getLogger("world")


class RosterHost(Protocol):
    """What the roster asks of the session."""

    def event(self, kind: wire.EventKind, **fields: Any) -> None:
        """Publish (and keep) an event."""
        ...

    def forget(self, rid: int) -> None:
        """Robot rid is no longer part of the run: drop what is kept of its traffic."""
        ...


class Roster:
    """The robots of the run: see the module doc. `sim` is the world's state, `c` its counters."""

    def __init__(self, sim: WorldSim, opts: WorldOptions, cfg: Config, clock: Clock, counters: Counters,
                 host: RosterHost) -> None:
        self.sim, self.o, self.cfg, self.clock, self.c, self.host = sim, opts, cfg, clock, counters, host
        self.readies: set[int] = set()  # robots whose `ready` for the current respawns came in
        self.pending_activation: list[int] = []  # joined mid-run: active from the next tick
        self.lost_at: float | None = None  # clock time of the first loss not yet waited for (refill)
        self.grace_clock: Callable[[], float] | None = None  # set: vanished tokens wait alive_grace on it
        self.token_gone: dict[int, float] = {}  # running robot -> grace_clock time its token vanished

    def grant(self, want: int | None) -> tuple[int, np.ndarray]:
        """An id (`want`, if free) and its spawn position for a join request; ValueError
        (the reason, for the refusal) if there is none to give."""
        return self.sim.join(want)

    def liveliness(self, ident: str, alive: bool) -> None:
        """A robot's token appeared (alive) or went away; ident is the key's, unchecked."""
        if not ident.isdigit() or ident != str(int(ident)):  # "003" is no robot 3
            return
        rid = int(ident)
        if alive:
            if self.token_gone.pop(rid, None) is not None:  # back within its grace
                self.c.tokens_returned += 1
            elif rid in self.sim.pos:  # declared again, never seen gone: our own link came back
                self.c.tokens_again += 1
            if rid in self.sim.reserved:
                if self.sim.started:
                    self.pending_activation.append(rid)  # takes part from the next tick
                else:
                    self.sim.activate(rid)
        elif self.grace_clock is not None and self.sim.started and rid in self.sim.pos:
            self.token_gone.setdefault(rid, self.grace_clock())  # lost if not back in time (`vanished`)
        elif rid in self.sim.pos or rid in self.sim.reserved:
            self.lose(rid, "liveliness")

    def vanished(self, now: float) -> None:
        """Lose every robot whose token has been gone for more than alive_grace by `now`
        (on the grace clock), reason `liveliness`."""
        for rid, since in list(self.token_gone.items()):
            if now - since > self.o.alive_grace:
                self.lose(rid, "liveliness")

    def never_joined(self) -> None:
        """The run starts without the robots 0..n-1 not present: each is lost, "never joined"."""
        for rid in range(self.sim.n):
            if rid not in self.sim.pos:
                self.sim.remove(rid)
                self.host.event("lost", tick=0, robot=rid, reason="never joined")

    def activate_pending(self) -> list[int]:
        """Robots that joined mid-run take part from now (event `joined`); returns their ids."""
        sim, out = self.sim, []
        for rid in self.pending_activation:
            if sim.activate(rid):
                out.append(rid)
                self.host.event("joined", tick=sim.t, robot=rid, pos=[float(v) for v in sim.pos[rid]])
        self.pending_activation.clear()
        return out

    def ready(self, rid: int, t: int) -> bool:
        """Robot rid's `ready` for tick t: counted if t is the current tick (False: stale)."""
        if t != self.sim.t:
            return False
        self.readies.add(rid)
        return True

    def judge(self, rid: int, last: np.ndarray, new: Any, steps: int = 1) -> bool:
        """Is robot rid's move last -> new one an honest robot can make (world/judge.py)?
        An invalid one is counted (the caller holds the robot at `last`); the
        `max_invalid`-th drops the robot, "invalid moves". Nothing a robot sends ends the world."""
        why = judge_move(last, new, self.cfg.robot.step, self.sim.arena, steps)
        if why is None:
            return True
        self.invalid(rid, why)
        return False

    def invalid(self, rid: int, why: str) -> None:
        """Count one invalid move of robot rid (logged); the `max_invalid`-th loses it."""
        k = self.c.invalid[rid] = self.c.invalid.get(rid, 0) + 1
        log.warning("robot %d: invalid move at tick %d (%s), %d of %d", rid, self.sim.t, why, k, self.o.max_invalid)
        if k >= self.o.max_invalid:
            self.lose(rid, "invalid moves")

    def lose(self, rid: int, reason: str) -> None:
        """Robot rid is out of the run (event `lost`, with the reason)."""
        self.sim.remove(rid)
        self.token_gone.pop(rid, None)
        self.host.forget(rid)
        if self.sim.started and self.lost_at is None:
            self.lost_at = self.clock.now()
        log.info("robot %d lost at tick %d (%s)", rid, self.sim.t, reason)
        self.host.event("lost", tick=self.sim.t, robot=rid, reason=reason)

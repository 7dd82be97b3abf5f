"""What the world counts while it runs (`Counters`) and reports at the end (`world_summary`:
world.json, through the record, world/record.py)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .session import WorldSession

__all__ = ["Counters", "world_summary"]


@dataclass
class Counters:
    """Inbound messages the world did not take, by why; and invalid moves, by robot."""

    malformed: int = 0
    stale: int = 0
    duplicate: int = 0
    unexpected: int = 0
    move_misses: int = 0
    tokens_returned: int = 0  # realtime: robots' tokens that vanished and came back within alive_grace
    tokens_again: int = 0  # a running robot's token shown again, never seen gone (the world's link came back)
    invalid: dict[int, int] = field(default_factory=dict)  # robot -> invalid moves (robots of the run only)
    logged: set[str] = field(default_factory=set)  # kinds of garbage logged once (bounded: key kinds)


def world_summary(s: WorldSession, startup: float, run_seconds: float, extra: dict[str, Any]) -> dict[str, Any]:
    """The run's summary (world.json): who and what, the figures, the counters and the clock;
    `extra` is the loop's (world/lockstep.py, world/realtime.py)."""
    sim, o, c = s.sim, s.o, s.c
    head = {"run": s.run_id, "method": s.cfg.run.method, "robots": sim.n, "obstacles": sim.m,
            "steps": s.cfg.run.steps, "seed": s.cfg.run.seed, "mode": o.clock,
            "startup_seconds": round(startup, 3), "run_seconds": round(run_seconds, 3)}
    tail = {"cell_size": s.cell_size, "move_deadline": o.move_deadline, "pose_deadline": o.pose_deadline,
            "malformed": c.malformed, "stale": c.stale, "duplicate": c.duplicate, "unexpected": c.unexpected,
            "move_misses": c.move_misses, "invalid_moves": sum(c.invalid.values()),
            "invalid_moves_by_robot": {str(r): k for r, k in sorted(c.invalid.items())},
            "inbox_overflow": s.inbox.overflow, "oversize": s.inbox.oversize, "pid": os.getpid(), **extra}
    return s.record.summary(sim, head, tail)

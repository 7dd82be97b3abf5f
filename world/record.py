"""The world's record of a run: events as they happen (events.jsonl; the event log it serves,
each event's payload as published, is world/eventlog.py), the robots' positions at every
tick, tick timings, and at the end world.json and trajectory.npz."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from foresight.core.stats import pct_ms
from foresight.rundir import EventsFile, RunDir

from .sim import WorldSim

__all__ = ["WorldRecord"]


class WorldRecord:
    """`with record:` keeps events.jsonl open (when there is an `out` directory)."""

    def __init__(self, out: Path | None) -> None:
        self.rd = RunDir(out) if out is not None else None  # its files: foresight/rundir.py
        self.events: list[dict[str, Any]] = []
        self.frames: list[np.ndarray] = []  # robot positions, one (ids, 2) array per tick
        self.tick_seconds: list[float] = []  # how long each tick (or period) took
        self.tick_starts: list[float] = []  # clock time when each tick (or period) was published
        self._file: EventsFile | None = None

    def __enter__(self) -> WorldRecord:
        if self.rd is not None:
            self._file = self.rd.create(exist_ok=True).open_events()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def event(self, kind: str, fields: dict[str, Any]) -> None:
        """Keep one event (tuples as lists) and append it to events.jsonl when there is one."""
        rec = {"event": kind, **{k: (list(v) if isinstance(v, tuple) else v) for k, v in fields.items()}}
        self.events.append(rec)
        if self._file is not None:
            self._file.write(rec)  # flushed: the line is there for a reader at once

    def of(self, kind: str) -> list[dict[str, Any]]:
        """The events of `kind`, in order."""
        return [e for e in self.events if e["event"] == kind]

    def summary(self, sim: WorldSim, head: dict[str, Any], tail: dict[str, Any]) -> dict[str, Any]:
        """world.json: head (who and what), the run's figures, tail (counters, clock); written
        with trajectory.npz when there is an `out` directory."""
        run_seconds = head["run_seconds"]
        summary = {
            **head, "ticks": sim.t, "collisions": len(self.of("collision")),
            "mean_potential": float(np.mean([v for _, v in sim.potential])) if sim.potential else None,
            "lost": self.of("lost"), "joined": self.of("joined"),
            "ticks_per_second": round(sim.t / run_seconds, 2) if run_seconds > 0 else None,
            "max_tick_seconds": round(max(self.tick_seconds), 4) if self.tick_seconds else None,
            "tick_p50_ms": pct_ms(self.tick_seconds, 0.50), "tick_p99_ms": pct_ms(self.tick_seconds, 0.99),
            "max_tick_gap_seconds": (round(float(np.max(np.diff(self.tick_starts))), 4)
                                     if len(self.tick_starts) > 1 else None),
            **tail,
        }
        if self.rd is not None:
            width = max(len(f) for f in self.frames)
            traj = np.full((len(self.frames), width, 2), np.nan)
            for k, f in enumerate(self.frames):
                traj[k, :len(f)] = f
            starts = np.array(self.tick_starts)
            self.rd.write_trajectory(robots=traj, potential=np.array(sim.potential, dtype=float).reshape(-1, 2),
                                     tick_starts=starts - (starts[0] if len(starts) else 0.0),
                                     tick_seconds=np.array(self.tick_seconds))
            self.rd.write_json(self.rd.WORLD, summary)
        return summary

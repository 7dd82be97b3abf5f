"""Replay a finished lockstep fleet run (runs/<run-id>/) as observer states.

The world records every robot position per tick and every collision; the obstacles are
not stored because they depend only on the seed: the world draws them from
SeedSequence(seed, spawn_key=(0, 0)), the same stream `foresight.core.obstacles.trajectories` uses
(tested). Each robot's obstacle records follow from the positions by the same memory
semantics the agents run (`foresight.core.memory.ObstacleMemory`), so the predicted traces of a
replay are the ones the agents fitted. This is what `foresight launch --record` writes.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from foresight.core.geometry import make_arena
from foresight.core.memory import ObstacleMemory
from foresight.core.obstacles import trajectories
from foresight.core.params import Config, config_from_mapping
from foresight.core.scene import Predictions, StepState, predict_traces
from foresight.core.seeds import stream
from foresight.rundir import RunDir

__all__ = ["PredictionTracker", "record_run", "replay_run"]


class PredictionTracker:
    """Every robot's obstacle records as its agent keeps them, rebuilt by an observer that
    sees the positions only; the predicted traces the agents fit follow from them.

    One run (R = 1) of `n` robots; `grow` makes room for robots that join later. Per tick,
    in order: `reset` the robots that start a new life at t (a respawn forgets every
    record), `update` with the positions at t, then `predictions` (the traces fitted at t).
    Used by the replay of a run directory and by the live view of a running fleet
    (orchestrator/view/fleet_view.py), so both show the same traces for the same positions.
    """

    def __init__(self, cfg: Config, n: int) -> None:
        self.params = cfg.prediction
        self.m = cfg.obstacles.count
        self.r2 = cfg.robot.sensing_range**2
        self.memory = ObstacleMemory.empty((1, n), self.m, self.params)
        self.now: int | None = None  # the tick of the last update
        self._pos = np.zeros((1, n, 2))
        self._sensed = np.zeros((1, n, self.m), dtype=bool)

    @property
    def n(self) -> int:
        """The number of robots it has room for."""
        return self.memory.count.shape[1]

    def grow(self, n: int) -> None:
        """Room for robots 0..n-1; the new ones have no records."""
        if n <= self.n:
            return
        old, k = self.memory, self.n
        self.memory = ObstacleMemory.empty((1, n), self.m, self.params)
        self.memory.pos[:, :k], self.memory.time[:, :k], self.memory.count[:, :k] = old.pos, old.time, old.count
        self._pos = np.concatenate([self._pos, np.zeros((1, n - k, 2))], axis=1)
        self._sensed = np.concatenate([self._sensed, np.zeros((1, n - k, self.m), dtype=bool)], axis=1)

    def reset(self, robots) -> None:
        """Robots (ids) that start a new life: they forget every record."""
        hit = np.zeros((1, self.n), dtype=bool)
        hit[0, list(robots)] = True
        if hit.any():
            self.memory.reset(hit)

    def update(self, t: int, robots: np.ndarray, obstacles: np.ndarray) -> None:
        """Positions at tick t: robots (1, n, 2), obstacles (1, m, 2). A NaN robot (absent)
        or obstacle (not seen) is sensed by nobody."""
        n = self.n
        d = robots[:, :, None, :] - obstacles[:, None, :, :]
        sensed = np.sum(d * d, axis=-1) <= self.r2  # NaN compares False
        self.memory.update(sensed, np.broadcast_to(obstacles[:, None], (1, n, self.m, 2)), float(t), self.params)
        self.now, self._pos, self._sensed = t, robots, sensed

    def predictions(self) -> Predictions:
        """The traces fitted at the tick of the last `update`."""
        if self.now is None:
            raise RuntimeError("predictions before the first update")
        opos, otime, ocount = self.memory.records(float(self.now), self.params, self._sensed)
        return predict_traces(np.nan_to_num(self._pos), opos, otime, ocount, float(self.now), self.params)


def _load(run_dir: Path) -> tuple[Config, np.ndarray, np.ndarray, list[dict]]:
    rd = RunDir(run_dir)
    for name in (rd.CONFIG, rd.TRAJECTORY, rd.EVENTS):
        if not (rd / name).exists():
            raise FileNotFoundError(f"{run_dir}: no {name}; is this a `foresight launch` run directory?")
    cfg = config_from_mapping(rd.read_json(rd.CONFIG), str(rd / rd.CONFIG))
    traj = rd.read_trajectory()
    return cfg, traj["robots"], traj["potential"], rd.read_events()


def replay_run(run_dir: str | Path) -> tuple[Config, Iterator[StepState]]:
    """(config, iterator of StepState for ticks 0..T) of a lockstep run directory."""
    run_dir = Path(run_dir)
    cfg, robots, potential, events = _load(run_dir)
    arena = make_arena(cfg.arena)
    T = robots.shape[0] - 1
    m = cfg.obstacles.count
    obs = trajectories(stream(cfg.run.seed, 0, "obstacles"), m, T, cfg.obstacles, cfg.obstacle_speed, arena)
    hits: dict[int, list[tuple[int, int, int]]] = {}
    for e in events:
        if e.get("event") == "collision":
            hits.setdefault(int(e["tick"]), []).append((0, int(e["robot"]), int(e["obstacle"])))
    pot = {int(t): float(v) for t, v in potential}

    def states() -> Iterator[StepState]:
        tracker = PredictionTracker(cfg, robots.shape[1]) if cfg.run.method == "pred" else None
        for t in range(T + 1):
            pos = robots[t][None]  # (1, n, 2); absent robots are NaN and sense nothing
            preds = None
            if tracker is not None and t < T:
                tracker.update(t, pos, obs[t][None])
                preds = tracker.predictions()
            v = np.array([pot[t]]) if t in pot else None
            yield StepState.build(t, np.array([0]), pos, obs[t][None],  # NaN rows: not drawn
                                  hits.get(t, ()), v, preds)
            if tracker is not None and t + 1 in hits:  # a respawned robot starts with no records
                tracker.reset([robot for _, robot, _ in hits[t + 1]])

    return cfg, states()


def record_run(run_dir: str | Path, out: str | Path, **view) -> Path:
    """Write the run's recording (MCAP) from its directory; returns the path."""
    from .record import McapRecorder

    cfg, states = replay_run(run_dir)
    with McapRecorder(out, cfg.replace(run__runs=1), **view) as rec:
        for st in states:
            rec(st.step, st)
    return Path(out)

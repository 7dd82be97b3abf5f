"""Replay a finished lockstep fleet run (runs/<run-id>/) as observer states.

The world records every robot position per tick and every collision; the obstacles are
not stored because they depend only on the seed: the world draws them from
SeedSequence(seed, spawn_key=(0, 0)), the same stream `core.obstacles.trajectories` uses
(tested). Each robot's obstacle records follow from the positions by the same memory
semantics the agents run (`core.memory.ObstacleMemory`), so the predicted traces of a
replay are the ones the agents fitted. This is what `foresight launch --record` writes.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from core.geometry import make_arena
from core.memory import ObstacleMemory
from core.obstacles import trajectories
from core.params import Config, config_from_mapping

from .batch import STREAM_OBSTACLES, run_rngs
from .record import StepState, predict_traces

__all__ = ["record_run", "replay_run"]


def _load(run_dir: Path) -> tuple[Config, np.ndarray, np.ndarray, list[dict]]:
    for name in ("config.json", "trajectory.npz", "events.jsonl"):
        if not (run_dir / name).exists():
            raise FileNotFoundError(f"{run_dir}: no {name}; is this a `foresight launch` run directory?")
    cfg = config_from_mapping(json.loads((run_dir / "config.json").read_text()), str(run_dir / "config.json"))
    with np.load(run_dir / "trajectory.npz") as z:
        robots, potential = z["robots"], z["potential"]
    events = [json.loads(line) for line in (run_dir / "events.jsonl").read_text().splitlines() if line.strip()]
    return cfg, robots, potential, events


def replay_run(run_dir: str | Path) -> tuple[Config, Iterator[StepState]]:
    """(config, iterator of StepState for ticks 0..T) of a lockstep run directory."""
    run_dir = Path(run_dir)
    cfg, robots, potential, events = _load(run_dir)
    arena = make_arena(cfg.arena)
    T = robots.shape[0] - 1
    m = cfg.obstacles.count
    obs = trajectories(run_rngs(cfg.run.seed, 0)[STREAM_OBSTACLES], m, T, cfg.obstacles, cfg.obstacle_speed, arena)
    hits: dict[int, list[tuple[int, int, int]]] = {}
    for e in events:
        if e.get("event") == "collision":
            hits.setdefault(int(e["tick"]), []).append((0, int(e["robot"]), int(e["obstacle"])))
    pot = {int(t): float(v) for t, v in potential}

    def states() -> Iterator[StepState]:
        n = robots.shape[1]
        memory = ObstacleMemory.empty((1, n), m, cfg.prediction) if cfg.run.method == "pred" else None
        r2 = cfg.robot.sensing_range**2
        for t in range(T + 1):
            pos = robots[t][None]  # (1, n, 2); absent robots are NaN and sense nothing
            preds = None
            if memory is not None and t < T:
                d = pos[:, :, None, :] - obs[t][None, None]
                sensed = np.sum(d * d, axis=-1) <= r2
                memory.update(sensed, np.broadcast_to(obs[t][None, None], (1, n, m, 2)), float(t), cfg.prediction)
                opos, otime, ocount = memory.records(float(t), cfg.prediction, sensed)
                preds = predict_traces(np.nan_to_num(pos), opos, otime, ocount, float(t), cfg.prediction)
            v = np.array([pot[t]]) if t in pot else None
            yield StepState.build(t, np.array([0]), np.where(np.isnan(pos), 0.0, pos), obs[t][None],
                                  hits.get(t, ()), v, preds)
            if memory is not None and t + 1 in hits:  # a respawned robot starts with no records
                hit = np.zeros((1, n), dtype=bool)
                for _, robot, _ in hits[t + 1]:
                    hit[0, robot] = True
                memory.reset(hit)

    return cfg, states()


def record_run(run_dir: str | Path, out: str | Path, **view) -> Path:
    """Write the run's recording (MCAP) from its directory; returns the path."""
    from .record import McapRecorder

    cfg, states = replay_run(run_dir)
    with McapRecorder(out, cfg.replace(run__runs=1), **view) as rec:
        for st in states:
            rec(st.step, st)
    return Path(out)

"""The in-process batch simulator: every robot of every run stepped as arrays.

Each step is two-phase (all velocities from one snapshot, then all moves), collisions are
judged along the whole step, and collided robots respawn with no obstacle records.

Seeds: every run draws from its own streams (foresight.core.seeds): a run's obstacles and starting
positions depend only on the base seed, the run index and the config, never on the method
or on how runs are split across workers (common random numbers).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from foresight.core.control import displacement, velocity
from foresight.core.grid import gather, near, pad, swept_hits
from foresight.core.memory import SparseMemory, newest_records
from foresight.core.params import Config
from foresight.core.perception import Perception
from foresight.core.scene import StepState, predict_traces
from foresight.core.spawn import corner_clearance, respawn_point

from .dense import DENSE_METHODS, simulate_dense
from .result import BatchResult, Runs

__all__ = ["BatchResult", "simulate"]


def simulate(cfg: Config, run_ids: list[int] | np.ndarray | None = None,
             progress: Callable[[int], None] | None = None,
             trajectory_hook: Callable[[int, np.ndarray, np.ndarray], None] | None = None,
             observer: Callable[[int, StepState], None] | None = None) -> BatchResult:
    """Run cfg.run.runs runs (or the given run indices) of cfg.run.steps steps.

    progress(k) is called with the number of steps just completed (for a progress bar).
    trajectory_hook(step, robots (R, n, 2), obstacles (R, m, 2)) sees every state.
    observer(step, state) sees every state as a `foresight.core.scene.StepState` (steps 0..T,
    in order), with the predicted traces for method "pred"; they are computed only when an
    observer is given, and observing never changes the result.
    """
    if cfg.run.method in DENSE_METHODS or cfg.delay.steps:  # docs/beyond.md's research runs
        return simulate_dense(cfg, run_ids, progress, trajectory_hook, observer)
    runs = Runs(cfg, run_ids, progress, trajectory_hook, observer, full_potential=cfg.run.full_potential)
    method, R, n, m, T = runs.method, runs.R, runs.n, runs.m, runs.T
    arena, traj, pos = runs.arena, runs.traj, runs.pos0
    # Who senses whom comes from cell lists (foresight.core.grid), so a step costs time linear in n at
    # constant density; neighbours and obstacles are in index order, as the agents have them.
    memory = SparseMemory((R, n), cfg.prediction) if method == "pred" else None
    rng_sense = cfg.robot.sensing_range
    rc = cfg.robot.collision_radius
    for t in range(T):
        obs = np.ascontiguousarray(traj[:, t])  # (R, m, 2)
        nbr_ids = pad(*near(pos, pos, rng_sense, exclude_self=True), (R, n))  # (R, n, K), -1: none
        nbr_pos = gather(nbr_ids, pos)
        sensed = near(pos, obs, rng_sense)  # CSR over (run, robot): the obstacles in range
        if memory is not None:
            memory.update(*sensed, obs, float(t))
            opos, otime, ocount, oids = memory.records(float(t))
            if observer is not None:  # the traces this step's controller fits, before it moves
                runs.observe(t, pos, obs, predict_traces(pos, opos, otime, ocount, float(t), cfg.prediction, oids))
        else:
            oids = pad(*sensed, (R, n))
            opos, otime, ocount = newest_records(gather(oids, obs), float(t), oids >= 0)
            if observer is not None:
                runs.observe(t, pos, obs)
        perc = Perception(pos, np.asarray(float(t)), nbr_pos, nbr_ids >= 0, opos, otime, ocount)
        new = arena.project_inside(pos + displacement(velocity(perc, cfg, method), cfg, method))

        if m:
            hit = swept_hits(pos, new, obs, traj[:, t + 1], rc)  # (H, 3): run index, robot, obstacle
            clear: dict[int, np.ndarray] = {}  # per run: the corners' clearance, shared by its respawns
            for r, i, j in hit.tolist():
                runs.collided(t, r, i, j)
                if r not in clear:
                    clear[r] = corner_clearance(arena, traj[r, t + 1], cfg.spawn)
                new[r, i] = respawn_point(runs.rng_resp[r], arena, traj[r, t + 1], cfg.spawn, clear[r])
            if memory is not None and len(hit):
                respawned = np.zeros((R, n), dtype=bool)
                respawned[hit[:, 0], hit[:, 1]] = True
                memory.reset(respawned)
        pos = new
        runs.stepped(t, pos)
    return runs.result(pos)

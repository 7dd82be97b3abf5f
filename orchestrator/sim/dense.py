"""The all-pairs batch step, kept for the research runs of docs/beyond.md: the methods
`safe` and `bound`, and sensing delay (`[delay] steps > 0`). `batch.simulate` hands those
configurations here; everything else runs on its cell lists.

It is the simulator as it was before the cell lists (issue 11), with the additions of
issue 10, so it gives the paper's methods the same numbers as batch.py; its cost per step
is quadratic in the robots, fine at the paper's sizes (n <= 120) where these runs are made.
Making it linear means the safety layer and the delayed sensing on cell lists: not done yet.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from foresight.core.control import bound_velocity, displacement, velocity
from foresight.core.memory import ObstacleMemory, newest_records
from foresight.core.metrics import swept_min_distance
from foresight.core.params import Config, ConfigError
from foresight.core.perception import Perception
from foresight.core.scene import StepState, predict_traces
from foresight.core.spawn import respawn_point

from .delay import DelayedSensing, sense_kernel
from .result import BatchResult, Runs

__all__ = ["DENSE_METHODS", "MAX_DENSE_ROBOTS", "simulate_dense"]

_WITH_MEMORY = ("pred", "safe", "bound")
DENSE_METHODS = ("safe", "bound")  # and any method with delay.steps > 0
MAX_DENSE_ROBOTS = 2000  # an (R, n, n, 2) float pair array is 16 MB a run at 1,000 robots, 1.6 GB at 10,000


def simulate_dense(cfg: Config, run_ids: list[int] | np.ndarray | None = None,
             progress: Callable[[int], None] | None = None,
             trajectory_hook: Callable[[int, np.ndarray, np.ndarray], None] | None = None,
             observer: Callable[[int, StepState], None] | None = None) -> BatchResult:
    """`batch.simulate` for the research runs (the module's docstring): the same arguments,
    the same result, its docstring says what each is (cfg.run.runs runs, or the given run
    indices, of cfg.run.steps steps)."""
    if cfg.run.robots > MAX_DENSE_ROBOTS:
        raise ConfigError(f"run.robots = {cfg.run.robots}: method {cfg.run.method!r} and sensing delay run on the "
                          f"all-pairs step (quadratic in n), at most {MAX_DENSE_ROBOTS} robots")
    runs = Runs(cfg, run_ids, progress, trajectory_hook, observer, full_potential=True)
    method, R, n, m, T = runs.method, runs.R, runs.n, runs.m, runs.T
    arena, traj, pos = runs.arena, runs.traj, runs.pos0
    memory = ObstacleMemory.empty((R, n), m, cfg.prediction) if method in _WITH_MEMORY else None
    sensing2 = cfg.robot.sensing_range**2
    nbr_mask = np.empty((R, n, n), dtype=bool)
    sensed = np.empty((R, n, m), dtype=bool)
    rc = cfg.robot.collision_radius
    late = DelayedSensing(cfg, pos) if cfg.delay.steps > 0 else None
    for t in range(T):
        obs = traj[:, t]  # (R, m, 2)
        now = float(t)
        if late is None:
            sense_kernel(pos, np.ascontiguousarray(obs), sensing2, nbr_mask, sensed)
            nbr_pos = pos[:, None, :, :]  # every robot of a run sees the same candidates
            obs_s, sample_t, fresh = obs, now, True
        else:  # what each robot senses is d steps old (orchestrator/sim/delay.py)
            nbr_pos, nbr_mask, obs_s, sensed, now = late.sense(t, pos, traj)
            sample_t, fresh = float(late.sample_time(t)), t == 0 or t >= cfg.delay.steps
        if memory is not None:
            if fresh:  # a new sample (while t < d, the robots still hold the one of step 0)
                memory.update(sensed, np.broadcast_to(obs_s[:, None], (R, n, m, 2)), sample_t, cfg.prediction)
            opos, otime, ocount = memory.records(sample_t, cfg.prediction, sensed)
            if observer is not None:  # the traces this step's controller fits, before it moves
                runs.observe(t, pos, obs, predict_traces(pos, opos, otime, ocount, now, cfg.prediction))
        else:
            opos, otime, ocount = newest_records(np.broadcast_to(obs_s[:, None], (R, n, m, 2)), sample_t, sensed)
            if observer is not None:
                runs.observe(t, pos, obs)
        perc = Perception(pos, np.asarray(now), nbr_pos, nbr_mask, opos, otime, ocount)
        if method == "bound":  # the layer fed the true future of what is sensed now
            ahead = traj[:, np.minimum(np.arange(t, t + cfg.safety.horizon + 1), T)]  # (R, H+1, m, 2)
            v = bound_velocity(perc, cfg, ahead.transpose(0, 2, 1, 3)[:, None])
        else:
            v = velocity(perc, cfg, method)
        new = arena.project_inside(pos + displacement(v, cfg, method))

        if m:
            dmin = swept_min_distance(pos[:, :, None, :], new[:, :, None, :],
                                      obs[:, None, :, :], traj[:, t + 1][:, None, :, :])
            hit = dmin < rc  # (R, n, m)
            hit_robot: np.ndarray = np.asarray(hit.any(axis=-1))  # (R, n) bool; asarray: for the type, no copy
            if hit_robot.any():
                for r, i in zip(*np.nonzero(hit_robot), strict=True):
                    j = int(np.argmin(dmin[r, i]))
                    runs.collided(t, int(r), int(i), j)
                    new[r, i] = respawn_point(runs.rng_resp[r], arena, traj[r, t + 1], cfg.spawn)
                if memory is not None:
                    memory.reset(hit_robot)
        pos = new
        if late is not None:
            late.push(pos)
        runs.stepped(t, pos)
    return runs.result(pos)

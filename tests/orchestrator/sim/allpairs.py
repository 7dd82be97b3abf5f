"""A frozen copy of the all-pairs batch step (orchestrator/batch.py at revision 989f17c):
the oracle for the cell-list simulator on any machine (the stored digests of
tests/data/bit_identity.json hold only for the numpy build they were taken with).

Every robot is tested against every robot and obstacle, the obstacle records are a dense
ring per (robot, obstacle) pair, the judge an (R, n, m) swept test, and the potential an
all-pairs loop that sums the full and the sensed terms together. The controller itself
(foresight.core.control) is shared: the cell lists change what it is given, not what it computes.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from foresight.core.control import displacement, velocity
from foresight.core.geometry import Arena, boundary_potential, make_arena
from foresight.core.memory import ObstacleMemory
from foresight.core.metrics import swept_min_distance
from foresight.core.obstacles import batch_trajectories
from foresight.core.params import Config, PotentialParams
from foresight.core.perception import Perception
from foresight.core.seeds import run_rngs
from foresight.core.spawn import initial_robots, respawn_point


@numba.njit(cache=True)
def _sense(pos, obs, rng2, nbr_mask, sensed):
    for b in range(pos.shape[0]):
        n = pos.shape[1]
        for i in range(n):
            for j in range(n):
                dx = pos[b, i, 0] - pos[b, j, 0]
                dy = pos[b, i, 1] - pos[b, j, 1]
                nbr_mask[b, i, j] = (i != j) and (dx * dx + dy * dy <= rng2)
            for j in range(obs.shape[1]):
                dx = pos[b, i, 0] - obs[b, j, 0]
                dy = pos[b, i, 1] - obs[b, j, 1]
                sensed[b, i, j] = dx * dx + dy * dy <= rng2


@numba.njit(cache=True)
def _pairs(robots, obstacles, w_r, w_o, h, rng, rr, ro, rr_s, ro_s):
    for b in range(robots.shape[0]):
        s = 0.0
        s_near = 0.0
        n = robots.shape[1]
        for i in range(n):
            for j in range(i + 1, n):
                dx = robots[b, i, 0] - robots[b, j, 0]
                dy = robots[b, i, 1] - robots[b, j, 1]
                r = max(math.sqrt(dx * dx + dy * dy), 1e-9)
                v = 1.0 / r if h == 1.0 else r ** (-h)
                s += v
                if r <= rng:
                    s_near += v
        rr[b] = w_r * s
        rr_s[b] = w_r * s_near
        s = 0.0
        s_near = 0.0
        for i in range(n):
            for j in range(obstacles.shape[1]):
                dx = robots[b, i, 0] - obstacles[b, j, 0]
                dy = robots[b, i, 1] - obstacles[b, j, 1]
                r = max(math.sqrt(dx * dx + dy * dy), 1e-9)
                v = 1.0 / r if h == 1.0 else r ** (-h)
                s += v
                if r <= rng:
                    s_near += v
        ro[b] = w_o * s
        ro_s[b] = w_o * s_near


def _boundary(p, arena: Arena, w_b, h, rng=None):
    if h != 1.0:
        return boundary_potential(p, arena, w_b, h, rng)  # the numpy form, unchanged
    rel = p[..., None, :] - arena.starts
    x = np.sum(rel * arena.dirs, axis=-1)
    d = np.maximum(np.sum(rel * arena.normals, axis=-1), 1e-9)
    w0, w1 = -x, arena.lengths - x
    if rng is not None:
        c = np.sqrt(np.clip(rng**2 - d**2, 0.0, None))
        w0, w1 = np.maximum(w0, -c), np.minimum(w1, c)
    valid = w1 > w0
    w0, w1 = np.where(valid, w0, 0.0), np.where(valid, w1, 0.0)
    return w_b * np.sum(np.where(valid, np.arcsinh(w1 / d) - np.arcsinh(w0 / d), 0.0), axis=-1)


def _potential(robots, obstacles, arena: Arena, pot: PotentialParams, rng: float) -> dict[str, np.ndarray]:
    R = robots.shape[0]
    rr, ro, rr_s, ro_s = (np.empty(R) for _ in range(4))
    _pairs(np.ascontiguousarray(robots), np.ascontiguousarray(obstacles), float(pot.w_robot), float(pot.w_obstacle),
           float(pot.h), float(rng), rr, ro, rr_s, ro_s)
    rb = np.sum(_boundary(robots, arena, pot.w_boundary, pot.h), axis=-1)
    rb_s = np.sum(_boundary(robots, arena, pot.w_boundary, pot.h, rng), axis=-1)
    return {"rr": rr, "ro": ro, "rb": rb, "V": rr + ro + rb, "V_eq5": rr + 0.5 * (ro + rb),
            "V_sensed": rr_s + ro_s + rb_s}


def simulate_all_pairs(cfg: Config, trajectory_hook=None):
    """(collisions (R,), events (E, 4), potential {name: (R, S)}) of runs 0..R-1."""
    rp, method = cfg.run, cfg.run.method
    run_ids = np.arange(rp.runs)
    R, n, m, T = len(run_ids), rp.robots, cfg.obstacles.count, rp.steps
    arena = make_arena(cfg.arena)
    rngs = [run_rngs(rp.seed, int(r)) for r in run_ids]
    rng_obs, rng_rob, rng_resp = ([g[k] for g in rngs] for k in ("obstacles", "robots", "respawn"))
    traj = batch_trajectories(list(rng_obs), m, T, cfg.obstacles, cfg.obstacle_speed, arena)
    pos = np.stack([initial_robots(g, n, arena, traj[i, 0], cfg.spawn) for i, g in enumerate(rng_rob)])
    memory = ObstacleMemory.empty((R, n), m, cfg.prediction) if method == "pred" else None
    nbr_mask = np.empty((R, n, n), dtype=bool)
    sensed = np.empty((R, n, m), dtype=bool)
    collisions = np.zeros(R, dtype=np.int64)
    events = []
    samples = []
    rc = cfg.robot.collision_radius
    samples.append(_potential(pos, traj[:, 0], arena, cfg.potential, cfg.robot.sensing_range))
    if trajectory_hook:
        trajectory_hook(0, pos, traj[:, 0])
    for t in range(T):
        obs = traj[:, t]
        _sense(pos, np.ascontiguousarray(obs), cfg.robot.sensing_range**2, nbr_mask, sensed)
        if memory is not None:
            memory.update(sensed, np.broadcast_to(obs[:, None], (R, n, m, 2)), float(t), cfg.prediction)
            opos, otime, ocount = memory.records(float(t), cfg.prediction, sensed)
        else:
            opos = np.broadcast_to(obs[:, None, :, None, :], (R, n, m, 1, 2)) if m else np.zeros((R, n, m, 1, 2))
            otime = np.full((R, n, m, 1), float(t))
            ocount = sensed.astype(np.int64)
        perc = Perception(pos, np.asarray(float(t)), pos[:, None, :, :], nbr_mask, opos, otime, ocount)
        new = arena.project_inside(pos + displacement(velocity(perc, cfg, method), cfg, method))
        if m:
            dmin = swept_min_distance(pos[:, :, None, :], new[:, :, None, :],
                                      obs[:, None, :, :], traj[:, t + 1][:, None, :, :])
            hit_robot = (dmin < rc).any(axis=-1)
            for r, i in zip(*np.nonzero(hit_robot), strict=True):
                events.append((int(run_ids[r]), t + 1, int(i), int(np.argmin(dmin[r, i]))))
                collisions[r] += 1
                new[r, i] = respawn_point(rng_resp[r], arena, traj[r, t + 1], cfg.spawn)
            if memory is not None and hit_robot.any():
                memory.reset(hit_robot)
        pos = new
        if (t + 1) % rp.metric_every == 0:
            samples.append(_potential(pos, traj[:, t + 1], arena, cfg.potential, cfg.robot.sensing_range))
        if trajectory_hook:
            trajectory_hook(t + 1, pos, traj[:, t + 1])
    potential = {k: np.stack([s[k] for s in samples], axis=-1) for k in samples[0]}
    return collisions, np.array(events, dtype=np.int64).reshape(-1, 4), potential

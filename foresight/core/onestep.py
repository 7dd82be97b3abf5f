"""One robot's decision as compiled calls: the agent's fast path for naive and pred.

An agent decides for one robot per tick. Through the shape-polymorphic laws
(foresight.core.control) that is a chain of some fifty numpy calls on arrays of a few
elements, and their per-call overhead was most of an agent's CPU per tick. These kernels do
the same arithmetic for one robot, in the same order, calling the same inner kernels
(foresight.core.kernels), so the results are bit for bit those of the generic path (and so
of the batch simulator): `tests/agent/test_robot_compiled.py` checks it against
agent.robot's generic path on random scenes, and the fleet = batch equivalence test runs
through it.

- `update_memory`: ObstacleMemory.update for leading shape ().
- `select_one`: ObstacleMemory.records / select_records for leading shape ().
- `gather_one`: the neighbours within range, sorted by id, from the flat lists of a view.
- `move_one`: velocity (naive or pred) + displacement + position, and whether the new
  position is close enough to a wall that Arena.project_inside may move it (the caller
  then applies it: the rare case keeps the generic code).
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np

from .geometry import GAUSS_LEGENDRE, make_arena
from .kernels import boundary_force_kernel, trace_force_kernel
from .params import Config
from .prediction import horizon

__all__ = ["COMPILED_METHODS", "PROJECT_SLACK", "gather_one", "law_args", "move_one", "select_one", "update_memory"]

COMPILED_METHODS = frozenset({"naive", "pred"})  # the laws move_one computes

_TINY = 1e-12
PROJECT_SLACK = 1e-9  # a point this far beyond project_inside's margin is certainly left alone


def law_args(cfg: Config) -> tuple[Any, ...]:
    """move_one's arguments after the records and `now`, from cfg (run.method naive or pred):
    pred, w_r, w_o, w_b, h, sensing range, the arena's edges, the quadrature, the
    predictor's constants (as prediction.predicted_force derives them), step, saturate,
    project_inside's margin."""
    pot, pr, arena = cfg.potential, cfg.prediction, make_arena(cfg.arena)
    t_exp = int(horizon(pr, np.array(0.0))) if pr.scaling == "exp" else 0
    return (cfg.run.method == "pred", float(pot.w_robot), float(pot.w_obstacle), float(pot.w_boundary), float(pot.h),
            float(cfg.robot.sensing_range), arena.starts, arena.dirs, arena.normals, arena.lengths, *GAUSS_LEGENDRE,
            float(pr.eta), 3.0 * pr.eta**2, pr.scaling == "poly", float(pr.tau_factor), int(pr.tau_max), t_exp,
            float(pr.alpha ** (1.0 / pr.exp_time_unit)), float(cfg.robot.step), cfg.robot.speed_mode == "saturate", 1e-6)


@numba.njit(cache=True)
def update_memory(pos, time, count, sensed, obs, now, max_age):
    """ObstacleMemory.update for one robot, in place: pos (M,B,2), time (M,B), count (M,)
    int64, sensed (M,) bool, obs (M,2), now: time of the sample, max_age = record_max_age *
    record_spacing (steps)."""
    m, b = time.shape
    for j in range(m):
        if (now - time[j, 0]) > max_age:
            count[j] = 0
    for j in range(m):
        if sensed[j]:
            for k in range(b - 1, 0, -1):
                pos[j, k, 0] = pos[j, k - 1, 0]
                pos[j, k, 1] = pos[j, k - 1, 1]
                time[j, k] = time[j, k - 1]
            pos[j, 0, 0] = obs[j, 0]
            pos[j, 0, 1] = obs[j, 1]
            time[j, 0] = now
            count[j] = min(count[j] + 1, b)


@numba.njit(cache=True)
def select_one(pos, time, count, sensed, spacing, out_pos, out_time, out_count):
    """select_records(pos, time, where(sensed, count, 0), spacing) for one robot, into
    out_pos (M,H,2), out_time (M,H), out_count (M,) with H = min(3, B) when spacing == 1 or
    B <= 3, else 3. argmin's first-minimum rule, and its 0 when every cost is inf, kept."""
    m, b = time.shape
    for j in range(m):
        c = count[j] if sensed[j] else 0
        if spacing == 1 or b <= 3:
            n = min(3, b)
            for k in range(n):
                out_pos[j, k, 0] = pos[j, k, 0]
                out_pos[j, k, 1] = pos[j, k, 1]
                out_time[j, k] = time[j, k]
            out_count[j] = min(c, n)
            continue
        t0 = time[j, 0]
        last1 = max(c - 2, 1)
        i1 = 0
        best = np.inf
        for k in range(b):
            if k < c and 1 <= k <= last1:
                cost = abs(time[j, k] - (t0 - spacing))
                if cost < best:
                    best = cost
                    i1 = k
        i2 = 0
        best = np.inf
        for k in range(b):
            if k < c and k > i1:
                cost = abs(time[j, k] - (t0 - 2 * spacing))
                if cost < best:
                    best = cost
                    i2 = k
        for slot, k in enumerate((0, i1, i2)):
            out_pos[j, slot, 0] = pos[j, k, 0]
            out_pos[j, slot, 1] = pos[j, k, 1]
            out_time[j, slot] = time[j, k]
        out_count[j] = min(c, 3)


@numba.njit(cache=True, inline="always")
def _repel_sum(px, py, q, rows, h, e):
    """repulsion_kernel's sum for one robot at (px, py) over q[rows[j]] (rows: the points
    that count, in order; coincident ones skipped), before its h * w factor."""
    fx = 0.0
    fy = 0.0
    for j in rows:
        dx = px - q[j, 0]
        dy = py - q[j, 1]
        r2 = dx * dx + dy * dy
        if r2 > _TINY:
            if h == 1.0:
                c = 1.0 / (r2 * math.sqrt(r2))
            else:
                c = r2**e
            fx += c * dx
            fy += c * dy
    return fx, fy


@numba.njit(cache=True)
def move_one(px, py, nbr, opos, otime, ocount, now, pred, w_r, w_o, w_b, h, rng,
             starts, dirs, normals, lengths, gx, gw,
             eta, rho_den, poly, tau_factor, tau_max, tau_exp, alpha_step,
             step, saturate, margin):
    """The naive (pred False) or predictive law for one robot at (px, py), then its step.

    nbr (K,2): the robots within range, sorted by id; opos (M,H,2), otime (M,H),
    ocount (M,): the obstacle records (count 0: not sensed). Returns (x, y, near): the
    position before Arena.project_inside, and whether that may move it (then the caller
    applies it). The order of every sum is that of foresight.core.control's laws.
    """
    e = -(h + 2.0) / 2.0
    # point_repulsion of the neighbours (repulsion_kernel, every one masked in)
    fx, fy = _repel_sum(px, py, nbr, np.arange(nbr.shape[0]), h, e)
    p = np.empty((1, 2))
    p[0, 0] = px
    p[0, 1] = py
    b = np.empty((1, 2))
    boundary_force_kernel(p, starts, dirs, normals, lengths, w_b, h, rng, gx, gw, b)
    vx = h * w_r * fx + b[0, 0]
    vy = h * w_r * fy + b[0, 1]
    m = ocount.shape[0]
    if pred:
        rows = np.nonzero(ocount >= 1)[0]
        keep = rows.size
        if keep > 0:
            pp = np.empty((keep, 2))
            now_rows = np.empty(keep)
            for k in range(keep):
                pp[k, 0] = px
                pp[k, 1] = py
                now_rows[k] = now
            res = np.empty((keep, 2))
            trace_force_kernel(pp, opos[rows], otime[rows], ocount[rows], now_rows, eta, rho_den, poly,
                               tau_factor, tau_max, tau_exp, alpha_step, w_o, h, res)
            # fo.sum(axis=-2) over all M rows, the unsensed ones zero, in row order
            sx = 0.0
            sy = 0.0
            k = 0
            for j in range(m):
                if ocount[j] >= 1:
                    sx += res[k, 0]
                    sy += res[k, 1]
                    k += 1
                else:
                    sx += 0.0
                    sy += 0.0
            vx = vx + sx
            vy = vy + sy
    else:
        # point_repulsion of the obstacles where they are now (newest record), masked by count
        fx, fy = _repel_sum(px, py, opos[:, 0, :], np.nonzero(ocount >= 1)[0], h, e)
        vx = vx + h * w_o * fx
        vy = vy + h * w_o * fy
    # displacement: constant speed `step` along v, or min(|v|, step) when saturating
    n = math.sqrt(vx * vx + vy * vy)
    if n > _TINY:
        scale = step / n
        if saturate:
            scale = min(1.0, scale)
        x = px + vx * scale
        y = py + vy * scale
    else:
        x = px + 0.0
        y = py + 0.0
    near = False
    for k in range(starts.shape[0]):
        d = (x - starts[k, 0]) * normals[k, 0] + (y - starts[k, 1]) * normals[k, 1]
        if d < margin + PROJECT_SLACK:
            near = True
    return x, y, near


@numba.njit(cache=True)
def gather_one(px, py, me, ids, xy, sensing2):
    """Agent.robot.perceive_flat's neighbour set: the robots of the flat lists (ids (N,),
    xy (2N,)) within range of (px, py) (dx*dx + dy*dy <= sensing2, as the batch's sense
    kernel), robot `me` left out, sorted by id. Returns (ids (K,), positions (K,2))."""
    n = ids.shape[0]
    keep = np.zeros(n, dtype=np.bool_)
    k = 0
    for i in range(n):
        dx = px - xy[2 * i]
        dy = py - xy[2 * i + 1]
        if dx * dx + dy * dy <= sensing2 and ids[i] != me:
            keep[i] = True
            k += 1
    sel = np.nonzero(keep)[0]
    order = sel[np.argsort(ids[sel], kind="mergesort")]
    out_ids = np.empty(k, dtype=np.int64)
    out = np.empty((k, 2))
    for j in range(k):
        i = order[j]
        out_ids[j] = ids[i]
        out[j, 0] = xy[2 * i]
        out[j, 1] = xy[2 * i + 1]
    return out_ids, out

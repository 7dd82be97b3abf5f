"""The three control laws, pure and shape-polymorphic: velocity(perception, cfg) -> (..., 2).

- naive (Howard et al. 2002): Eq. (6) restricted to what is sensed, Eq. (14) with the
  obstacles at their current positions.
- pred (the paper): Eq. (14) with the obstacle term from the predicted trace, Eq. (15).
- voro (Cortes et al. 2004): towards the centroid of the r-limited Voronoi cell, Eq. (2).
- safe (not in the paper): pred's field plus an evasive layer, see foresight.core.safety.

A step is two-phase: the caller computes every robot's velocity from one snapshot, then
moves all robots with `displacement`.
"""

from __future__ import annotations

import math

import numpy as np

from .geometry import Arena, boundary_force, make_arena
from .kernels import as_flat, repulsion_kernel, spread
from .params import Config
from .perception import Perception
from .prediction import predicted_force
from .safety import layer
from .voronoi import voronoi_cells

__all__ = [
    "bound_velocity",
    "displacement",
    "naive_velocity",
    "point_repulsion",
    "predictive_velocity",
    "safe_velocity",
    "velocity",
    "voronoi_velocity",
]

_TINY = 1e-12


def point_repulsion(p: np.ndarray, q: np.ndarray, mask: np.ndarray, w: float, h: float) -> np.ndarray:
    """sum_j h w (p - q_j) / |p - q_j|^(h+2) over the masked q_j (Eq. 4 / 6).

    p: (..., 2), q: (..., K, 2), mask: (..., K) -> (..., 2); leading shapes broadcast.
    Coincident points are skipped (a robot does not repel itself).
    """
    p, q, mask = np.asarray(p, dtype=float), np.asarray(q, dtype=float), np.asarray(mask, dtype=bool)
    lead = np.broadcast_shapes(p.shape[:-1], q.shape[:-2], mask.shape[:-1])
    k = q.shape[-2]
    out = np.zeros((math.prod(lead), 2))
    if k:
        # q keeps its own (smaller) leading shape, e.g. one set of robots shared by every
        # robot of a run: each output row is mapped to its q row instead of copying q.
        q_lead = q.shape[:-2]
        qi = spread(np.arange(math.prod(q_lead), dtype=np.int64).reshape(q_lead), lead).ravel()
        repulsion_kernel(as_flat(spread(p, (*lead, 2)), 1), as_flat(q, 2), np.ascontiguousarray(qi),
                         np.ascontiguousarray(spread(mask, (*lead, k)).reshape(-1, k)),
                         float(w), float(h), out)
    return out.reshape(*lead, 2)


def _static_terms(perc: Perception, cfg: Config, arena: Arena) -> np.ndarray:
    pot = cfg.potential
    f = point_repulsion(perc.pos, perc.nbr_pos, perc.nbr_mask, pot.w_robot, pot.h)
    f = f + boundary_force(perc.pos, arena, pot.w_boundary, pot.h, cfg.robot.sensing_range)
    return f


def naive_velocity(perc: Perception, cfg: Config) -> np.ndarray:
    """Naiv (Howard et al. 2002): Eq. (14) without prediction: the sensed robots, the sensed
    boundary and the sensed obstacles where they are now repel (Eq. 6). (..., 2)."""
    arena = make_arena(cfg.arena)
    pot = cfg.potential
    f = _static_terms(perc, cfg, arena)
    return f + point_repulsion(perc.pos, perc.obs_now, perc.obs_mask, pot.w_obstacle, pot.h)


def predictive_velocity(perc: Perception, cfg: Config) -> np.ndarray:
    """The paper's law: Eq. (14), each sensed obstacle's term averaged over its predicted
    trace (Eq. 7, 15). (..., 2)."""
    arena = make_arena(cfg.arena)
    pot = cfg.potential
    f = _static_terms(perc, cfg, arena)
    if perc.obs_pos.shape[-3] == 0 or not perc.obs_mask.any():
        return f
    # rows without records (most pairs: out of range) are neither fitted nor summed
    fo = predicted_force(perc.pos[..., None, :], perc.obs_pos, perc.obs_time, perc.obs_count,
                         perc.now[..., None], pot.w_obstacle, pot.h, cfg.prediction)
    return f + fo.sum(axis=-2)


def voronoi_velocity(perc: Perception, cfg: Config) -> np.ndarray:
    """Lloyd direction: centroid of the r-limited cell minus own position."""
    arena = make_arena(cfg.arena)
    lead = perc.pos.shape[:-1]
    nbr = np.broadcast_to(perc.nbr_pos, (*lead, *perc.nbr_pos.shape[-2:]))
    gens = np.concatenate([nbr, perc.obs_now], axis=-2)
    gmask = np.concatenate([perc.nbr_mask, perc.obs_mask], axis=-1)
    centroid, _ = voronoi_cells(perc.pos, gens, gmask, arena.vertices, cfg.robot.sensing_range)
    return centroid - perc.pos


def safe_velocity(perc: Perception, cfg: Config) -> np.ndarray:
    """pred's field with the evasive layer over the robot's own predicted traces (foresight.core.safety)."""
    v = predictive_velocity(perc, cfg)
    return layer(perc, cfg, v, displacement(v, cfg, "pred"))


def bound_velocity(perc: Perception, cfg: Config, future: np.ndarray) -> np.ndarray:
    """The same layer fed the obstacles' true positions `future` (..., M, H+1, 2) at t = 0..H
    (only the batch simulator knows them); only the sensed ones count."""
    v = predictive_velocity(perc, cfg)
    return layer(perc, cfg, v, displacement(v, cfg, "pred"), future)


_LAWS = {"naive": naive_velocity, "pred": predictive_velocity, "voro": voronoi_velocity}


def velocity(perc: Perception, cfg: Config, method: str | None = None) -> np.ndarray:
    """The control velocity (..., 2) of `method` (default cfg.run.method): naive, pred, voro
    or safe. Raises ValueError for bound (it needs the true future: `bound_velocity`) or an
    unknown method."""
    method = method or cfg.run.method
    if method == "safe":
        return safe_velocity(perc, cfg)
    if method == "bound":
        raise ValueError('method "bound" needs the true future: foresight.core.control.bound_velocity (batch only)')
    try:
        law = _LAWS[method]
    except KeyError:
        raise ValueError(f"unknown method {method!r}; known: {sorted(_LAWS)}") from None
    return law(perc, cfg)


def displacement(v: np.ndarray, cfg: Config, method: str | None = None) -> np.ndarray:
    """One step's move from the control velocity (..., 2).

    Potential laws: robots have one constant speed (paper, Sec. IV-A), so "constant" moves
    `step` along v; "saturate" moves min(|v|, step). Voronoi never overshoots its centroid
    (v is the vector to it), so it moves min(|v|, step) in both modes.
    """
    method = method or cfg.run.method
    s = cfg.robot.step
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    safe = np.where(n > _TINY, n, 1.0)
    if method == "voro" or cfg.robot.speed_mode == "saturate":
        scale = np.minimum(1.0, s / safe)
    else:
        scale = s / safe
    return np.where(n > _TINY, v * scale, 0.0)

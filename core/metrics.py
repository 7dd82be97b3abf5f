"""The paper's two measures: collisions (judged along the whole step) and the potential V.

Potential. Eq. (5) puts 1/2 in front of every term, which counts each robot pair once but
also halves the obstacle and boundary terms; Eq. (6) is the gradient of the potential
without that halving. We report V = sum_{i<j} w/r^h + sum_{i,o} w_o/r^h + sum_i V_{i;3}
(the potential whose gradient is Eq. 6), over the full arena (not only the sensed part),
and keep the three components so the literal Eq. (5) (rr + (ro + rb)/2) can be formed.
The paper does not say whether its V is full range or sensing-limited; V_sensed is the
sensing-limited variant (every term within the sensing range of the robot).
"""

from __future__ import annotations

import numpy as np

from .geometry import Arena, boundary_potential
from .kernels import as_flat, pair_potential_kernel
from .params import PotentialParams

__all__ = ["potential_terms", "swept_min_distance"]


def swept_min_distance(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray) -> np.ndarray:
    """Closest approach of two points moving linearly from a0->a1 and b0->b1 over one step.

    Both move at once, so the relative position is linear in t in [0, 1]; this catches an
    obstacle that passes through a robot between two samples (no tunnelling), and unlike a
    segment-to-segment distance it does not count paths that cross at different times.
    Shapes broadcast; (..., 2) -> (...).
    """
    r0 = a0 - b0
    dr = (a1 - a0) - (b1 - b0)
    dd = np.sum(dr * dr, axis=-1)
    t = np.where(dd > 0, -np.sum(r0 * dr, axis=-1) / np.where(dd > 0, dd, 1.0), 0.0)
    t = np.clip(t, 0.0, 1.0)
    closest = r0 + t[..., None] * dr
    return np.sqrt(np.sum(closest * closest, axis=-1))


def potential_terms(robots: np.ndarray, obstacles: np.ndarray, arena: Arena,
                    pot: PotentialParams, sensing_range: float) -> dict[str, np.ndarray]:
    """Components of V for positions robots (..., n, 2) and obstacles (..., m, 2).

    Returns {"rr", "ro", "rb", "V", "V_eq5", "V_sensed"}, each (...). V is full range;
    V_sensed keeps only what a robot senses (pairs and boundary within `sensing_range`):
    the truncated potential the potential laws actually descend.
    """
    lead = robots.shape[:-2]
    rob = as_flat(robots, 2)
    obs = as_flat(obstacles, 2)
    flat = [np.empty(len(rob)) for _ in range(4)]  # rr, ro, rr_s, ro_s per robot set
    pair_potential_kernel(rob, obs, float(pot.w_robot), float(pot.w_obstacle), float(pot.h),
                          float(sensing_range), *flat)
    rr, ro, rr_s, ro_s = (a.reshape(lead) for a in flat)
    rb = np.sum(boundary_potential(robots, arena, pot.w_boundary, pot.h), axis=-1)
    rb_s = np.sum(boundary_potential(robots, arena, pot.w_boundary, pot.h, sensing_range), axis=-1)
    return {"rr": rr, "ro": ro, "rb": rb, "V": rr + ro + rb, "V_eq5": rr + 0.5 * (ro + rb),
            "V_sensed": rr_s + ro_s + rb_s}

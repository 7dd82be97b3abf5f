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

import math

import numba
import numpy as np

from .geometry import Arena, boundary_potential
from .grid import near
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


@numba.njit(cache=True)
def _near_sum(p, q, offsets, idx, w, h, rng, upper, out):  # type: ignore[no-untyped-def]  # a numba kernel
    """out[b] = w sum 1/r^h over the pairs (i, j) of the CSR lists with r <= rng (and j > i
    if `upper`), r = max(|p_i - q_j|, 1e-9): in (i, j) order, as the all-pairs loop of
    kernels.pair_potential_kernel summed them."""
    n = p.shape[1]
    for b in range(p.shape[0]):
        s = 0.0
        for i in range(n):
            row = b * n + i
            for u in range(offsets[row], offsets[row + 1]):
                j = idx[u]
                if upper and j <= i:
                    continue
                dx = p[b, i, 0] - q[b, j, 0]
                dy = p[b, i, 1] - q[b, j, 1]
                r = max(math.sqrt(dx * dx + dy * dy), 1e-9)
                if r <= rng:
                    s += 1.0 / r if h == 1.0 else r ** (-h)
        out[b] = w * s


def potential_terms(robots: np.ndarray, obstacles: np.ndarray, arena: Arena,
                    pot: PotentialParams, sensing_range: float, full: bool = True) -> dict[str, np.ndarray]:
    """Components of V for positions robots (..., n, 2) and obstacles (..., m, 2).

    Returns {"rr", "ro", "rb", "V", "V_eq5", "V_sensed"}, each (...). V is full range;
    V_sensed keeps only what a robot senses (pairs and boundary within `sensing_range`):
    the truncated potential the potential laws actually descend. V_sensed costs time
    linear in n (cell lists); the full-range rr and ro need every pair, so `full=False`
    skips them (rr, ro, V and V_eq5 are then NaN).
    """
    lead = robots.shape[:-2]
    rob = as_flat(robots, 2)
    obs = as_flat(obstacles, 2)
    sums = np.full((4, len(rob)), np.nan)  # rr, ro (full range), rr_s, ro_s (sensed)
    w_r, w_o, h, rng = float(pot.w_robot), float(pot.w_obstacle), float(pot.h), float(sensing_range)
    if full:
        pair_potential_kernel(rob, obs, w_r, w_o, h, sums[0], sums[1])
    # pairs within the range padded a little (sqrt may round a squared distance just
    # above rng^2 down to rng); the exact test is the kernel's r <= rng
    pad = rng * (1 + 1e-9) + 1e-9
    offsets, idx = near(rob, rob, pad, exclude_self=True)
    _near_sum(rob, rob, offsets, idx, w_r, h, rng, True, sums[2])
    offsets, idx = near(rob, obs, pad)
    _near_sum(rob, obs, offsets, idx, w_o, h, rng, False, sums[3])
    rr, ro, rr_s, ro_s = (a.reshape(lead) for a in sums)
    rb = np.sum(boundary_potential(robots, arena, pot.w_boundary, pot.h), axis=-1)
    rb_s = np.sum(boundary_potential(robots, arena, pot.w_boundary, pot.h, sensing_range), axis=-1)
    return {"rr": rr, "ro": ro, "rb": rb, "V": rr + ro + rb, "V_eq5": rr + 0.5 * (ro + rb),
            "V_sensed": rr_s + ro_s + rb_s}

"""Initial placement, and the respawn of a collided robot "at a random corner far from all
of the obstacles" (Sec. IV-A).

Reading of "far": a corner qualifies when every obstacle is farther than
`respawn_clearance` (default: the sensing range, so the new robot does not start inside
an obstacle's reach); among qualifying corners one is drawn uniformly; if none qualifies,
the corner farthest from its nearest obstacle is taken. A small disk jitter keeps two
respawns at one corner from coinciding (the repulsion is singular there).
"""

from __future__ import annotations

import numpy as np

from .geometry import Arena
from .params import SpawnParams

__all__ = ["corner_clearance", "initial_robots", "respawn_point"]

_CHUNK = 2048  # candidates per block of the clearance test: bounded memory, same numbers


def initial_robots(rng: np.random.Generator, n: int, arena: Arena, obstacles: np.ndarray,
                   params: SpawnParams) -> np.ndarray:
    """n uniform points in the arena, each at least init_clearance from every obstacle."""
    out = np.empty((0, 2))
    while out.shape[0] < n:
        cand = arena.sample_uniform(rng, (2 * n + 8,), margin=0.1)
        if obstacles.shape[0]:
            d = np.concatenate([np.linalg.norm(cand[k:k + _CHUNK, None, :] - obstacles[None], axis=-1).min(axis=1)
                                for k in range(0, len(cand), _CHUNK)])
            cand = cand[d >= params.init_clearance]
        out = np.concatenate([out, cand])
    return out[:n]


def corner_clearance(arena: Arena, obstacles: np.ndarray, params: SpawnParams) -> np.ndarray:
    """Distance from each respawn corner to its nearest obstacle (V,), for obstacles (m, 2),
    m >= 1. Every respawn at one moment shares it: compute it once per step, not per robot."""
    corners = arena.corners(params.corner_inset)
    return np.linalg.norm(corners[:, None, :] - obstacles[None], axis=-1).min(axis=1)


def respawn_point(rng: np.random.Generator, arena: Arena, obstacles: np.ndarray,
                  params: SpawnParams, clearance: np.ndarray | None = None) -> np.ndarray:
    """One respawn position (2,) given the obstacles' positions (m, 2) at that moment
    (`clearance`: their `corner_clearance`, if already known).

    Always draws exactly three uniforms, so the respawn stream stays aligned across methods.
    """
    corners = arena.corners(params.corner_inset)
    u = rng.random(3)
    if obstacles.shape[0]:
        dmin = corner_clearance(arena, obstacles, params) if clearance is None else clearance
        ok = np.nonzero(dmin > params.respawn_clearance)[0]
        k = ok[int(u[0] * len(ok))] if len(ok) else int(np.argmax(dmin))
    else:
        k = int(u[0] * len(corners))
    ang = 2 * np.pi * u[1]
    rad = params.corner_jitter * np.sqrt(u[2])
    p = corners[k] + rad * np.array([np.cos(ang), np.sin(ang)])
    return arena.project_inside(p, margin=0.05)

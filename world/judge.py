"""The move judge, pure: may a robot go from its last pose to the one it sent?

Nothing a robot sends is trusted (issue 9): a move is valid when it is finite, inside the
arena and at most `steps` robot steps from the robot's last pose. An honest robot's move is
`arena.project_inside(p + displacement(...))` (orchestrator/sim/batch.py, agent/): the
displacement is at most `step` long and the projection pushes a point that left the octagon
back to 1e-6 inside along the edge normals, which can only shorten the move (the last pose
is inside) up to float rounding; so `inside` is checked with a small negative margin and
the length with a relative and an absolute epsilon, far below anything a robot could gain.
"""

from __future__ import annotations

import math

import numpy as np

from foresight.core.geometry import Arena

__all__ = ["INSIDE_TOL", "STEP_TOL", "judge_move"]

STEP_TOL = 1e-9  # relative and absolute slack on the step length (float rounding)
INSIDE_TOL = 1e-9  # how far outside the polygon's edge lines a pose may be (rounding)


_EDGES: dict[int, tuple[Arena, tuple[tuple[float, float, float, float], ...]]] = {}


def _edges(arena: Arena) -> tuple[tuple[float, float, float, float], ...]:
    """(start x, start y, inward normal x, y) per edge as floats, per arena (kept with it:
    its id stays its own)."""
    hit = _EDGES.get(id(arena))
    if hit is None or hit[0] is not arena:
        if len(_EDGES) > 64:
            _EDGES.clear()
        edges = tuple(zip(arena.starts[:, 0].tolist(), arena.starts[:, 1].tolist(), arena.normals[:, 0].tolist(),
                          arena.normals[:, 1].tolist(), strict=True))
        hit = _EDGES[id(arena)] = (arena, edges)
    return hit[1]


def judge_move(last: np.ndarray, new, step: float, arena: Arena, steps: int = 1) -> str | None:
    """None if going last -> new is a move an honest robot can make in `steps` steps of
    length `step`; else why not ("not finite", "outside the arena", "too far").

    A pose as the wire decodes it (a list of two floats) is judged in plain floats: the
    world judges every pose of a realtime fleet (1,600 a second at N = 160), and numpy's
    per-call cost on two numbers was most of it. The arithmetic is Arena.edge_distances'
    and the same comparisons (a NaN distance is outside, as numpy's min makes it), so the
    verdicts are the array path's; anything else takes the array path."""
    if type(new) in (list, tuple) and len(new) == 2 and type(new[0]) is float and type(new[1]) is float:
        x, y = new
        if not (math.isfinite(x) and math.isfinite(y)):
            return "not finite"
        for sx, sy, nx, ny in _edges(arena):
            if not (x - sx) * nx + (y - sy) * ny >= -INSIDE_TOL:
                return "outside the arena"
        lx, ly = (float(v) for v in last)
        limit = step * steps
        if math.hypot(x - lx, y - ly) > limit * (1.0 + STEP_TOL) + STEP_TOL:
            return "too far"
        return None
    try:
        p = np.asarray(new, dtype=float).reshape(2)
    except (TypeError, ValueError):
        return "not a position"
    if not np.isfinite(p).all():
        return "not finite"
    if not bool(arena.inside(p, -INSIDE_TOL)):
        return "outside the arena"
    limit = step * steps
    if math.hypot(*(p - last).tolist()) > limit * (1.0 + STEP_TOL) + STEP_TOL:
        return "too far"
    return None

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


def judge_move(last: np.ndarray, new, step: float, arena: Arena, steps: int = 1) -> str | None:
    """None if going last -> new is a move an honest robot can make in `steps` steps of
    length `step`; else why not ("not finite", "outside the arena", "too far")."""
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

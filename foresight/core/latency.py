"""Acting on old data at the present (not in the paper; issue 10, part 2).

What a robot senses is already old when it decides: in the batch simulator by the
`[delay]` steps, in a realtime fleet by the network and the loops. With `delay.compensate`
the obstacles' predicted traces are evaluated at the decision time (the controller's
"now" is the present, the records keep their sample times), and each neighbour's pose is
moved forward to the present by `extrapolate`. One function for the batch simulator and
the realtime agent, so both compensate alike.
"""

from __future__ import annotations

import numpy as np

__all__ = ["extrapolate"]


def extrapolate(pos: np.ndarray, prev: np.ndarray, dt: np.ndarray | float, age: np.ndarray | float,
                step: float) -> np.ndarray:
    """Poses moved forward by their last displacement rate times their age.

    pos, prev (..., 2): the newest and the previous sample of each pose; dt (...) or scalar:
    the steps between them (> 0; where it is not, the pose is not moved); age (...) or
    scalar: steps from the newest sample to the present. The rate is capped at `step` per
    step (a robot moves at most that far; a respawn between the samples is a jump, not a
    velocity).
    """
    dt = np.asarray(dt, dtype=float)
    ok = dt > 0
    v = (pos - prev) / np.where(ok, dt, 1.0)[..., None]
    v = np.where(ok[..., None], v, 0.0)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    v = np.where(n > step, v * (step / np.where(n > 0, n, 1.0)), v)
    return pos + np.asarray(age, dtype=float)[..., None] * v

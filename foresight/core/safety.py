"""An evasive layer over the predicted traces (not in the paper): methods "safe" and "bound".

The paper's field (Eq. 14-15) keeps its job, coverage. Each step the robot also checks the
straight path it is about to take against every sensed obstacle's trace over the next
`horizon` steps: the clearance of a direction is the least swept distance (robot and
obstacle both moving linearly within each step, as collisions are judged) between the
robot going at its constant speed along it and the obstacle following its trace. The
field's own direction is tried first; if its clearance is below `margin`, sampled headings
ever farther from it are tried, and the first that keeps the margin wins; if none does,
the one with the largest clearance (max-min).

- "safe": the trace is the robot's own estimate from its records (foresight.core.traces): static
  with one record, constant velocity with two, the parabola or the model's circle with
  three (`SafetyParams.records`, `.trace`). Decentralized: only what this robot senses.
- "bound": the same layer fed the obstacles' true future positions (only the batch
  simulator knows them), for the obstacles sensed now: what perfect prediction would give.

Shapes: any leading shape (...) of robots, as for the other laws; t in steps.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .geometry import make_arena
from .kernels import spread
from .params import Config, SafetyParams
from .perception import Perception
from .traces import predicted_future

__all__ = ["evade", "heading_offsets", "layer"]

_TINY = 1e-12


def heading_offsets(headings: int) -> np.ndarray:
    """(K,) angles from the field's direction, in the order they are tried: 0, then
    +1, -1, +2, -2, ... times 2 pi / K (the opposite direction once, last)."""
    j = np.arange(headings)
    a = 2.0 * np.pi * j / headings
    a = np.where(a > np.pi + 1e-12, a - 2.0 * np.pi, a)
    order = sorted(range(headings), key=lambda k: (round(abs(float(a[k])), 12), float(a[k]) < 0))
    return np.ascontiguousarray(a[order])


@numba.njit(cache=True, inline="always")
def _clearance(px, py, dx, dy, fut, g, mask, i, stop, growth, w0, w1):
    """Least swept distance of the path p + k d (k = 0..H) from the masked obstacles'
    future fut[g, j, 0..H], less growth * k in step k (the prediction's error grows with
    time) and less obstacle j's own uncertainty w0[i, j] + w1[i, j] k (`stale_spread`; zero
    unless `first_sight` or `age_growth`); returns early once it is below `stop`."""
    m = fut.shape[1]
    h = fut.shape[2] - 1
    best = math.inf
    for j in range(m):
        if not mask[i, j]:
            continue
        for k in range(h):
            # relative position robot - obstacle at the start of step k, and its change
            rx = px + k * dx - fut[g, j, k, 0]
            ry = py + k * dy - fut[g, j, k, 1]
            ex = dx - (fut[g, j, k + 1, 0] - fut[g, j, k, 0])
            ey = dy - (fut[g, j, k + 1, 1] - fut[g, j, k, 1])
            ee = ex * ex + ey * ey
            s = 0.0
            if ee > 0.0:
                s = -(rx * ex + ry * ey) / ee
                s = min(max(s, 0.0), 1.0)
            cx = rx + s * ex
            cy = ry + s * ey
            c = math.sqrt(cx * cx + cy * cy) - growth * k - (w0[i, j] + w1[i, j] * k)
            if c < best:
                best = c
                if best < stop:
                    return best
    return best


@numba.njit(cache=True)
def evade_kernel(p, d_field, fut, gi, mask, step, margin, growth, w0, w1, offsets, out, keep, clear):
    """Per row i: p (N,2) robot, d_field (N,2) the field's move this step, fut (G,M,H+1,2)
    obstacle positions at t = 0..H with row i using fut[gi[i]], mask (N,M) sensed, w0, w1
    (N,M) each pair's own added uncertainty (w0 + w1 k in step k).
    Writes out (N,2) the chosen move, keep (N,) whether it is the field's own, clear (N,)
    its predicted clearance (inf: nothing sensed)."""
    n = p.shape[0]
    for i in range(n):
        g = gi[i]
        px = p[i, 0]
        py = p[i, 1]
        fx = d_field[i, 0]
        fy = d_field[i, 1]
        c0 = _clearance(px, py, fx, fy, fut, g, mask, i, -math.inf, growth, w0, w1)
        out[i, 0] = fx
        out[i, 1] = fy
        keep[i] = True
        clear[i] = c0
        if c0 >= margin:
            continue
        keep[i] = False
        theta = math.atan2(fy, fx) if fx * fx + fy * fy > _TINY else 0.0
        best = c0
        for k in range(1, offsets.shape[0]):
            a = theta + offsets[k]
            dx = step * math.cos(a)
            dy = step * math.sin(a)
            c = _clearance(px, py, dx, dy, fut, g, mask, i, min(margin, best), growth, w0, w1)
            if c >= margin or c > best:
                best = c
                out[i, 0] = dx
                out[i, 1] = dy
                clear[i] = c
                if c >= margin:
                    break


def evade(p: np.ndarray, d_field: np.ndarray, fut: np.ndarray, mask: np.ndarray, step: float,
          params: SafetyParams, spread_now: np.ndarray | None = None, spread_rate: np.ndarray | None = None
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The layer on a batch. p, d_field: (..., 2); fut: (..., M, H+1, 2) obstacle positions
    at t = 0..H (leading dims may be 1 to share one future, e.g. a run's true one);
    mask: (..., M); spread_now, spread_rate (..., M): how far each obstacle may be from its
    predicted position now and how fast that grows per step (default 0). Returns the move
    (..., 2), keep (...) (the field's move was kept) and the predicted clearance (...)."""
    lead = p.shape[:-1]
    m, h1 = fut.shape[-3], fut.shape[-2]
    n = math.prod(lead)
    f_lead = fut.shape[:-3]
    fut_rows = np.ascontiguousarray(fut.reshape(-1, m, h1, 2), dtype=np.float64)
    gi = spread(np.arange(math.prod(f_lead), dtype=np.int64).reshape(f_lead), lead).ravel()
    out = np.empty((n, 2))
    keep = np.empty(n, dtype=np.bool_)
    clear = np.empty(n)
    w0, w1 = (np.zeros((n, m)) if w is None else np.ascontiguousarray(spread(w, (*lead, m)).reshape(n, m),
                                                                     dtype=np.float64)
              for w in (spread_now, spread_rate))
    evade_kernel(np.ascontiguousarray(p.reshape(n, 2), dtype=np.float64),
                 np.ascontiguousarray(d_field.reshape(n, 2), dtype=np.float64), fut_rows,
                 np.ascontiguousarray(gi), np.ascontiguousarray(spread(mask, (*lead, m)).reshape(n, m)),
                 float(step), float(params.margin), float(params.margin_growth), w0, w1,
                 heading_offsets(params.headings), out, keep, clear)
    return out.reshape(*lead, 2), keep.reshape(lead), clear.reshape(lead)


def layer(perc: Perception, cfg: Config, v: np.ndarray, d: np.ndarray, fut: np.ndarray | None = None
          ) -> np.ndarray:
    """The field's velocity v (..., 2) (its move this step: d) with the evasive layer over
    the obstacles' futures fut (..., M, H+1, 2) or (..., M, Q, H+1, 2) (several per
    obstacle: all must clear); fut None: the robot's own prediction (foresight.core.traces).
    Where the field's own move keeps the margin, v itself is returned."""
    if perc.obs_pos.shape[-3] == 0 or not perc.obs_mask.any():
        return v
    fut_is_own = fut is None
    if fut is None:
        fut = predicted_future(perc, cfg.safety, cfg.obstacles.turn_radius_min, make_arena(cfg.arena))
    mask = perc.obs_mask
    w0 = w1 = None
    if fut_is_own and (cfg.safety.first_sight == "disc" or cfg.safety.age_growth > 0):
        w0, w1 = stale_spread(perc, cfg)
    if fut.ndim == mask.ndim + 3:  # several futures per obstacle (the envelope)
        q = fut.shape[-3]
        fut = fut.reshape(*fut.shape[:-4], fut.shape[-4] * q, *fut.shape[-2:])
        mask = np.repeat(mask, q, axis=-1)
        w0, w1 = (None if w is None else np.repeat(w, q, axis=-1) for w in (w0, w1))
    move, keep, _ = evade(perc.pos, d, fut, mask, cfg.robot.step, cfg.safety, w0, w1)
    # the field's velocity itself where it was kept: then "safe" moves exactly as "pred"
    return np.where(keep[..., None], v, move)


def stale_spread(perc: Perception, cfg: Config) -> tuple[np.ndarray, np.ndarray]:
    """(spread_now, spread_rate) (..., M): how far each sensed obstacle may be from its
    predicted position now, and how fast that grows per step, from the age a of its newest
    record (perc.now - its time; 0 without delay):

    - `age_growth` g: a trace extrapolated over a steps more is that much less sure: g a;
    - `first_sight = "disc"`: an obstacle known by one record only has no heading yet; it
      may be anywhere within v (a + k) of that record in step k, v the obstacle model's speed.
    """
    sp = cfg.safety
    age = np.maximum(np.asarray(perc.now, dtype=float)[..., None] - perc.obs_time[..., 0], 0.0)
    w0 = np.where(perc.obs_mask, sp.age_growth * age, 0.0)
    w1 = np.zeros_like(w0)
    if sp.first_sight == "disc":
        v = cfg.obstacles.speed_ratio * cfg.robot.step
        once = (perc.obs_count == 1) & perc.obs_mask
        w0 = np.where(once, v * age, w0)
        w1 = np.where(once, v, w1)
    return w0, w1


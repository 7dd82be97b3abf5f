"""Obstacle futures for the evasive layer (foresight.core.safety): where each sensed obstacle will be
at t = 0..H steps from now, from this robot's own records.

- "parabola": the paper's trace (foresight.core.prediction.fit_trace, Sec. III), sampled.
- "circle": the obstacle model's own motion (foresight.core.obstacles: constant speed, straight or on
  a circle of radius >= turn_radius_min). Three records give the turn rate (the angle
  between the two chords over half the time they span) and the speed; a turn tighter than
  the model allows (a reflection at a wall between the records) falls back to a straight
  line along the newest chord. Exact for the model between episode changes, where the
  parabola, extrapolated over a few steps of a tight circle, runs far off it.

Both use 1 record: static; 2: constant velocity. With `reflect`, predicted positions that
leave the arena are mirrored back across the wall they crossed, as the obstacles are.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .geometry import Arena
from .params import SafetyParams
from .perception import Perception
from .prediction import _rows, fit_trace

__all__ = ["circle_future_kernel", "predicted_future", "reflect_inside"]

_TINY = 1e-12


@numba.njit(cache=True)
def circle_future_kernel(pos, times, count, now, r_min, out):
    """pos (P,3,2) records newest first, times (P,3), count (P,) valid records, now (P,);
    writes out (P,H+1,2): positions at now + k, k = 0..H."""
    h1 = out.shape[1]
    for i in range(pos.shape[0]):
        n = count[i]
        x0 = pos[i, 0, 0]
        y0 = pos[i, 0, 1]
        lag = now[i] - times[i, 0]  # the records' age: evaluate at the present
        if n < 1:
            for k in range(h1):
                out[i, k, 0] = 0.0
                out[i, k, 1] = 0.0
            continue
        vx = 0.0
        vy = 0.0
        om = 0.0
        if n >= 2 and times[i, 0] - times[i, 1] > _TINY:
            dt1 = times[i, 0] - times[i, 1]
            bx = x0 - pos[i, 1, 0]
            by = y0 - pos[i, 1, 1]
            vx = bx / dt1
            vy = by / dt1
            if n >= 3 and times[i, 1] - times[i, 2] > _TINY:
                ax = pos[i, 1, 0] - pos[i, 2, 0]
                ay = pos[i, 1, 1] - pos[i, 2, 1]
                phi = math.atan2(ax * by - ay * bx, ax * bx + ay * by)
                w = phi / (0.5 * (times[i, 0] - times[i, 2]))
                speed = math.sqrt(vx * vx + vy * vy)
                # a turn tighter than the model allows (or a reversal): a wall in between
                if abs(w) * r_min <= 1.05 * speed + _TINY and abs(phi) < 0.5 * math.pi:
                    om = w
        if abs(om) < 1e-9:
            for k in range(h1):
                tau = lag + k
                out[i, k, 0] = x0 + vx * tau
                out[i, k, 1] = y0 + vy * tau
            continue
        half = 0.5 * om * (times[i, 0] - times[i, 1])
        chord_speed = math.sqrt(vx * vx + vy * vy)
        v = chord_speed * half / math.sin(half)  # arc speed from the chord
        th = math.atan2(vy, vx) + half  # heading at the newest record
        s0 = math.sin(th)
        c0 = math.cos(th)
        for k in range(h1):
            tau = lag + k
            out[i, k, 0] = x0 + v / om * (math.sin(th + om * tau) - s0)
            out[i, k, 1] = y0 + v / om * (c0 - math.cos(th + om * tau))


@numba.njit(cache=True)
def turn_future_kernel(pos, times, count, now, kappa, out):
    """The model's envelope: for each curvature kappa[q] (1/length; 0 = straight), the
    obstacle turning at that curvature from its newest record on, at its chord speed
    (two records). pos (P,>=2,2), times (P,>=2), count, now (P,) -> out (P,Q,H+1,2);
    with one record, static."""
    h1 = out.shape[2]
    for i in range(pos.shape[0]):
        x0 = pos[i, 0, 0]
        y0 = pos[i, 0, 1]
        lag = now[i] - times[i, 0]
        vx = 0.0
        vy = 0.0
        if count[i] >= 2 and times[i, 0] - times[i, 1] > _TINY:
            dt1 = times[i, 0] - times[i, 1]
            vx = (x0 - pos[i, 1, 0]) / dt1
            vy = (y0 - pos[i, 1, 1]) / dt1
        speed = math.sqrt(vx * vx + vy * vy)
        for q in range(kappa.shape[0]):
            om = kappa[q] * speed
            if abs(om) < 1e-9:
                for k in range(h1):
                    out[i, q, k, 0] = x0 + vx * (lag + k)
                    out[i, q, k, 1] = y0 + vy * (lag + k)
                continue
            # the model turns, then moves: vertices on a circle, the first chord turned by om
            half = 0.5 * om
            v = speed * half / math.sin(half)
            th = math.atan2(vy, vx) + half
            for k in range(h1):
                tau = lag + k
                out[i, q, k, 0] = x0 + v / om * (math.sin(th + om * tau) - math.sin(th))
                out[i, q, k, 1] = y0 + v / om * (math.cos(th) - math.cos(th + om * tau))


def reflect_inside(xy: np.ndarray, arena: Arena) -> np.ndarray:
    """Mirror points (..., 2) outside the convex arena back across the most violated edge
    (up to three times, `Arena.mirror_once`), as foresight.core.obstacles reflects the obstacles."""
    for _ in range(3):
        mirrored = arena.mirror_once(xy)
        if mirrored is None:
            break
        xy = mirrored[0]
    return xy


def predicted_future(perc: Perception, params: SafetyParams, r_min: float, arena: Arena | None = None,
                     now: np.ndarray | None = None) -> np.ndarray:
    """Each obstacle's predicted positions at t = 0..horizon steps after `now` (default
    perc.now): (..., M, H+1, 2), from at most `params.records` records; `arena` given and
    params.reflect: mirrored back inside. With params.envelope (circle trace only):
    (..., M, 4, H+1, 2), the fit and the model's straight and tightest left/right turns."""
    count = np.minimum(perc.obs_count, params.records)
    t_now = np.asarray(perc.now if now is None else now, dtype=float)[..., None]
    h = params.horizon
    if params.trace == "parabola":
        c0, c1, c2 = fit_trace(perc.obs_pos, perc.obs_time, count, t_now)
        t = np.arange(h + 1, dtype=float)[:, None]
        fut = c0[..., None, :] + (c1[..., None, :] + c2[..., None, :] * t) * t
    else:
        pos, times, cnt, nw, lead = _rows(perc.obs_pos[..., :3, :], perc.obs_time[..., :3], count, t_now)
        if pos.shape[1] < 3:  # fewer slots than three: pad (count keeps them unused)
            pad = 3 - pos.shape[1]
            pos = np.concatenate([pos, np.zeros((len(pos), pad, 2))], axis=1)
            times = np.concatenate([times, np.zeros((len(times), pad))], axis=1)
        out = np.empty((len(pos), h + 1, 2))
        circle_future_kernel(np.ascontiguousarray(pos), np.ascontiguousarray(times), cnt, nw, float(r_min), out)
        fut = out.reshape(*lead, h + 1, 2)
        if params.envelope:  # (..., M, 1 + Q, H+1, 2): the fit first, then the turns
            kappa = np.array([0.0, 1.0 / r_min, -1.0 / r_min])
            env = np.empty((len(pos), len(kappa), h + 1, 2))
            turn_future_kernel(np.ascontiguousarray(pos), np.ascontiguousarray(times), cnt, nw, kappa, env)
            fut = np.concatenate([fut[..., None, :, :], env.reshape(*lead, len(kappa), h + 1, 2)], axis=-3)
    if params.reflect and arena is not None:
        fut = reflect_inside(fut, arena)
    return fut

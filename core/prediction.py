"""Trace prediction (Sec. III, Fig. 3) and the time-scaled obstacle repulsion (Eq. 7-15).

The paper's parabola (vertex p(-1), axis orthogonal to the chord p(-2)p(0)) is, for
records equally spaced in time on a constant-speed path, the quadratic (constant
acceleration) extrapolation through the three timed records. We use that Lagrange form
with the records' real times, so non-successive and irregular records need nothing special.

Time t is in simulation steps throughout; t = 0 is "now".
"""

from __future__ import annotations

import math

import numpy as np

from .kernels import predicted_kernel
from .params import PredictionParams

__all__ = [
    "fit_trace",
    "horizon",
    "predicted_repulsion",
    "scaling_weights",
]

_TINY = 1e-12


def fit_trace(pos: np.ndarray, times: np.ndarray, count: np.ndarray, now) -> tuple[np.ndarray, ...]:
    """Coefficients of p(t) = c0 + c1 t + c2 t^2 (t relative to `now`) through the records.

    pos: (..., H, 2) records, newest first; times: (..., H) their times (steps);
    count: (..., ) how many leading records are valid (H >= 3 uses the first three).
    Fallbacks: 2 records -> straight line (constant velocity); 1 -> static; 0 -> zeros.
    Records with coincident times count as one. Returns (c0, c1, c2), each (..., 2).
    """
    pos = np.asarray(pos, dtype=float)
    times = np.asarray(times, dtype=float)
    count = np.asarray(count)
    slots = np.arange(times.shape[-1])
    tau = np.where(slots < count[..., None], times - np.asarray(now, dtype=float)[..., None], 0.0)
    p0, p1 = pos[..., 0, :], pos[..., 1, :]
    t0, t1 = tau[..., 0], tau[..., 1]
    d01 = t1 - t0
    has2 = (count >= 2) & (np.abs(d01) > _TINY)
    f01 = np.where(has2[..., None], (p1 - p0) / np.where(has2, d01, 1.0)[..., None], 0.0)
    if pos.shape[-2] >= 3:
        p2, t2 = pos[..., 2, :], tau[..., 2]
        d12, d02 = t2 - t1, t2 - t0
        has3 = has2 & (count >= 3) & (np.abs(d12) > _TINY) & (np.abs(d02) > _TINY)
        f12 = (p2 - p1) / np.where(has3, d12, 1.0)[..., None]
        f012 = np.where(has3[..., None], (f12 - f01) / np.where(has3, d02, 1.0)[..., None], 0.0)
    else:
        f012 = np.zeros_like(p0)
    # Newton form p0 + f01 (t - t0) + f012 (t - t0)(t - t1), expanded in powers of t
    c2 = f012
    c1 = f01 - f012 * (t0 + t1)[..., None]
    c0 = p0 - f01 * t0[..., None] + f012 * (t0 * t1)[..., None]
    valid = (count >= 1)[..., None]
    return np.where(valid, c0, 0.0), np.where(valid, c1, 0.0), np.where(valid, c2, 0.0)


def horizon(params: PredictionParams, tau0: np.ndarray) -> np.ndarray:
    """The last t of the sum in Eq. (15), per pair (int steps).

    poly: ceil(tau_factor * tau0), where tau0 = eta d / vhat is the inflection point of zeta;
    exp: where alpha^(t/unit) falls below exp_tail. Both capped at tau_max.
    """
    if params.scaling == "poly":
        with np.errstate(over="ignore", invalid="ignore"):
            t = np.ceil(params.tau_factor * np.asarray(tau0, dtype=float))
        t = np.where(np.isfinite(t), t, params.tau_max)
        return np.clip(t, 1, params.tau_max).astype(np.int64)
    t_exp = math.ceil(params.exp_time_unit * math.log(params.exp_tail) / math.log(params.alpha))
    return np.full(np.shape(tau0), min(max(t_exp, 1), params.tau_max), dtype=np.int64)


def scaling_weights(params: PredictionParams, t: np.ndarray, rho: np.ndarray | None = None) -> np.ndarray:
    """zeta(t): poly 1 / (1 + rho t^2) (Eq. 8), exp alpha^(t / exp_time_unit). Broadcasts."""
    t = np.asarray(t, dtype=float)
    if params.scaling == "poly":
        return 1.0 / (1.0 + np.asarray(rho)[..., None] * t**2)
    return params.alpha ** (t / params.exp_time_unit)


def predicted_repulsion(p: np.ndarray, c0: np.ndarray, c1: np.ndarray, c2: np.ndarray,
                        valid: np.ndarray, w: float, h: float,
                        params: PredictionParams) -> np.ndarray:
    """Second term of Eq. (14) in the discrete form (15), one obstacle per row.

    sum_{t=0..tau} zeta(t)/Z * h w (p - p(t)) / |p - p(t)|^(h+2), Z = sum_t zeta(t) (the
    discrete normaliser, so that a static obstacle gives exactly the naive force).
    rho = vhat^2 / (3 eta^2 d^2) (Eq. 12), with d = |p - p(0)| and vhat = |p'(0)|.

    p: (..., 2) observer; c0, c1, c2: (..., 2) trace; valid: (...) which rows to compute.
    Only valid rows are evaluated (the sum is the hot path: most pairs are out of range).
    Returns (..., 2), zero where not valid.
    """
    p, c0, c1, c2 = (np.asarray(a, dtype=float) for a in (p, c0, c1, c2))
    shape = np.broadcast_shapes(p.shape, c0.shape, c1.shape, c2.shape)
    flat = (-1, 2)
    valid = np.broadcast_to(valid, shape[:-1]).reshape(-1)
    out = np.zeros((valid.size, 2))
    idx = np.nonzero(valid)[0]
    if idx.size == 0:
        return out.reshape(shape)
    pv = np.broadcast_to(p, shape).reshape(flat)[idx]
    a0, a1, a2 = (np.broadcast_to(c, shape).reshape(flat)[idx] for c in (c0, c1, c2))

    d = np.linalg.norm(pv - a0, axis=-1)
    vhat = np.linalg.norm(a1, axis=-1)
    with np.errstate(divide="ignore"):
        tau0 = params.eta * d / vhat
    rho = vhat**2 / (3.0 * params.eta**2 * np.maximum(d, _TINY) ** 2)
    tau = horizon(params, tau0)
    res = np.empty((len(d), 2))
    predicted_kernel(np.ascontiguousarray(pv), np.ascontiguousarray(a0), np.ascontiguousarray(a1),
                     np.ascontiguousarray(a2), rho, tau, params.scaling == "poly",
                     params.alpha ** (1.0 / params.exp_time_unit), float(w), float(h), res)
    out[idx] = res
    return out.reshape(shape)

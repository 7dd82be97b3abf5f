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
from numpy.typing import ArrayLike

from .kernels import fit_kernel, predicted_kernel, spread, trace_force_kernel
from .params import PredictionParams

__all__ = [
    "fit_trace",
    "horizon",
    "predicted_force",
    "predicted_repulsion",
    "scaling_weights",
    "trace_scaling",
]

_TINY = 1e-12


def fit_trace(pos: np.ndarray, times: np.ndarray, count: np.ndarray, now: ArrayLike) -> tuple[np.ndarray, ...]:
    """Coefficients of p(t) = c0 + c1 t + c2 t^2 (t relative to `now`) through the records.

    pos: (..., H, 2) records, newest first; times: (..., H) their times (steps);
    count: (..., ) how many leading records are valid (H >= 3 uses the first three).
    Fallbacks: 2 records -> straight line (constant velocity); 1 -> static; 0 -> zeros.
    Records with coincident times count as one. Returns (c0, c1, c2), each (..., 2).
    The Newton form p0 + f01 (t - t0) + f012 (t - t0)(t - t1), expanded in powers of t,
    is evaluated per row by `kernels.fit_kernel`.
    """
    pos, times, count, now, lead = _rows(pos, times, count, now)
    out = np.empty((now.size, 6))
    fit_kernel(pos, times, count, now, out)
    out = out.reshape(*lead, 3, 2)
    return out[..., 0, :], out[..., 1, :], out[..., 2, :]


def _rows(pos: ArrayLike, times: ArrayLike, count: ArrayLike, now: ArrayLike, more_lead: tuple[int, ...] = ()
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, tuple[int, ...]]:
    """Flat contiguous rows (P, H, 2), (P, H), (P,), (P,) of broadcast inputs, and the lead
    shape (broadcast with `more_lead` too)."""
    pos = np.asarray(pos, dtype=float)
    times = np.asarray(times, dtype=float)
    h = times.shape[-1]
    if h < 1 or pos.shape[-2:] != (h, 2):
        raise ValueError(f"records: pos {pos.shape} and times {times.shape} must be (..., H, 2) and (..., H)")
    lead = np.broadcast_shapes(pos.shape[:-2], times.shape[:-1], np.shape(count), np.shape(now), more_lead)
    pos = np.ascontiguousarray(spread(pos, (*lead, h, 2)).reshape(-1, h, 2))
    times = np.ascontiguousarray(spread(times, (*lead, h)).reshape(-1, h))
    count = np.ascontiguousarray(np.minimum(spread(np.asarray(count), lead), h).reshape(-1), dtype=np.int64)
    now = np.ascontiguousarray(spread(np.asarray(now, dtype=float), lead).reshape(-1))
    return pos, times, count, now, lead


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

    tau, rho = trace_scaling(pv, a0, a1, params)
    res = np.empty((len(tau), 2))
    predicted_kernel(np.ascontiguousarray(pv), np.ascontiguousarray(a0), np.ascontiguousarray(a1),
                     np.ascontiguousarray(a2), rho, tau, params.scaling == "poly",
                     params.alpha ** (1.0 / params.exp_time_unit), float(w), float(h), res)
    out[idx] = res
    return out.reshape(shape)


def trace_scaling(p: np.ndarray, c0: np.ndarray, c1: np.ndarray,
                  params: PredictionParams) -> tuple[np.ndarray, np.ndarray]:
    """Horizon tau (int steps) and the poly scaling's rho of each (observer, trace) row:
    d = |p - p(0)|, vhat = |p'(0)|, tau0 = eta d / vhat (Eq. 12), rho = vhat^2 / (3 eta^2 d^2).
    p, c0, c1: (P, 2). (`kernels.trace_force_kernel` derives the same inline, tested equal.)"""
    d = np.linalg.norm(p - c0, axis=-1)
    vhat = np.linalg.norm(c1, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):  # static obstacle: inf, or nan at d = 0
        tau0 = params.eta * d / vhat
    rho = vhat**2 / (3.0 * params.eta**2 * np.maximum(d, _TINY) ** 2)
    return horizon(params, tau0), rho


def predicted_force(p: np.ndarray, pos: np.ndarray, times: np.ndarray, count: np.ndarray, now: ArrayLike,
                    w: float, h: float, params: PredictionParams) -> np.ndarray:
    """`predicted_repulsion` of the trace `fit_trace` gives, one obstacle per row, in one
    compiled pass (`kernels.trace_force_kernel`; bit-identical to the composition, tested).

    p: (..., 2) observer; pos, times, count, now: the records as for `fit_trace`.
    Rows with no record give zero. Returns (..., 2).
    """
    p = np.asarray(p, dtype=float)
    pos, times, count, now, lead = _rows(pos, times, count, now, p.shape[:-1])
    p = np.ascontiguousarray(spread(p, (*lead, 2)).reshape(-1, 2))
    out = np.zeros((p.shape[0], 2))
    keep = np.nonzero(count >= 1)[0]
    if keep.size == 0:
        return out.reshape(*lead, 2)
    t_exp = int(horizon(params, np.array(0.0))) if params.scaling == "exp" else 0
    res = np.empty((keep.size, 2))
    trace_force_kernel(np.ascontiguousarray(p[keep]), np.ascontiguousarray(pos[keep]),
                       np.ascontiguousarray(times[keep]), np.ascontiguousarray(count[keep]),
                       np.ascontiguousarray(now[keep]), params.eta, 3.0 * params.eta**2,
                       params.scaling == "poly", params.tau_factor, params.tau_max, t_exp,
                       params.alpha ** (1.0 / params.exp_time_unit), float(w), float(h), res)
    out[keep] = res
    return out.reshape(*lead, 2)

"""Compiled inner loops (numba) behind the pure functions of control, prediction, geometry.

Why numba: the hot sums are ragged (each robot senses a different set, each obstacle pair
has its own horizon), so numpy has to materialise large padded temporaries; a plain loop
compiled once is 10-50x faster and allocates nothing. Every kernel takes flat, contiguous
float64 arrays; the public wrappers handle shapes, broadcasting and validation.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["boundary_force_kernel", "fit_kernel", "predicted_kernel", "repulsion_kernel", "trace_force_kernel"]

_TINY = 1e-12


@numba.njit(cache=True)
def repulsion_kernel(p, q, qi, mask, w, h, out):
    """out[i] = sum_j mask[i,j] h w (p_i - q[qi[i],j]) / |...|^(h+2).

    p (N,2), q (G,K,2) with row i using q[qi[i]] (G = N, or one shared set per run),
    mask (N,K)."""
    n, k = mask.shape
    e = -(h + 2.0) / 2.0
    for i in range(n):
        fx = 0.0
        fy = 0.0
        px = p[i, 0]
        py = p[i, 1]
        g = qi[i]
        for j in range(k):
            if mask[i, j]:
                dx = px - q[g, j, 0]
                dy = py - q[g, j, 1]
                r2 = dx * dx + dy * dy
                if r2 > _TINY:
                    if h == 1.0:
                        c = 1.0 / (r2 * math.sqrt(r2))
                    else:
                        c = r2**e
                    fx += c * dx
                    fy += c * dy
        out[i, 0] = h * w * fx
        out[i, 1] = h * w * fy


@numba.njit(cache=True, inline="always")
def _predicted_row(px, py, c0x, c0y, c1x, c1y, c2x, c2y, rho, tau, poly, alpha_step, w, h):
    """One row of Eq. (15); see `predicted_kernel`. Returns the force (fx, fy)."""
    e = -(h + 2.0) / 2.0
    fx = 0.0
    fy = 0.0
    z_sum = 0.0
    z = 1.0
    for t in range(tau + 1):
        ft = float(t)
        if poly:
            z = 1.0 / (1.0 + rho * ft * ft)
        elif t > 0:
            z *= alpha_step
        dx = px - (c0x + (c1x + c2x * ft) * ft)
        dy = py - (c0y + (c1y + c2y * ft) * ft)
        r2 = dx * dx + dy * dy
        if r2 < _TINY:
            r2 = _TINY
        if h == 1.0:
            c = z / (r2 * math.sqrt(r2))
        else:
            c = z * r2**e
        fx += c * dx
        fy += c * dy
        z_sum += z
    return h * w * fx / z_sum, h * w * fy / z_sum


@numba.njit(cache=True)
def predicted_kernel(p, c0, c1, c2, rho, tau, poly, alpha_step, w, h, out):
    """Discrete Eq. (15) per row: sum_{t<=tau} zeta(t)/Z h w (p - p(t)) / |p - p(t)|^(h+2).

    p(t) = c0 + c1 t + c2 t^2; zeta = 1/(1 + rho t^2) if poly else alpha_step^t;
    Z = sum_{t<=tau} zeta(t). Rows (P,), all arrays contiguous.
    """
    for i in range(p.shape[0]):
        out[i, 0], out[i, 1] = _predicted_row(p[i, 0], p[i, 1], c0[i, 0], c0[i, 1], c1[i, 0], c1[i, 1],
                                              c2[i, 0], c2[i, 1], rho[i], tau[i], poly, alpha_step, w, h)


@numba.njit(cache=True, inline="always")
def _fit_row(pos, times, count, now, i, c):
    """Newton form of the parabola through row i's records (see prediction.fit_trace);
    writes c[0..5] = c0x, c0y, c1x, c1y, c2x, c2y. Operation order as in the numpy form it
    replaced, so results are bit-identical to it (tested)."""
    n = count[i]
    if n < 1:
        for k in range(6):
            c[k] = 0.0
        return
    nw = now[i]
    t0 = times[i, 0] - nw
    t1 = times[i, 1] - nw if n > 1 else 0.0
    f01x = 0.0
    f01y = 0.0
    has2 = n >= 2 and abs(t1 - t0) > _TINY
    if has2:
        d01 = t1 - t0
        f01x = (pos[i, 1, 0] - pos[i, 0, 0]) / d01
        f01y = (pos[i, 1, 1] - pos[i, 0, 1]) / d01
    f012x = 0.0
    f012y = 0.0
    if times.shape[1] >= 3 and has2 and n >= 3:
        t2 = times[i, 2] - nw
        d12 = t2 - t1
        d02 = t2 - t0
        if abs(d12) > _TINY and abs(d02) > _TINY:
            f012x = ((pos[i, 2, 0] - pos[i, 1, 0]) / d12 - f01x) / d02
            f012y = ((pos[i, 2, 1] - pos[i, 1, 1]) / d12 - f01y) / d02
    c[0] = pos[i, 0, 0] - f01x * t0 + f012x * (t0 * t1)
    c[1] = pos[i, 0, 1] - f01y * t0 + f012y * (t0 * t1)
    c[2] = f01x - f012x * (t0 + t1)
    c[3] = f01y - f012y * (t0 + t1)
    c[4] = f012x
    c[5] = f012y


@numba.njit(cache=True)
def fit_kernel(pos, times, count, now, out):
    """`_fit_row` for every row: pos (P,H,2), times (P,H), count (P,), now (P,) -> out (P,6)."""
    for i in range(pos.shape[0]):
        _fit_row(pos, times, count, now, i, out[i])


@numba.njit(cache=True, error_model="numpy")
def trace_force_kernel(p, pos, times, count, now, eta, rho_den, poly, tau_factor, tau_max, tau_exp,
                       alpha_step, w, h, out):
    """Fit (`_fit_row`), horizon and Eq. (15) (`_predicted_row`) per row in one pass: the
    predictive controller's obstacle term without numpy temporaries (a lone agent calls
    it with one or two rows, where numpy's per-call overhead was most of the cost).

    d = |p - p(0)|, vhat = |p'(0)|, tau0 = eta d / vhat; rho = vhat^2 / (rho_den max(d, tiny)^2)
    with rho_den = 3 eta^2; tau = ceil(tau_factor tau0) clipped to 1..tau_max (poly; not
    finite -> tau_max) or tau_exp (exp), as prediction.horizon. error_model numpy: a static
    obstacle's tau0 is inf (or nan), not an exception.
    """
    c = np.empty(6)
    for i in range(p.shape[0]):
        _fit_row(pos, times, count, now, i, c)
        dx = p[i, 0] - c[0]
        dy = p[i, 1] - c[1]
        d = math.sqrt(dx * dx + dy * dy)
        vhat = math.sqrt(c[2] * c[2] + c[3] * c[3])
        tau0 = eta * d / vhat
        dm = max(d, _TINY)
        rho = vhat * vhat / (rho_den * (dm * dm))
        if poly:
            x = tau_factor * tau0
            if not x <= tau_max:  # beyond the cap, inf or nan
                tau = tau_max
            else:
                tau = max(math.ceil(x), 1)
        else:
            tau = tau_exp
        out[i, 0], out[i, 1] = _predicted_row(p[i, 0], p[i, 1], c[0], c[1], c[2], c[3], c[4], c[5],
                                              rho, tau, poly, alpha_step, w, h)


@numba.njit(cache=True)
def _cos_pow_integral(h, th0, th1, gx, gw):
    mid = 0.5 * (th0 + th1)
    half = 0.5 * (th1 - th0)
    s = 0.0
    for k in range(gx.shape[0]):
        s += gw[k] * math.cos(mid + half * gx[k]) ** h
    return half * s


@numba.njit(cache=True)
def boundary_force_kernel(p, starts, dirs, normals, lengths, w_b, h, rng, gx, gw, out):
    """Line integral of h w_b (p - s) / |p - s|^(h+2) over the edges, within `rng` of p
    (rng <= 0: the whole boundary). Closed form for h = 1, Gauss-Legendre in the angle
    otherwise. p (N,2); edge arrays (E,2)/(E,)."""
    for i in range(p.shape[0]):
        fx = 0.0
        fy = 0.0
        for e in range(starts.shape[0]):
            rx = p[i, 0] - starts[e, 0]
            ry = p[i, 1] - starts[e, 1]
            x = rx * dirs[e, 0] + ry * dirs[e, 1]
            d = rx * normals[e, 0] + ry * normals[e, 1]
            if d < 1e-9:
                d = 1e-9
            w0 = -x
            w1 = lengths[e] - x
            if rng > 0.0:
                if d >= rng:
                    continue
                c = math.sqrt(rng * rng - d * d)
                if w0 < -c:
                    w0 = -c
                if w1 > c:
                    w1 = c
            if w1 <= w0:
                continue
            r0 = math.sqrt(w0 * w0 + d * d)
            r1 = math.sqrt(w1 * w1 + d * d)
            if h == 1.0:
                along = 1.0 / r1 - 1.0 / r0
                normal = (w1 / r1 - w0 / r0) / d
            else:
                along = r1 ** (-h) - r0 ** (-h)
                normal = h * d ** (-h) * _cos_pow_integral(h, math.atan2(w0, d), math.atan2(w1, d), gx, gw)
            fx += along * dirs[e, 0] + normal * normals[e, 0]
            fy += along * dirs[e, 1] + normal * normals[e, 1]
        out[i, 0] = w_b * fx
        out[i, 1] = w_b * fy


def spread(a: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """np.broadcast_to, skipped when the shape already fits (it costs ~10 us a call, and a
    lone agent's controller broadcasts a dozen tiny arrays per step)."""
    return a if a.shape == shape else np.broadcast_to(a, shape)


def as_flat(a: np.ndarray, tail: int) -> np.ndarray:
    """Contiguous float64 view/copy with the leading dims flattened, keeping `tail` dims."""
    a = np.asarray(a, dtype=np.float64)
    lead = math.prod(a.shape[: a.ndim - tail]) if a.ndim > tail else 1
    return np.ascontiguousarray(a.reshape(lead, *a.shape[a.ndim - tail:]))


def warm_up() -> None:
    """Compile (or load from cache) every kernel with tiny inputs."""
    p = np.zeros((1, 2))
    repulsion_kernel(p, np.ones((1, 1, 2)), np.zeros(1, dtype=np.int64), np.ones((1, 1), dtype=np.bool_), 1.0, 1.0,
                     np.zeros((1, 2)))
    predicted_kernel(p, np.ones((1, 2)), p, p, np.zeros(1), np.ones(1, dtype=np.int64), True, 0.5,
                     1.0, 1.0, np.zeros((1, 2)))
    recs = np.zeros((1, 3, 2))
    fit_kernel(recs, np.zeros((1, 3)), np.ones(1, dtype=np.int64), np.zeros(1), np.zeros((1, 6)))
    trace_force_kernel(p, recs, np.zeros((1, 3)), np.ones(1, dtype=np.int64), np.zeros(1), 0.8, 1.92, True,
                       10.0, 200, 0, 0.5, 1.0, 1.0, np.zeros((1, 2)))
    gx, gw = np.polynomial.legendre.leggauss(4)
    e2 = np.array([[1.0, 0.0]])
    boundary_force_kernel(p, np.array([[-1.0, -1.0]]), e2, np.array([[0.0, 1.0]]), np.ones(1), 1.0, 1.0,
                          8.0, gx, gw, np.zeros((1, 2)))


@numba.njit(cache=True)
def pair_potential_kernel(robots, obstacles, w_r, w_o, h, rr, ro):
    """Per run: rr = sum_{i<j} w_r / r_ij^h, ro = sum_{i,o} w_o / r_io^h over all pairs,
    robots (R,n,2), obstacles (R,m,2). Every pair: quadratic in n, which is why it is
    optional (`metrics.potential_terms(full=...)`); the sensed parts use cell lists."""
    for b in range(robots.shape[0]):
        s = 0.0
        n = robots.shape[1]
        for i in range(n):
            for j in range(i + 1, n):
                dx = robots[b, i, 0] - robots[b, j, 0]
                dy = robots[b, i, 1] - robots[b, j, 1]
                r = max(math.sqrt(dx * dx + dy * dy), 1e-9)
                s += 1.0 / r if h == 1.0 else r ** (-h)
        rr[b] = w_r * s
        s = 0.0
        for i in range(n):
            for j in range(obstacles.shape[1]):
                dx = robots[b, i, 0] - obstacles[b, j, 0]
                dy = robots[b, i, 1] - obstacles[b, j, 1]
                r = max(math.sqrt(dx * dx + dy * dy), 1e-9)
                s += 1.0 / r if h == 1.0 else r ** (-h)
        ro[b] = w_o * s

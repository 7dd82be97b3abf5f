"""Arena geometry and the boundary terms of Eq. (3)/(4), as exact line integrals per edge.

All functions take points of shape (..., 2) and broadcast over any leading shape.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .kernels import as_flat, boundary_force_kernel
from .params import ArenaParams

__all__ = [
    "GAUSS_LEGENDRE",
    "Arena",
    "boundary_force",
    "boundary_potential",
    "make_arena",
]

_EPS = 1e-9
# Gauss-Legendre nodes for the cos^h integral when h != 1 (the integrand is smooth on the
# clipped angle range, so 24 nodes are exact to ~1e-12 for the h values anyone uses).
_GL_X, _GL_W = np.polynomial.legendre.leggauss(24)
GAUSS_LEGENDRE = (_GL_X, _GL_W)  # the boundary integral's nodes and weights (h != 1), for compiled callers


@dataclass(frozen=True)
class Arena:
    """A convex polygon with counter-clockwise vertices (V, 2) and per-edge data."""

    vertices: np.ndarray  # (V, 2)
    starts: np.ndarray  # (E, 2) edge start points
    dirs: np.ndarray  # (E, 2) unit edge directions
    lengths: np.ndarray  # (E,)
    normals: np.ndarray  # (E, 2) unit inward normals
    radius: float

    @property
    def area(self) -> float:
        """The polygon's area (shoelace formula), arena units squared."""
        x, y = self.vertices[:, 0], self.vertices[:, 1]
        return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))

    def signed_distance(self, p: np.ndarray) -> np.ndarray:
        """Distance to the nearest edge line, positive inside: (..., 2) -> (...)."""
        return np.min(self.edge_distances(p), axis=-1)

    def edge_distances(self, p: np.ndarray) -> np.ndarray:
        """Signed distance to every edge line, (..., 2) -> (..., E).

        Written elementwise (not as a matmul) so one robot and a batch round identically:
        the distributed runtime must reproduce the batch simulator bit for bit.
        """
        p = np.asarray(p, dtype=float)
        rx = p[..., 0, None] - self.starts[:, 0]
        ry = p[..., 1, None] - self.starts[:, 1]
        return rx * self.normals[:, 0] + ry * self.normals[:, 1]

    def inside(self, p: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Whether each point is at least `margin` inside every edge: (..., 2) -> (...) bool."""
        return self.signed_distance(p) >= margin

    def project_inside(self, p: np.ndarray, margin: float = 1e-6) -> np.ndarray:
        """Push points that left the polygon back to `margin` inside (two passes: corners)."""
        p = np.array(p, dtype=float, copy=True)
        for _ in range(2):
            dist = self.edge_distances(p)
            if not (dist < margin).any():
                break
            push = np.clip(margin - dist, 0.0, None)  # how far each edge wants to push
            p = p + np.stack([np.sum(push * self.normals[:, 0], axis=-1),
                              np.sum(push * self.normals[:, 1], axis=-1)], axis=-1)
        return p

    def mirror_once(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """One pass of reflection off the walls: the points (..., 2) outside mirrored across
        their most violated edge line. Returns (the points, which ones were outside (...),
        the inward normals of their edges (..., 2)), or None when every point is inside."""
        dist = np.sum((p[..., None, :] - self.starts) * self.normals, axis=-1)  # (..., E)
        e = np.argmin(dist, axis=-1)
        dmin = np.take_along_axis(dist, e[..., None], axis=-1)[..., 0]
        out = dmin < 0
        if not out.any():
            return None
        n = self.normals[e]
        return np.where(out[..., None], p - 2.0 * dmin[..., None] * n, p), out, n

    def corners(self, inset: float) -> np.ndarray:
        """The vertices moved `inset` towards the centre: (V, 2)."""
        r = np.linalg.norm(self.vertices, axis=-1, keepdims=True)
        return self.vertices * (1.0 - inset / r)

    def sample_uniform(self, rng: np.random.Generator, shape: tuple[int, ...],
                       margin: float = 0.0) -> np.ndarray:
        """Uniform points inside the polygon (rejection sampling from the bounding square)."""
        n = math.prod(shape) if shape else 1
        out = np.empty((0, 2))
        while out.shape[0] < n:
            cand = rng.uniform(-self.radius, self.radius, size=(2 * n + 16, 2))
            out = np.concatenate([out, cand[self.inside(cand, margin)]])
        return out[:n].reshape(*shape, 2)


@lru_cache(maxsize=16)
def _arena_cached(radius: float, sides: int, rotation_deg: float) -> Arena:
    ang = np.deg2rad(rotation_deg) + 2 * np.pi * np.arange(sides) / sides
    v = radius * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    starts = v
    ends = np.roll(v, -1, axis=0)
    edge = ends - starts
    lengths = np.linalg.norm(edge, axis=-1)
    dirs = edge / lengths[:, None]
    normals = np.stack([-dirs[:, 1], dirs[:, 0]], axis=-1)  # CCW polygon: left normal is inward
    for a in (v, starts, dirs, lengths, normals):
        a.setflags(write=False)
    return Arena(v, starts, dirs, lengths, normals, float(radius))


def make_arena(params: ArenaParams) -> Arena:
    """The regular polygon of `params` (cached: the same Arena object for equal params; read-only arrays)."""
    return _arena_cached(float(params.radius), int(params.sides), float(params.rotation_deg))


def _edge_frames(p: np.ndarray, arena: Arena) -> tuple[np.ndarray, np.ndarray]:
    """Per edge: along-edge foot coordinate x and perpendicular distance d, (..., E)."""
    rel = p[..., None, :] - arena.starts
    x = np.sum(rel * arena.dirs, axis=-1)
    d = np.maximum(np.sum(rel * arena.normals, axis=-1), _EPS)
    return x, d


def _clip_interval(x: np.ndarray, d: np.ndarray, arena: Arena, sensing_range: float | None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Interval [w0, w1] of the edge (w = u - x), cut to the sensing disk when given."""
    w0 = -x
    w1 = arena.lengths - x
    if sensing_range is not None:
        c = np.sqrt(np.clip(sensing_range**2 - d**2, 0.0, None))
        w0 = np.maximum(w0, -c)
        w1 = np.minimum(w1, c)
    valid = w1 > w0
    return np.where(valid, w0, 0.0), np.where(valid, w1, 0.0), valid


def _int_cos_pow(h: float, th0: np.ndarray, th1: np.ndarray) -> np.ndarray:
    """Integral of cos(theta)^h from th0 to th1 (elementwise), Gauss-Legendre."""
    mid = 0.5 * (th0 + th1)
    half = 0.5 * (th1 - th0)
    th = mid[..., None] + half[..., None] * _GL_X
    return half * np.sum(_GL_W * np.cos(th) ** h, axis=-1)


def boundary_force(p: np.ndarray, arena: Arena, w_b: float, h: float = 1.0,
                   sensing_range: float | None = None) -> np.ndarray:
    """Repulsion of the boundary, -dV_{i;3}/dp_i of Eq. (4), as exact line integrals.

    Integrand h * w_b * (p - s) / |p - s|^(h+2) over the edges (the part within
    `sensing_range` of p when given). For an edge with foot coordinate x and distance d,
    with w = u - x, the along-edge part is [r^-h] and the normal part is
    h d^-h * integral cos^h(theta) d theta, theta = atan(w / d): closed form for h = 1.
    p: (..., 2) -> (..., 2).
    """
    p = np.asarray(p, dtype=float)
    out = np.empty((math.prod(p.shape[:-1]), 2))
    boundary_force_kernel(as_flat(p, 1), arena.starts, arena.dirs, arena.normals, arena.lengths,
                          float(w_b), float(h), -1.0 if sensing_range is None else float(sensing_range),
                          _GL_X, _GL_W, out)
    return out.reshape(p.shape)


def boundary_potential(p: np.ndarray, arena: Arena, w_b: float, h: float = 1.0,
                       sensing_range: float | None = None) -> np.ndarray:
    """V_{i;3} of Eq. (3): integral of w_b / |p - s|^h over the boundary. (..., 2) -> (...)."""
    p = np.asarray(p, dtype=float)
    x, d = _edge_frames(p, arena)
    w0, w1, valid = _clip_interval(x, d, arena, sensing_range)
    if h == 1.0:
        val = np.arcsinh(w1 / d) - np.arcsinh(w0 / d)
    else:
        val = d ** (1.0 - h) * _int_cos_pow(h - 2.0, np.arctan2(w0, d), np.arctan2(w1, d))
    return w_b * np.sum(np.where(valid, val, 0.0), axis=-1)

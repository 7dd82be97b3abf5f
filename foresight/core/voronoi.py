"""Exact r-limited Voronoi cells for the Voronoi coverage baseline.

Reference: Cortés, Martínez, Karatas & Bullo, "Coverage control for mobile
sensing networks", IEEE Trans. Robot. Autom. 20(2), 2004, with the r-limited
cells of Cortés, Martínez & Bullo (ESAIM COCV, 2005). Robot i's cell is

    cell_i = {x in A ∩ Disk(p_i, r) : |x - p_i| <= |x - g| for every generator g}

with uniform density, so the Lloyd target is the plain geometric centroid.
Lengths are in the caller's unit (metres in the simulator), areas its square.

The disk is clipped exactly (circular arcs) rather than as a polygon: an n-gon
disk has O(1/n^2) area/centroid errors that depend on its orientation and feed
the controller every step, and making n large enough costs far more than the
closed-form arc terms. Exactness also lets tests compare at round-off level.
"""

import math

import numba
import numpy as np

_COINCIDENT2 = 1e-24  # squared distance below which a generator is p itself
_MIN_AREA = 1e-12


@numba.njit(cache=True)
def _clip(xs, ys, n, gx, gy, gnorm, rmax, d, ox, oy):
    """Clip the convex polygon (xs, ys)[:n] (relative to p) to the half-plane of
    points closer to 0 than to g = (gx, gy). Writes into (ox, oy); returns
    (count, max squared vertex norm), or count -1 when nothing is cut."""
    h = 0.5 * gnorm * gnorm
    # d carries rounding ~eps*|g|*(|x|+|g|); snapping that band to 0 stops
    # near-collinear vertices from creating spurious extra crossings.
    tol = 1e-12 * gnorm * (rmax + gnorm)
    cut = False
    for j in range(n):
        dj = xs[j] * gx + ys[j] * gy - h
        if abs(dj) <= tol:
            dj = 0.0
        d[j] = dj
        if dj > 0.0:
            cut = True
    if not cut:
        return -1, 0.0
    cap = ox.shape[0]
    m = 0
    r2 = 0.0
    for j in range(n):
        k = j + 1 if j + 1 < n else 0
        dj = d[j]
        dk = d[k]
        if dj <= 0.0 and m < cap:
            ox[m] = xs[j]
            oy[m] = ys[j]
            r2 = max(r2, xs[j] * xs[j] + ys[j] * ys[j])
            m += 1
        # Strict sign change only: a vertex exactly on the line is emitted once
        # above, never duplicated as an intersection at t = 0 or 1.
        if ((dj < 0.0 and dk > 0.0) or (dj > 0.0 and dk < 0.0)) and m < cap:
            t = dj / (dj - dk)
            x = xs[j] + t * (xs[k] - xs[j])
            y = ys[j] + t * (ys[k] - ys[j])
            ox[m] = x
            oy[m] = y
            r2 = max(r2, x * x + y * y)
            m += 1
    return m, r2


@numba.njit(cache=True)
def _polygon_disk_moments(xs, ys, n, r):
    """Area and first moment of polygon (xs, ys)[:n] ∩ Disk(0, r).

    Signed fan over edges: each edge (a, b) adds triangle(0, a, b) ∩ disk. The
    edge is split where it crosses the circle; the chord part inside adds a
    triangle, the parts outside add the sector between their endpoint angles.
    Signs make it valid for any simple CCW polygon, whether or not it holds 0.
    """
    r2 = r * r
    k3 = r2 * r / 3.0  # sector moment: int r'^2 (cos, sin) dr' dθ = r^3/3 (dsin, -dcos)
    area = mx = my = 0.0
    for j in range(n):
        k = j + 1 if j + 1 < n else 0
        ax, ay = xs[j], ys[j]
        dx = xs[k] - ax
        dy = ys[k] - ay
        qa = dx * dx + dy * dy
        if qa == 0.0:
            continue
        qb = ax * dx + ay * dy
        disc = qb * qb - qa * (ax * ax + ay * ay - r2)
        t1 = t2 = 1.0
        if disc > 0.0:
            s = math.sqrt(disc)
            t1 = min(max((-qb - s) / qa, 0.0), 1.0)
            t2 = min(max((-qb + s) / qa, 0.0), 1.0)
        # Pieces [0, t1] and [t2, 1] lie outside the circle, [t1, t2] inside.
        for piece in range(3):
            if piece == 0:
                ta, tb = 0.0, t1
            elif piece == 1:
                ta, tb = t1, t2
            else:
                ta, tb = t2, 1.0
            if tb <= ta:
                continue
            ux = ax + ta * dx
            uy = ay + ta * dy
            vx = ax + tb * dx
            vy = ay + tb * dy
            cr = ux * vy - uy * vx
            if piece == 1:
                area += 0.5 * cr
                mx += cr * (ux + vx) / 6.0
                my += cr * (uy + vy) / 6.0
            else:
                dth = math.atan2(cr, ux * vx + uy * vy)
                nu = math.sqrt(ux * ux + uy * uy)
                nv = math.sqrt(vx * vx + vy * vy)
                area += 0.5 * r2 * dth
                mx += k3 * (vy / nv - uy / nu)
                my += k3 * (ux / nu - vx / nv)
    return area, mx, my


@numba.njit(cache=True)
def _voronoi_kernel(p, gens, gmask, arena, radius):
    n_rob = p.shape[0]
    n_gen = gens.shape[1]
    n_ver = arena.shape[0]
    # Each effective clip adds at most one vertex; the slack absorbs rounding.
    cap = 2 * (n_ver + n_gen) + 8
    xs = np.empty(cap)
    ys = np.empty(cap)
    ox = np.empty(cap)
    oy = np.empty(cap)
    d = np.empty(cap)
    gd2 = np.empty(max(n_gen, 1))
    gidx = np.empty(max(n_gen, 1), dtype=np.int64)
    centroid = np.empty((n_rob, 2))
    area_out = np.empty(n_rob)
    r2 = radius * radius
    for i in range(n_rob):
        px, py = p[i, 0], p[i, 1]
        # Work relative to p: the disk is centred at 0 and rounding scales with
        # the cell size, not with the distance from the arena origin.
        rmax2 = 0.0
        for j in range(n_ver):
            xs[j] = arena[j, 0] - px
            ys[j] = arena[j, 1] - py
            rmax2 = max(rmax2, xs[j] * xs[j] + ys[j] * ys[j])
        n = n_ver
        # A bisector lies at |g|/2 from p; beyond the polygon's reach or the
        # disk it cannot change polygon ∩ disk.
        lim = 4.0 * min(r2, rmax2)
        m = 0
        for k in range(n_gen):
            if not gmask[i, k]:
                continue
            gx = gens[i, k, 0] - px
            gy = gens[i, k, 1] - py
            dd = gx * gx + gy * gy
            if dd < _COINCIDENT2 or dd > lim:
                continue
            # Nearest-first (insertion sort, K ~ 20): near bisectors shrink the
            # polygon fastest, so later ones are cheaply skipped or cut-free.
            j = m
            while j > 0 and gd2[j - 1] > dd:
                gd2[j] = gd2[j - 1]
                gidx[j] = gidx[j - 1]
                j -= 1
            gd2[j] = dd
            gidx[j] = k
            m += 1
        for q in range(m):
            dd = gd2[q]
            if dd > 4.0 * min(r2, rmax2):
                break  # sorted, so every later bisector misses too
            k = gidx[q]
            cnt, nr2 = _clip(xs, ys, n, gens[i, k, 0] - px, gens[i, k, 1] - py,
                             math.sqrt(dd), math.sqrt(rmax2), d, ox, oy)
            if cnt < 0:
                continue
            xs, ox = ox, xs
            ys, oy = oy, ys
            n = cnt
            rmax2 = nr2
            if n < 3:
                break
        a = mx = my = 0.0
        if n >= 3:
            if rmax2 <= r2:
                # Polygon inside the disk (also the radius = inf case).
                for j in range(n):
                    k = j + 1 if j + 1 < n else 0
                    cr = xs[j] * ys[k] - ys[j] * xs[k]
                    a += 0.5 * cr
                    mx += cr * (xs[j] + xs[k]) / 6.0
                    my += cr * (ys[j] + ys[k]) / 6.0
            else:
                a, mx, my = _polygon_disk_moments(xs, ys, n, radius)
        if a < _MIN_AREA:
            centroid[i, 0] = px
            centroid[i, 1] = py
            area_out[i] = 0.0
        else:
            centroid[i, 0] = px + mx / a
            centroid[i, 1] = py + my / a
            area_out[i] = a
    return centroid, area_out


def voronoi_cells(p: np.ndarray, gens: np.ndarray, gmask: np.ndarray, arena_vertices: np.ndarray,
                  radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact area and centroid of each robot's r-limited Voronoi cell.

    p: (..., 2) robot positions. gens: (..., K, 2) generator positions (other
    robots and obstacles); valid entries must be finite, masked ones may hold
    anything (NaN included). gmask: (..., K) bool, which generators are valid.
    arena_vertices: (V, 2) convex polygon, CCW, V >= 3. radius: float > 0 (inf
    allowed), the disk radius (sensing range). Same length unit throughout.
    Returns (centroid (..., 2), area (...,)), float64. Leading shape "..." may
    be () or (N,) or (R, N), etc. Where the cell is empty or degenerate
    (area < 1e-12) the centroid is p itself and area is 0.
    Uniform density (Cortés et al. 2004); disk clipped exactly, see module doc.
    """
    p = np.ascontiguousarray(p, dtype=np.float64)
    if p.ndim < 1 or p.shape[-1] != 2:
        raise ValueError(f"p must have shape (..., 2), got {p.shape}")
    lead = p.shape[:-1]
    gens = np.ascontiguousarray(gens, dtype=np.float64)
    if gens.ndim != p.ndim + 1 or gens.shape[:-2] != lead or gens.shape[-1] != 2:
        raise ValueError(f"gens must have shape {(*lead, 'K', 2)}, got {gens.shape}")
    n_gen = gens.shape[-2]
    gmask = np.asarray(gmask)
    if gmask.dtype != np.bool_:
        raise ValueError(f"gmask must be a bool array, got dtype {gmask.dtype}")
    if gmask.shape != (*lead, n_gen):
        raise ValueError(f"gmask must have shape {(*lead, n_gen)}, got {gmask.shape}")
    gmask = np.ascontiguousarray(gmask)
    arena = np.ascontiguousarray(arena_vertices, dtype=np.float64)
    if arena.ndim != 2 or arena.shape[1] != 2 or arena.shape[0] < 3:
        raise ValueError(f"arena_vertices must have shape (V>=3, 2), got {arena.shape}")
    e = np.roll(arena, -1, axis=0) - arena
    turn = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
    if not (np.all(np.isfinite(arena)) and turn.sum() > 0
            and np.all(turn >= -1e-12 * np.abs(turn).max())):
        raise ValueError("arena_vertices must be a finite convex polygon in CCW order")
    if np.ndim(radius) != 0 or not float(radius) > 0.0:
        raise ValueError(f"radius must be a positive scalar, got {radius!r}")
    n = math.prod(lead)
    c, a = _voronoi_kernel(p.reshape(n, 2), gens.reshape(n, n_gen, 2),
                           gmask.reshape(n, n_gen), arena, float(radius))
    return c.reshape((*lead, 2)), a.reshape(lead)

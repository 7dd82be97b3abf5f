"""Cell lists: who is near whom in time linear in the number of points (issue 11).

Every robot senses, is repelled and clips its Voronoi cell only within the sensing range,
so none of that needs all pairs. A uniform grid of cells at least as wide as the query
radius holds every point within the radius of a query in the 3 x 3 cells around it.

Results are bit-identical to the all-pairs loops they replace: the tests are the same
expressions (`dx * dx + dy * dy <= r2`, dx = query - point), and each query's neighbours
come out sorted by index, the order in which the all-pairs loops met (and summed) them.

Arrays are batch-shaped: queries (R, Q, 2) and points (R, P, 2), one grid per run r; the
answer is CSR, offsets (R Q + 1,) into a flat index array (`pad` turns it into (R, Q, K)).
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["gather", "near", "pad", "swept_hits"]

# Cells are this much wider than the radius, so rounding in the cell index and in the
# distance can never put a point within range outside the 3 x 3 block.
_MARGIN = 1e-6


@numba.njit(cache=True)
def _grid(p, size):
    """Cell list of the finite points of p (P, 2): (x0, y0, s, gx, gy, start, order).

    Cell (cx, cy) of a point is floor((x - x0) / s), floor((y - y0) / s); the points of
    cell c = cy * gx + cx are order[start[c]:start[c + 1]], ascending. s = size, doubled
    while the box would need more than 4 P + 64 cells (sparse points in a wide box)."""
    n = p.shape[0]
    x0 = y0 = math.inf
    x1 = y1 = -math.inf
    for i in range(n):
        x, y = p[i, 0], p[i, 1]
        if math.isfinite(x) and math.isfinite(y):
            x0 = min(x0, x)
            x1 = max(x1, x)
            y0 = min(y0, y)
            y1 = max(y1, y)
    if x0 > x1:  # no finite point
        return 0.0, 0.0, size, 1, 1, np.zeros(2, dtype=np.int64), np.empty(0, dtype=np.int64)
    s = size
    while ((x1 - x0) / s + 1.0) * ((y1 - y0) / s + 1.0) > 4.0 * n + 64.0:
        s *= 2.0
    gx = int((x1 - x0) / s) + 1
    gy = int((y1 - y0) / s) + 1
    cell = np.empty(n, dtype=np.int64)
    start = np.zeros(gx * gy + 1, dtype=np.int64)
    for i in range(n):
        x, y = p[i, 0], p[i, 1]
        if math.isfinite(x) and math.isfinite(y):
            cx = min(int((x - x0) / s), gx - 1)
            cy = min(int((y - y0) / s), gy - 1)
            c = cy * gx + cx
            cell[i] = c
            start[c + 1] += 1
        else:
            cell[i] = -1
    for c in range(gx * gy):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(start[gx * gy], dtype=np.int64)
    for i in range(n):  # ascending i: each cell's points stay sorted
        c = cell[i]
        if c >= 0:
            order[fill[c]] = i
            fill[c] += 1
    return x0, y0, s, gx, gy, start, order


@numba.njit(cache=True)
def _sorted_xy(p, order):
    """The points in cell order, (len(order), 2): scanning a cell reads memory in sequence."""
    xy = np.empty((order.shape[0], 2))
    for u in range(order.shape[0]):
        xy[u, 0] = p[order[u], 0]
        xy[u, 1] = p[order[u], 1]
    return xy


@numba.njit(cache=True)
def _max_run(start, gx, gy):
    """The most points in three neighbouring cells of one row: a 3 x 3 block holds at most
    three times that."""
    most = 0
    for cy in range(gy):
        for cx in range(gx):
            a = start[cy * gx + max(cx - 1, 0)]
            e = start[cy * gx + min(cx + 1, gx - 1) + 1]
            most = max(most, e - a)
    return most


@numba.njit(cache=True)
def _sort_small(a, k):
    """Sort a[:k] in place (insertion sort; np.sort beyond a few dozen)."""
    if k > 48:
        a[:k] = np.sort(a[:k])
        return
    for i in range(1, k):
        v = a[i]
        j = i - 1
        while j >= 0 and a[j] > v:
            a[j + 1] = a[j]
            j -= 1
        a[j + 1] = v


@numba.njit(cache=True)
def _grow(a, need):
    if need <= a.shape[0]:
        return a
    b = np.empty(max(need, 2 * a.shape[0]), dtype=a.dtype)
    b[: a.shape[0]] = a
    return b


@numba.njit(cache=True)
def near_kernel(q, p, radius, r2, exclude_self):
    """CSR of, per run b and query i, the points j with dx*dx + dy*dy <= r2 (dx = q - p),
    ascending j, j != i if exclude_self; cells are at least `radius` wide (r2 <= radius^2).
    q (R, Q, 2), p (R, P, 2) -> offsets (R Q + 1,), idx."""
    runs, nq = q.shape[0], q.shape[1]
    offsets = np.zeros(runs * nq + 1, dtype=np.int64)
    idx = np.empty(max(16, 32 * runs * nq), dtype=np.int64)
    size = radius * (1.0 + _MARGIN) + 1e-300
    k = 0
    for b in range(runs):
        x0, y0, s, gx, gy, start, order = _grid(p[b], size)
        xy = _sorted_xy(p[b], order)
        tmp = np.empty(3 * _max_run(start, gx, gy) + 1, dtype=np.int64)
        for i in range(nq):
            qx, qy = q[b, i, 0], q[b, i, 1]
            c = 0
            if math.isfinite(qx) and math.isfinite(qy) and order.shape[0] > 0:
                fx = math.floor((qx - x0) / s)
                fy = math.floor((qy - y0) / s)
                lo, hi = max(fx - 1, 0), min(fx + 1, gx - 1)
                if lo <= hi:
                    for cy in range(max(fy - 1, 0), min(fy + 1, gy - 1) + 1):
                        # the three cells of a row are contiguous in the cell order
                        for u in range(start[cy * gx + lo], start[cy * gx + hi + 1]):
                            dx = qx - xy[u, 0]
                            dy = qy - xy[u, 1]
                            j = order[u]
                            tmp[c] = j  # written always, kept if within range: no branch
                            c += 1 if dx * dx + dy * dy <= r2 and not (exclude_self and j == i) else 0
            _sort_small(tmp, c)
            if k + c > idx.shape[0]:
                idx = _grow(idx, k + c)
            idx[k:k + c] = tmp[:c]
            k += c
            offsets[b * nq + i + 1] = k
    return offsets, idx[:k]


@numba.njit(cache=True)
def pad_kernel(offsets, idx, rows):
    """CSR -> (rows, K) padded with -1, K = the longest row (at least 1)."""
    width = 1
    for r in range(rows):
        width = max(width, offsets[r + 1] - offsets[r])
    out = np.full((rows, width), -1, dtype=np.int64)
    for r in range(rows):
        a = offsets[r]
        for u in range(offsets[r + 1] - a):
            out[r, u] = idx[a + u]
    return out


@numba.njit(cache=True)
def gather_kernel(ids, p, out):
    """out[b, i, u] = p[b, ids[b, i, u]] where ids >= 0, else 0. ids (R, Q, K), p (R, P, 2)."""
    for b in range(ids.shape[0]):
        for i in range(ids.shape[1]):
            for u in range(ids.shape[2]):
                j = ids[b, i, u]
                if j >= 0:
                    out[b, i, u, 0] = p[b, j, 0]
                    out[b, i, u, 1] = p[b, j, 1]
                else:
                    out[b, i, u, 0] = 0.0
                    out[b, i, u, 1] = 0.0


@numba.njit(cache=True)
def swept_kernel(a0, a1, b0, b1, rc):
    """The collision judge over the pairs that can meet: (run, robot, obstacle) of each robot
    whose swept distance (metrics.swept_min_distance, the same arithmetic) to some obstacle
    is < rc, obstacle = the first nearest, in (run, robot) order. A pair can only come
    within rc if its start distance is within rc + the largest robot step + the largest
    obstacle step of that run, so the grid is queried with that radius."""
    runs, n, m = a0.shape[0], a0.shape[1], b0.shape[1]
    hits = np.empty((max(n, 1), 3), dtype=np.int64)
    h = 0
    for b in range(runs):
        if m == 0:
            continue
        step_a = 0.0
        for i in range(n):
            dx = a1[b, i, 0] - a0[b, i, 0]
            dy = a1[b, i, 1] - a0[b, i, 1]
            step_a = max(step_a, math.sqrt(dx * dx + dy * dy))
        step_b = 0.0
        for j in range(m):
            dx = b1[b, j, 0] - b0[b, j, 0]
            dy = b1[b, j, 1] - b0[b, j, 1]
            step_b = max(step_b, math.sqrt(dx * dx + dy * dy))
        reach = (rc + step_a + step_b) * (1.0 + _MARGIN) + 1e-9
        x0, y0, s, gx, gy, start, order = _grid(b0[b], reach)
        xy = _sorted_xy(b0[b], order)
        tmp = np.empty(3 * _max_run(start, gx, gy) + 1, dtype=np.int64)
        for i in range(n):
            ax, ay = a0[b, i, 0], a0[b, i, 1]
            fx = math.floor((ax - x0) / s)
            fy = math.floor((ay - y0) / s)
            lo, hi = max(fx - 1, 0), min(fx + 1, gx - 1)
            c = 0
            if lo <= hi:
                for cy in range(max(fy - 1, 0), min(fy + 1, gy - 1) + 1):
                    for u in range(start[cy * gx + lo], start[cy * gx + hi + 1]):
                        dx = ax - xy[u, 0]
                        dy = ay - xy[u, 1]
                        if dx * dx + dy * dy <= reach * reach:
                            tmp[c] = order[u]
                            c += 1
            _sort_small(tmp, c)
            best = math.inf
            arg = -1
            for u in range(c):
                j = tmp[u]
                r0x = a0[b, i, 0] - b0[b, j, 0]
                r0y = a0[b, i, 1] - b0[b, j, 1]
                drx = (a1[b, i, 0] - a0[b, i, 0]) - (b1[b, j, 0] - b0[b, j, 0])
                dry = (a1[b, i, 1] - a0[b, i, 1]) - (b1[b, j, 1] - b0[b, j, 1])
                dd = drx * drx + dry * dry
                t = -(r0x * drx + r0y * dry) / dd if dd > 0 else 0.0
                t = min(max(t, 0.0), 1.0)
                cx_ = r0x + t * drx
                cy_ = r0y + t * dry
                d = math.sqrt(cx_ * cx_ + cy_ * cy_)
                if d < best:
                    best = d
                    arg = j
            if arg >= 0 and best < rc:
                if h == hits.shape[0]:
                    more = np.empty((2 * h, 3), dtype=np.int64)
                    more[:h] = hits
                    hits = more
                hits[h, 0] = b
                hits[h, 1] = i
                hits[h, 2] = arg
                h += 1
    return hits[:h]


def _runs(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 3 or a.shape[-1] != 2:
        raise ValueError(f"expected points of shape (runs, N, 2), got {a.shape}")
    return np.ascontiguousarray(a)


def near(q: np.ndarray, p: np.ndarray, radius: float, exclude_self: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Per run and query, the points within `radius` (squared distance <= radius**2),
    ascending index: CSR (offsets (R Q + 1,), idx). q (R, Q, 2), p (R, P, 2)."""
    offsets, idx = near_kernel(_runs(q), _runs(p), float(radius), float(radius) ** 2, bool(exclude_self))
    return offsets, idx


def pad(offsets: np.ndarray, idx: np.ndarray, lead: tuple[int, ...]) -> np.ndarray:
    """CSR rows -> (*lead, K) indices padded with -1."""
    out: np.ndarray = pad_kernel(offsets, idx, math.prod(lead))
    return out.reshape(*lead, -1)


def gather(ids: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Positions of padded indices ids (R, Q, K) in p (R, P, 2): (R, Q, K, 2), 0 where -1."""
    out = np.empty((*ids.shape, 2))
    gather_kernel(ids, _runs(p), out)
    return out


def swept_hits(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray, rc: float) -> np.ndarray:
    """Robots a0 -> a1 (R, n, 2) that come closer than rc to an obstacle b0 -> b1 (R, m, 2)
    during the step: (H, 3) int (run, robot, nearest obstacle), in (run, robot) order.
    The same decision as `swept_min_distance(...) < rc` with argmin over all pairs."""
    hits: np.ndarray = swept_kernel(_runs(a0), _runs(a1), _runs(b0), _runs(b1), float(rc))
    return hits

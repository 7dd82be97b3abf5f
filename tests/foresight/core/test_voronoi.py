"""Tests for foresight.core.voronoi: analytic cases, independent cross-checks, API contract."""

import math

import numpy as np
import pytest

from foresight.core.voronoi import voronoi_cells

R_ARENA = 18.0


def octagon(R=R_ARENA):
    ang = np.deg2rad(22.5 + 45.0 * np.arange(8))
    return R * np.stack([np.cos(ang), np.sin(ang)], axis=1)


ARENA = octagon()
NO_GENS = np.zeros((0, 2))
NO_MASK = np.zeros(0, dtype=bool)


def in_octagon(x, R=R_ARENA):
    """Brute-force membership: inside every edge's half-plane (apothem test)."""
    apothem = R * math.cos(math.pi / 8)
    normals = np.deg2rad(45.0 * np.arange(8))
    proj = x[..., 0, None] * np.cos(normals) + x[..., 1, None] * np.sin(normals)
    return np.all(proj <= apothem, axis=-1)


def random_configs(rng, n, k=20, outside=False):
    """Robots in the octagon (or a ring around it), generators near and far,
    some masked, radii from small (disk inside arena) to large (arena-limited)."""
    p = []
    while len(p) < n:
        x = rng.uniform(-24, 24, 2) if outside else rng.uniform(-R_ARENA, R_ARENA, 2)
        if in_octagon(x) != outside:
            p.append(x)
    p = np.array(p)
    radius = rng.uniform(1.0, 14.0, n)
    spread = rng.uniform(1.0, 20.0, (n, 1, 1))
    gens = p[:, None, :] + spread * rng.normal(size=(n, k, 2))
    gmask = rng.random((n, k)) < 0.8
    return p, gens, gmask, radius


def test_no_generators_disk_covers_arena():
    c, a = voronoi_cells(np.array([3.0, -2.0]), NO_GENS, NO_MASK, ARENA, 100.0)
    assert c.shape == (2,) and a.shape == ()
    assert a == pytest.approx(2 * math.sqrt(2) * R_ARENA**2, rel=1e-12)
    np.testing.assert_allclose(c, [0.0, 0.0], atol=1e-10)


def test_infinite_radius_is_polygon_centroid():
    c, a = voronoi_cells(np.array([3.0, -2.0]), NO_GENS, NO_MASK, ARENA, np.inf)
    assert a == pytest.approx(2 * math.sqrt(2) * R_ARENA**2, rel=1e-12)
    np.testing.assert_allclose(c, [0.0, 0.0], atol=1e-10)


def test_no_generators_disk_inside_arena():
    p = np.array([1.5, -4.0])
    c, a = voronoi_cells(p, NO_GENS, NO_MASK, ARENA, 3.0)
    assert a == pytest.approx(math.pi * 9.0, rel=1e-12)
    np.testing.assert_allclose(c, p, atol=1e-9)


def test_two_symmetric_robots_get_half_octagons():
    p = np.array([[5.0, 1.0], [-5.0, -1.0]])
    # Bisector of (5,1),(-5,-1) passes through 0 but is tilted; use a horizontal
    # pair instead for the analytic half-octagon, and check the tilted pair for
    # symmetry only.
    q = np.array([[6.0, 0.0], [-6.0, 0.0]])
    s, co = math.sin(math.pi / 8), math.cos(math.pi / 8)
    # Half octagon x >= 0 = rectangle [0, Rs] x [-Rc, Rc] + trapezoid on [Rs, Rc].
    a_rect, x_rect = 2 * R_ARENA**2 * s * co, R_ARENA * s / 2
    w, h0, h1 = R_ARENA * (co - s), 2 * R_ARENA * co, 2 * R_ARENA * s
    a_trap = w * (h0 + h1) / 2
    x_trap = R_ARENA * s + w * (h0 + 2 * h1) / (3 * (h0 + h1))
    a_half = a_rect + a_trap
    x_half = (a_rect * x_rect + a_trap * x_trap) / a_half
    assert a_half == pytest.approx(math.sqrt(2) * R_ARENA**2, rel=1e-12)
    for pts in (q, p):
        gens = pts[::-1, None, :]
        c, a = voronoi_cells(pts, gens, np.ones((2, 1), bool), ARENA, 1e3)
        assert a[0] == pytest.approx(a_half, rel=1e-12)
        assert a[1] == pytest.approx(a_half, rel=1e-12)
        np.testing.assert_allclose(c[0], -c[1], atol=1e-10)
    c, _ = voronoi_cells(q, q[::-1, None, :], np.ones((2, 1), bool), ARENA, 1e3)
    np.testing.assert_allclose(c[0], [x_half, 0.0], atol=1e-10)
    np.testing.assert_allclose(c[1], [-x_half, 0.0], atol=1e-10)


def test_empty_cell_returns_p_and_zero_area():
    p = np.array([[40.0, 0.0], [0.0, 0.0]])
    # Robot 0 is outside the arena and its disk misses it; robot 1 has a valid
    # generator at its own position, which must be ignored rather than empty it.
    gens = np.array([[[0.0, 0.0]], [[0.0, 0.0]]])
    c, a = voronoi_cells(p, gens, np.ones((2, 1), bool), ARENA, 5.0)
    assert a[0] == 0.0
    np.testing.assert_array_equal(c[0], p[0])
    assert a[1] == pytest.approx(math.pi * 25.0, rel=1e-12)


@pytest.mark.parametrize("layout", ["lattice", "random"])
def test_cells_partition_the_arena(layout):
    # With an unlimited disk the cells tile the arena: total area and total first
    # moment must match the octagon's. The lattice makes exact ties: bisectors
    # through vertices, arena corners and each other.
    if layout == "lattice":
        g = np.arange(-18.0, 18.01, 2.0)
        pts = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
        pts = pts[in_octagon(pts)]
    else:
        pts, _, _, _ = random_configs(np.random.default_rng(5), 80)
    n = len(pts)
    gens = np.broadcast_to(pts, (n, n, 2)).copy()
    c, a = voronoi_cells(pts, gens, ~np.eye(n, dtype=bool), ARENA, 1e3)
    assert np.all(a > 0)
    assert a.sum() == pytest.approx(2 * math.sqrt(2) * R_ARENA**2, rel=1e-12)
    np.testing.assert_allclose((a[:, None] * c).sum(axis=0), 0.0, atol=1e-9)


def raster_cell(p, gens, mask, radius, h):
    """Brute force from the definition on a grid of spacing h."""
    lo, hi = p - radius, p + radius
    xs = np.arange(lo[0] + h / 2, hi[0], h)
    ys = np.arange(lo[1] + h / 2, hi[1], h)
    x = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)
    d0 = np.sum((x - p) ** 2, axis=1)
    keep = (d0 <= radius**2) & in_octagon(x)
    for g in gens[mask]:
        keep &= d0 <= np.sum((x - g) ** 2, axis=1)
    x = x[keep]
    area = len(x) * h * h
    return (x.mean(axis=0) if len(x) else p), area


def test_against_raster_bruteforce():
    rng = np.random.default_rng(12345)
    p, gens, gmask, radius = random_configs(rng, 40, k=12)
    h = 0.03
    for i in range(len(p)):
        r = min(radius[i], 6.0)
        c, a = voronoi_cells(p[i], gens[i], gmask[i], ARENA, r)
        c_ref, a_ref = raster_cell(p[i], gens[i], gmask[i], r, h)
        # Raster error is O(perimeter * h) at worst, far smaller on average.
        assert abs(a - a_ref) <= 2 * math.pi * r * h * 0.2 + 1e-3
        if a > 1.0:
            np.testing.assert_allclose(c, c_ref, atol=1.5e-2)


def shapely_cells(p, gens, gmask, radius):
    pytest.importorskip("shapely")
    from shapely.geometry import Point, Polygon

    arena = Polygon(ARENA)
    out_c, out_a = [], []
    for i in range(len(p)):
        cell = arena
        for g in gens[i][gmask[i]]:
            nrm = g - p[i]
            dist = np.linalg.norm(nrm)
            if dist < 1e-12:
                continue
            nrm /= dist
            tan = np.array([-nrm[1], nrm[0]])
            m = 0.5 * (p[i] + g)
            L = 1e3
            half = Polygon([m + L * tan, m + L * tan - 2 * L * nrm,
                            m - L * tan - 2 * L * nrm, m - L * tan])
            cell = cell.intersection(half)
        # Disk as a 4096-gon: relative area deficit ~ 2 pi^2 / (3 n^2) ~ 4e-7.
        disk = Point(p[i]).buffer(radius[i], quad_segs=1024)
        cell = cell.intersection(disk)
        out_a.append(cell.area)
        out_c.append(np.array(cell.centroid.coords[0]) if cell.area > 1e-12 else p[i])
    return np.array(out_c), np.array(out_a)


@pytest.mark.parametrize("outside", [False, True])
def test_against_shapely(outside):
    rng = np.random.default_rng(2024 + outside)
    n = 300 if not outside else 100
    p, gens, gmask, radius = random_configs(rng, n, outside=outside)
    c_ref, a_ref = shapely_cells(p, gens, gmask, radius)
    c = np.empty_like(p)
    a = np.empty(n)
    # radius is a scalar argument, so one call per configuration.
    for i in range(n):
        c[i], a[i] = voronoi_cells(p[i], gens[i], gmask[i], ARENA, radius[i])
    scale = np.maximum(a_ref, 1e-3)
    # Observed ~1e-6 relative, all of it the 4096-gon's discretisation.
    np.testing.assert_allclose(a, a_ref, rtol=1e-5, atol=1e-6)
    big = a_ref > 1e-3
    err = np.linalg.norm(c - c_ref, axis=1)[big]
    assert np.all(err <= 1e-5 * np.sqrt(scale[big]))
    if outside:
        assert np.any(a_ref == 0) and np.any(a_ref > 1)


def test_batched_matches_single_calls_exactly():
    rng = np.random.default_rng(7)
    Rr, N, K = 3, 17, 9
    p, gens, gmask, _ = random_configs(rng, Rr * N, k=K)
    p = p.reshape(Rr, N, 2)
    gens = gens.reshape(Rr, N, K, 2)
    gmask = gmask.reshape(Rr, N, K)
    c, a = voronoi_cells(p, gens, gmask, ARENA, 8.0)
    assert c.shape == (Rr, N, 2) and a.shape == (Rr, N)
    for r in range(Rr):
        for i in range(N):
            ci, ai = voronoi_cells(p[r, i], gens[r, i], gmask[r, i], ARENA, 8.0)
            np.testing.assert_array_equal(ci, c[r, i])
            np.testing.assert_array_equal(ai, a[r, i])
    c0, a0 = voronoi_cells(p[:, :0], gens[:, :0], gmask[:, :0], ARENA, 8.0)
    assert c0.shape == (Rr, 0, 2) and a0.shape == (Rr, 0)


def test_masked_generators_have_no_effect():
    rng = np.random.default_rng(99)
    p, gens, gmask, _ = random_configs(rng, 50, k=15)
    garbage = gens.copy()
    bad = ~gmask
    fill = np.array([np.nan, np.inf, -np.inf, 0.0, 1e300])
    garbage[bad] = fill[rng.integers(0, len(fill), (bad.sum(), 2))]
    # Some masked entries sit right next to p, where a valid one would cut hard.
    near = bad & (rng.random(bad.shape) < 0.3)
    garbage[near] = (p[:, None, :] + 0.1 * rng.normal(size=gens.shape))[near]
    c1, a1 = voronoi_cells(p, garbage, gmask, ARENA, 8.0)
    assert np.all(np.isfinite(c1)) and np.all(np.isfinite(a1))
    for i in range(len(p)):
        ci, ai = voronoi_cells(p[i], gens[i][gmask[i]], np.ones(gmask[i].sum(), bool), ARENA, 8.0)
        np.testing.assert_array_equal(ci, c1[i])
        np.testing.assert_array_equal(ai, a1[i])


@pytest.mark.parametrize(
    "args, match",
    [
        ((np.zeros(3), NO_GENS, NO_MASK, ARENA, 8.0), "p must"),
        ((np.zeros((4, 2)), np.zeros((3, 5, 2)), np.zeros((4, 5), bool), ARENA, 8.0), "gens must"),
        ((np.zeros((4, 2)), np.zeros((4, 5, 3)), np.zeros((4, 5), bool), ARENA, 8.0), "gens must"),
        ((np.zeros((4, 2)), np.zeros((4, 5, 2)), np.zeros((4, 4), bool), ARENA, 8.0), "gmask must"),
        ((np.zeros((4, 2)), np.zeros((4, 5, 2)), np.zeros((4, 5)), ARENA, 8.0), "gmask must"),
        ((np.zeros(2), NO_GENS, NO_MASK, ARENA[:, :1], 8.0), "arena_vertices must"),
        ((np.zeros(2), NO_GENS, NO_MASK, ARENA[:2], 8.0), "arena_vertices must"),
        ((np.zeros(2), NO_GENS, NO_MASK, ARENA[::-1], 8.0), "CCW"),
        ((np.zeros(2), NO_GENS, NO_MASK, ARENA, -1.0), "radius"),
        ((np.zeros(2), NO_GENS, NO_MASK, ARENA, np.nan), "radius"),
        ((np.zeros(2), NO_GENS, NO_MASK, ARENA, np.ones(2)), "radius"),
    ],
)
def test_bad_inputs_raise(args, match):
    with pytest.raises(ValueError, match=match):
        voronoi_cells(*args)

"""Cell lists (foresight.core.grid) and the sparse obstacle records against the all-pairs forms they
replace: the same sets, in the same order, with the same numbers (issue 11)."""

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from foresight.core.geometry import boundary_potential, make_arena
from foresight.core.grid import gather, near, pad, swept_hits
from foresight.core.memory import ObstacleMemory, SparseMemory
from foresight.core.metrics import potential_terms, swept_min_distance
from foresight.core.params import ArenaParams, PotentialParams, PredictionParams


def _brute_near(q, p, r, exclude_self):
    """Per run and query: indices j with dx*dx + dy*dy <= r*r, ascending (the old loops)."""
    out = []
    for b in range(q.shape[0]):
        for i in range(q.shape[1]):
            dx = q[b, i, 0] - p[b, :, 0]
            dy = q[b, i, 1] - p[b, :, 1]
            ok = dx * dx + dy * dy <= r * r
            if exclude_self:
                ok[i] = False
            out.append(np.nonzero(ok)[0])
    return out


def _as_lists(offsets, idx):
    return [idx[a:e] for a, e in itertools.pairwise(offsets)]


def _clouds(seed, runs, n, spread):
    g = np.random.default_rng(seed)
    p = g.uniform(-spread, spread, (runs, n, 2))
    if n >= 4:  # a tight cluster, a coincident pair and a pair at exactly the range
        p[:, : n // 4] = g.normal(0.0, 0.3, (runs, n // 4, 2))
        p[:, 1] = p[:, 0]
        p[:, 3] = p[:, 2] + np.array([8.0, 0.0])
    return p


@pytest.mark.parametrize(("runs", "n", "m", "spread"), [(1, 1, 0, 5.0), (2, 80, 3, 18.0), (3, 400, 15, 36.0),
                                                         (1, 50, 7, 3000.0), (2, 300, 300, 2.0)])
def test_near_is_the_all_pairs_test_in_index_order(runs, n, m, spread):
    pos = _clouds(n, runs, n, spread)
    obs = _clouds(m + 1, runs, m, spread)
    for q, p, self_ in ((pos, pos, True), (pos, obs, False), (obs, pos, False)):
        got = _as_lists(*near(q, p, 8.0, exclude_self=self_))
        want = _brute_near(q, p, 8.0, self_)
        assert len(got) == len(want)
        for a, b in zip(got, want, strict=True):
            np.testing.assert_array_equal(a, b)


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 60), st.integers(0, 20), st.floats(0.05, 50.0), st.floats(0.5, 200.0), st.integers(0, 2**31))
def test_near_property(n, m, r, spread, seed):
    g = np.random.default_rng(seed)
    pos = g.uniform(-spread, spread, (1, n, 2))
    obs = g.uniform(-spread, spread, (1, m, 2))
    for q, p, self_ in ((pos, pos, True), (pos, obs, False)):
        for a, b in zip(_as_lists(*near(q, p, r, self_)), _brute_near(q, p, r, self_), strict=True):
            np.testing.assert_array_equal(a, b)


def test_non_finite_points_are_nobody_s_neighbours():
    p = np.array([[[0.0, 0.0], [np.nan, 0.0], [1.0, 1.0], [np.inf, np.inf]]])
    lists = _as_lists(*near(p, p, 8.0, exclude_self=True))
    assert [list(x) for x in lists] == [[2], [], [0], []]


def test_pad_and_gather():
    pos = _clouds(3, 2, 30, 10.0)
    off, idx = near(pos, pos, 4.0, exclude_self=True)
    ids = pad(off, idx, (2, 30))
    xy = gather(ids, pos)
    for b in range(2):
        for i in range(30):
            row = ids[b, i][ids[b, i] >= 0]
            np.testing.assert_array_equal(row, _brute_near(pos, pos, 4.0, True)[b * 30 + i])
            np.testing.assert_array_equal(xy[b, i, : len(row)], pos[b, row])
            assert np.all(xy[b, i, len(row):] == 0.0)


def _brute_hits(a0, a1, b0, b1, rc):
    dmin = swept_min_distance(a0[:, :, None, :], a1[:, :, None, :], b0[:, None, :, :], b1[:, None, :, :])
    hit = (dmin < rc).any(axis=-1)
    return [(r, i, int(np.argmin(dmin[r, i]))) for r, i in zip(*np.nonzero(hit), strict=True)]


@pytest.mark.parametrize("seed", range(6))
def test_swept_hits_is_the_all_pairs_judge(seed):
    g = np.random.default_rng(seed)
    runs, n, m = 3, 200, 40
    a0 = g.uniform(-20, 20, (runs, n, 2))
    a1 = a0 + g.uniform(-0.44, 0.44, (runs, n, 2))
    b0 = g.uniform(-20, 20, (runs, m, 2))
    b1 = b0 + g.uniform(-1.5, 1.5, (runs, m, 2))
    b0[0, 1] = b0[0, 0]  # two obstacles on one path: the first index wins, as argmin
    b1[0, 1] = b1[0, 0]
    a0[0, 0], a1[0, 0] = b0[0, 0] + 0.1, b1[0, 0] + 0.1
    b1[1, 5] = b0[1, 5]  # a static obstacle, and a robot that does not move
    a1[1, 7] = a0[1, 7]
    for rc in (0.4, 1.0, 3.0):
        got = [tuple(h) for h in swept_hits(a0, a1, b0, b1, rc).tolist()]
        assert got == _brute_hits(a0, a1, b0, b1, rc)
        assert (0, 0, 0) in got
    assert swept_hits(a0, a1, b0[:, :0], b1[:, :0], 1.0).shape == (0, 3)


@pytest.mark.parametrize(("spacing", "max_age"), [(1, 3.0), (2, 3.0), (3, 1.0), (1, 1.0)])
def test_sparse_memory_gives_the_dense_records(spacing, max_age):
    """For every obstacle sensed now, the same count and the same (valid) records as the
    dense ring per (robot, obstacle) pair, through respawns and stale gaps."""
    params = PredictionParams(record_spacing=spacing, record_max_age=max_age)
    g = np.random.default_rng(spacing)
    runs, n, m = 2, 6, 9
    dense = ObstacleMemory.empty((runs, n), m, params)
    sparse = SparseMemory((runs, n), params, capacity=1)  # grows on demand
    for t in range(150):
        sensed = g.random((runs, n, m)) < g.choice([0.05, 0.3, 0.9])
        obs = g.standard_normal((runs, m, 2))
        dense.update(sensed, np.broadcast_to(obs[:, None], (runs, n, m, 2)), float(t), params)
        flat = sensed.reshape(runs * n, m)
        offsets = np.concatenate([[0], np.cumsum(flat.sum(axis=1))]).astype(np.int64)
        sparse.update(offsets, np.nonzero(flat)[1].astype(np.int64), obs, float(t))
        dpos, dtime, dcount = dense.records(float(t), params, sensed)
        spos, stime, scount, sids = sparse.records(float(t))
        for b in range(runs):
            for i in range(n):
                js = np.nonzero(sensed[b, i])[0]
                slots = np.nonzero(scount[b, i] >= 1)[0]
                np.testing.assert_array_equal(sids[b, i, slots], js)
                for j, s in zip(js, slots, strict=True):
                    c = dcount[b, i, j]
                    assert scount[b, i, s] == c
                    np.testing.assert_array_equal(spos[b, i, s, :c], dpos[b, i, j, :c])
                    np.testing.assert_array_equal(stime[b, i, s, :c], dtime[b, i, j, :c])
        if g.random() < 0.1:
            hit = g.random((runs, n)) < 0.3
            dense.reset(hit)
            sparse.reset(hit)


def test_potential_without_the_full_range_terms():
    g = np.random.default_rng(0)
    arena = make_arena(ArenaParams())
    robots = arena.sample_uniform(g, (2, 60))
    obstacles = arena.sample_uniform(g, (2, 4))
    pot = PotentialParams()
    full = potential_terms(robots, obstacles, arena, pot, 8.0)
    part = potential_terms(robots, obstacles, arena, pot, 8.0, full=False)
    np.testing.assert_array_equal(part["V_sensed"], full["V_sensed"])
    np.testing.assert_array_equal(part["rb"], full["rb"])
    for k in ("rr", "ro", "V", "V_eq5"):
        assert np.isnan(part[k]).all() and np.isfinite(full[k]).all()


@pytest.mark.parametrize("rng", [None, 8.0, 3.0])
def test_compiled_boundary_potential_is_the_numpy_form(rng):
    """h = 1 runs compiled; the expression below is the numpy form it replaced."""
    arena = make_arena(ArenaParams())
    p = arena.sample_uniform(np.random.default_rng(1), (3, 500))
    rel = p[..., None, :] - arena.starts
    x = np.sum(rel * arena.dirs, axis=-1)
    d = np.maximum(np.sum(rel * arena.normals, axis=-1), 1e-9)
    w0, w1 = -x, arena.lengths - x
    if rng is not None:
        c = np.sqrt(np.clip(rng**2 - d**2, 0.0, None))
        w0, w1 = np.maximum(w0, -c), np.minimum(w1, c)
    valid = w1 > w0
    w0, w1 = np.where(valid, w0, 0.0), np.where(valid, w1, 0.0)
    want = 0.8 * np.sum(np.where(valid, np.arcsinh(w1 / d) - np.arcsinh(w0 / d), 0.0), axis=-1)
    np.testing.assert_array_equal(boundary_potential(p, arena, 0.8, 1.0, rng), want)

"""Boundary line integrals, swept collisions, potential V, obstacles and spawning."""

import itertools

import numpy as np
import pytest
from scipy import integrate, optimize

from foresight.core.geometry import boundary_force, boundary_potential, make_arena
from foresight.core.metrics import potential_terms, swept_min_distance
from foresight.core.obstacles import (
    DRAWS_PER_STEP,
    batch_trajectories,
    init_obstacles,
    step_obstacles,
    trajectories,
)
from foresight.core.params import ArenaParams, ObstacleParams, PotentialParams, SpawnParams
from foresight.core.spawn import initial_robots, respawn_point

ARENA = make_arena(ArenaParams())


def _sensed_intervals(p, a, e, length, rng):
    """Sub-intervals of [0, length] where the edge point is within rng of p (root finding)."""
    if rng is None:
        return [(0.0, length)]
    g = lambda u: np.linalg.norm(p - (a + u * e)) - rng  # noqa: E731
    grid = np.linspace(0.0, length, 2001)
    vals = np.array([g(u) for u in grid])
    cuts = [0.0] + [optimize.brentq(g, grid[i], grid[i + 1]) for i in range(len(grid) - 1)
                    if vals[i] * vals[i + 1] < 0] + [length]
    return [(u0, u1) for u0, u1 in itertools.pairwise(cuts) if g(0.5 * (u0 + u1)) <= 0]


def _numeric_boundary(p, h, rng=None, what="force"):
    """Brute-force quadrature along every edge (scipy), for checking the closed forms."""
    total = np.zeros(2) if what == "force" else 0.0
    for a, e, length in zip(ARENA.starts, ARENA.dirs, ARENA.lengths):
        def f(u, k, a=a, e=e):
            s = a + u * e
            r = np.linalg.norm(p - s)
            return h * (p - s)[k] / r ** (h + 2) if what == "force" else 1.0 / r**h

        for u0, u1 in _sensed_intervals(p, a, e, length, rng):
            if what == "force":
                total = total + np.array([integrate.quad(f, u0, u1, args=(k,), limit=200, epsabs=1e-13)[0]
                                          for k in (0, 1)])
            else:
                total += integrate.quad(f, u0, u1, args=(0,), limit=200, epsabs=1e-13)[0]
    return total


def test_octagon_shape():
    assert ARENA.vertices.shape == (8, 2)
    np.testing.assert_allclose(np.linalg.norm(ARENA.vertices, axis=1), 18.0)
    assert ARENA.area == pytest.approx(2 * np.sqrt(2) * 18.0**2)


@pytest.mark.parametrize("h", [1.0, 2.0, 0.7])
@pytest.mark.parametrize("p", [[0.0, 0.0], [12.0, 3.0], [-15.5, -2.0], [11.0, 11.5]])
def test_boundary_force_matches_quadrature_full_range(p, h):
    p = np.array(p)
    np.testing.assert_allclose(boundary_force(p, ARENA, 1.0, h), _numeric_boundary(p, h), rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("p", [[12.0, 3.0], [-15.5, -2.0], [11.0, 11.5], [0.0, 10.5]])
def test_boundary_force_sensed_part_only(p):
    p = np.array(p)
    got = boundary_force(p, ARENA, 2.5, 1.0, sensing_range=8.0)
    np.testing.assert_allclose(got, 2.5 * _numeric_boundary(p, 1.0, rng=8.0), rtol=1e-5, atol=1e-9)


def test_boundary_is_not_sensed_from_the_centre():
    assert np.all(boundary_force(np.zeros(2), ARENA, 1.0, 1.0, sensing_range=8.0) == 0)


def test_boundary_force_points_inward_near_a_wall():
    f = boundary_force(np.array([0.0, -16.0]), ARENA, 1.0, 1.0, sensing_range=8.0)
    assert f[1] > 0 and abs(f[0]) < 1e-12  # the flat bottom edge is symmetric about x = 0


@pytest.mark.parametrize("h", [1.0, 2.5])
def test_boundary_potential_matches_quadrature(h):
    p = np.array([5.0, -7.0])
    assert boundary_potential(p, ARENA, 1.0, h) == pytest.approx(_numeric_boundary(p, h, what="pot"), rel=1e-6)


def test_boundary_force_batches_like_a_loop():
    rng = np.random.default_rng(0)
    pts = ARENA.sample_uniform(rng, (3, 5))
    batched = boundary_force(pts, ARENA, 1.3, 1.0, 8.0)
    for idx in np.ndindex(3, 5):
        np.testing.assert_array_equal(batched[idx], boundary_force(pts[idx], ARENA, 1.3, 1.0, 8.0))


def test_swept_test_catches_a_fast_obstacle_passing_between_steps():
    robot0, robot1 = np.array([0.0, 0.0]), np.array([0.0, 0.1])
    obs0, obs1 = np.array([-2.0, 0.05]), np.array([2.0, 0.05])  # 4 units in one step
    # at both sample instants the obstacle is 2 units away ...
    assert np.linalg.norm(robot0 - obs0) > 1.9 and np.linalg.norm(robot1 - obs1) > 1.9
    # ... but mid-step it passes within 0.05 of the robot
    assert swept_min_distance(robot0, robot1, obs0, obs1) == pytest.approx(0.0, abs=1e-12)


def test_swept_test_ignores_paths_that_cross_at_different_times():
    # the obstacle crosses the robot's path only after the robot has gone by
    d = swept_min_distance(np.array([0.0, 0.0]), np.array([1.0, 0.0]), np.array([0.0, 3.0]), np.array([0.0, 1.0]))
    assert d > 0.9


def test_swept_distance_golden():
    # relative motion from (3, 4) straight to (-3, 4): closest 4.0 at t = 0.5
    assert swept_min_distance(np.zeros(2), np.zeros(2), np.array([-3.0, -4.0]), np.array([3.0, -4.0])) == pytest.approx(4.0)


def test_potential_terms_golden():
    pot = PotentialParams(w_robot=1.0, w_obstacle=6.0, w_boundary=0.0, h=1.0)
    robots = np.array([[0.0, 0.0], [3.0, 4.0], [0.0, 2.0]])
    obstacles = np.array([[6.0, 8.0]])
    t = potential_terms(robots, obstacles, ARENA, pot, sensing_range=8.0)
    rr = 1 / 5 + 1 / 2 + 1 / np.hypot(3, 2)
    ro = 6 * (1 / 10 + 1 / 5 + 1 / np.hypot(6, 6))
    assert float(t["rr"]) == pytest.approx(rr)
    assert float(t["ro"]) == pytest.approx(ro)
    assert float(t["V"]) == pytest.approx(rr + ro)
    assert float(t["V_eq5"]) == pytest.approx(rr + ro / 2)


def test_obstacles_stay_inside_at_constant_speed():
    params = ObstacleParams(turn_rate=0.05)
    traj = trajectories(np.random.default_rng(1), 3, 3000, params, 0.75, ARENA)
    assert np.all(ARENA.inside(traj, margin=-1e-9))
    steps = np.linalg.norm(np.diff(traj, axis=0), axis=-1)
    # a step is exactly the speed except when it reflects off a wall (then shorter)
    assert np.all(steps <= 0.75 + 1e-9)
    assert np.mean(np.abs(steps - 0.75) < 1e-9) > 0.9


def test_obstacles_turn_in_circles():
    params = ObstacleParams(turn_rate=1.0, turn_radius_min=3.0, turn_radius_max=3.0,
                            turn_steps_min=20, turn_steps_max=20)
    st = init_obstacles(np.random.default_rng(2), 1, ARENA)
    st.pos[:] = 0.0
    u = np.zeros((1, DRAWS_PER_STEP))
    headings = []
    for _ in range(10):
        st, _ = step_obstacles(st, u, params, 0.3, ARENA)
        headings.append(st.heading[0])
    dh = np.diff(np.unwrap(headings))
    np.testing.assert_allclose(np.abs(dh), 0.3 / 3.0)  # omega = v / radius


def test_online_and_bulk_obstacles_use_one_stream():
    params = ObstacleParams()
    bulk = trajectories(np.random.default_rng(7), 3, 200, params, 0.75, ARENA)
    rng = np.random.default_rng(7)
    st = init_obstacles(rng, 3, ARENA)
    online = [st.pos]
    for _ in range(200):
        st, _ = step_obstacles(st, rng.random((3, DRAWS_PER_STEP)), params, 0.75, ARENA)
        online.append(st.pos)
    np.testing.assert_array_equal(bulk, np.stack(online))
    many = batch_trajectories([np.random.default_rng(7), np.random.default_rng(8)], 3, 200, params, 0.75, ARENA)
    np.testing.assert_array_equal(many[0], bulk)


def test_respawn_far_from_obstacles():
    rng = np.random.default_rng(5)
    sp = SpawnParams()
    corners = ARENA.corners(sp.corner_inset)
    for _ in range(200):
        obstacles = ARENA.sample_uniform(rng, (3,))
        p = respawn_point(rng, ARENA, obstacles, sp)
        assert ARENA.inside(p)
        dist_corner = np.linalg.norm(corners - p, axis=1)
        k = int(np.argmin(dist_corner))
        assert dist_corner[k] <= sp.corner_jitter + 1e-9
        dmin = np.linalg.norm(corners[:, None] - obstacles[None], axis=-1).min(axis=1)
        if (dmin > sp.respawn_clearance).any():
            assert dmin[k] > sp.respawn_clearance
        else:
            assert k == int(np.argmax(dmin))


def test_initial_robots_keep_clear_of_obstacles():
    rng = np.random.default_rng(6)
    obstacles = ARENA.sample_uniform(rng, (3,))
    robots = initial_robots(rng, 80, ARENA, obstacles, SpawnParams(init_clearance=2.0))
    assert robots.shape == (80, 2) and np.all(ARENA.inside(robots))
    assert np.linalg.norm(robots[:, None] - obstacles[None], axis=-1).min() >= 2.0


def test_sensed_potential_keeps_only_terms_within_range():
    pot = PotentialParams(w_robot=1.0, w_obstacle=6.0, w_boundary=0.0, h=1.0)
    robots = np.array([[0.0, 0.0], [3.0, 4.0], [0.0, 9.0]])  # pairs at 5, 9 and ~5.83
    obstacles = np.array([[0.0, -7.0]])  # 7 from the first robot, farther from the others
    t = potential_terms(robots, obstacles, ARENA, pot, sensing_range=8.0)
    assert float(t["V_sensed"]) == pytest.approx(1 / 5 + 1 / np.hypot(3, 5) + 6 / 7)
    assert float(t["V"]) > float(t["V_sensed"])

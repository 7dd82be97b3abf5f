"""Control laws: golden values, batched == per-robot loop (incl. empty neighbourhoods)."""

import numpy as np
import pytest

from foresight.core.control import displacement, point_repulsion, velocity
from foresight.core.geometry import boundary_force, make_arena
from foresight.core.params import Config
from foresight.core.perception import Perception, PerceptionError

CFG = Config()
ARENA = make_arena(CFG.arena)


def test_point_repulsion_golden():
    p = np.array([0.0, 0.0])
    q = np.array([[3.0, 4.0], [0.0, -2.0], [9.0, 9.0]])
    mask = np.array([True, True, False])
    expected = (np.array([-3.0, -4.0]) / 125.0 + np.array([0.0, 2.0]) / 8.0)
    np.testing.assert_allclose(point_repulsion(p, q, mask, 1.0, 1.0), expected)
    # general h: h w (p - q) / r^(h+2)
    np.testing.assert_allclose(point_repulsion(p, q[:1], mask[:1], 2.0, 2.0),
                               2.0 * 2.0 * np.array([-3.0, -4.0]) / 5.0**4)


def test_naive_equals_eq6_by_hand():
    """Eq. (6)/(14): robots w = 1, obstacles w = 6, boundary within range, nothing else."""
    p = np.array([10.0, -12.0])
    nbr = np.array([[11.0, -10.0], [3.0, -12.0], [10.0, -9.0]])  # the second one is 7 away
    obs = np.array([[14.0, -13.0]])
    perc = Perception.build(p, nbr, np.array([True, True, True]),
                            obs[:, None, :], np.zeros((1, 1)), np.array([1]), now=0.0)
    f = velocity(perc, CFG, "naive")
    expected = sum((p - q) / np.linalg.norm(p - q) ** 3 for q in nbr)
    expected = expected + 6.0 * (p - obs[0]) / np.linalg.norm(p - obs[0]) ** 3
    expected = expected + boundary_force(p, ARENA, CFG.potential.w_boundary, 1.0, 8.0)
    np.testing.assert_allclose(f, expected, rtol=1e-12)


def _random_state(rng, lead, k=12, m=3):
    pos = ARENA.sample_uniform(rng, lead)
    nbr = pos[..., None, :] + rng.normal(0, 4, (*lead, k, 2))
    mask = rng.random((*lead, k)) < 0.6
    mask[(0,) * len(lead)] = False  # one robot with an empty neighbourhood
    base = pos[..., None, :] + rng.normal(0, 4, (*lead, m, 2))
    vel = rng.normal(0, 0.7, (*lead, m, 2))
    acc = rng.normal(0, 0.05, (*lead, m, 2))
    times = np.array([10.0, 9.0, 8.0])
    obs = np.stack([base - vel * s + acc * s * s for s in (0, 1, 2)], axis=-2)
    count = rng.integers(0, 4, (*lead, m))
    count[(0,) * len(lead)] = 0  # ... and no obstacle sensed
    return Perception(pos, np.asarray(10.0), nbr, mask, obs,
                      np.broadcast_to(times, (*lead, m, 3)).copy(), count)


@pytest.mark.parametrize("method", ["naive", "pred", "voro"])
def test_batched_equals_per_robot_loop(method):
    rng = np.random.default_rng(11)
    perc = _random_state(rng, (3, 7))
    batched = velocity(perc, CFG, method)
    assert batched.shape == (3, 7, 2)
    for idx in np.ndindex(3, 7):
        one = Perception(perc.pos[idx], perc.now, perc.nbr_pos[idx], perc.nbr_mask[idx],
                         perc.obs_pos[idx], perc.obs_time[idx], perc.obs_count[idx])
        np.testing.assert_allclose(velocity(one, CFG, method), batched[idx], rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("method", ["naive", "pred", "voro"])
def test_empty_neighbourhood_far_from_walls_is_still(method):
    perc = Perception.build(np.array([0.5, -0.3]))
    v = velocity(perc, CFG, method)
    if method == "voro":
        # no generators, the disk of radius 8 lies inside the arena: centroid = own position
        np.testing.assert_allclose(v, 0.0, atol=1e-9)
    else:
        np.testing.assert_array_equal(v, 0.0)
    np.testing.assert_array_equal(displacement(np.zeros(2), CFG, method), 0.0)


def test_masked_neighbours_and_obstacles_have_no_effect():
    rng = np.random.default_rng(4)
    perc = _random_state(rng, (5,))
    garbage_nbr = np.where(perc.nbr_mask[..., None], perc.nbr_pos, 1e6)
    garbage_obs = np.where((perc.obs_count > 0)[..., None, None], perc.obs_pos, -1e6)
    other = Perception(perc.pos, perc.now, garbage_nbr, perc.nbr_mask, garbage_obs, perc.obs_time, perc.obs_count)
    for method in ("naive", "pred", "voro"):
        np.testing.assert_allclose(velocity(other, CFG, method), velocity(perc, CFG, method), rtol=1e-12)


def test_predictive_reduces_to_naive_for_static_obstacles():
    rng = np.random.default_rng(9)
    perc = _random_state(rng, (6,))
    static = np.broadcast_to(perc.obs_pos[..., :1, :], perc.obs_pos.shape).copy()
    p2 = Perception(perc.pos, perc.now, perc.nbr_pos, perc.nbr_mask, static, perc.obs_time, perc.obs_count)
    np.testing.assert_allclose(velocity(p2, CFG, "pred"), velocity(p2, CFG, "naive"), rtol=1e-12, atol=1e-14)


def test_displacement_speed_modes():
    v = np.array([[3.0, 4.0], [0.01, 0.0]])
    s = CFG.robot.step
    const = displacement(v, CFG, "naive")
    np.testing.assert_allclose(np.linalg.norm(const, axis=-1), s)
    sat = displacement(v, CFG.replace(robot__speed_mode="saturate"), "naive")
    np.testing.assert_allclose(np.linalg.norm(sat, axis=-1), [s, 0.01])
    voro = displacement(v, CFG, "voro")  # never overshoots the centroid
    np.testing.assert_allclose(np.linalg.norm(voro, axis=-1), [s, 0.01])


def test_perception_rejects_bad_shapes():
    with pytest.raises(PerceptionError, match="nbr_mask"):
        Perception(np.zeros(2), np.asarray(0.0), np.zeros((3, 2)), np.zeros(2, dtype=bool),
                   np.zeros((0, 3, 2)), np.zeros((0, 3)), np.zeros(0, dtype=int))
    with pytest.raises(PerceptionError, match="pos"):
        Perception.build(np.zeros(3))


def test_unknown_method_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown method"):
        velocity(Perception.build(np.zeros(2)), CFG, "boids")

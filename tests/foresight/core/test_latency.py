"""foresight.core.latency: neighbour poses moved to the present (delay compensation)."""

import numpy as np

from foresight.core.latency import extrapolate


def test_constant_velocity_is_carried_forward_exactly_over_irregular_gaps():
    pos = np.array([[2.0, 3.0], [5.0, 5.0]])
    prev = np.array([[1.8, 2.9], [5.0, 5.0]])
    out = extrapolate(pos, prev, np.array([2.0, 1.0]), np.array([3.0, 7.0]), step=0.44)
    # 0.1 per step in x, 0.05 in y over 3 steps; a neighbour that stood still stays put
    assert np.allclose(out, [[2.3, 3.15], [5.0, 5.0]], atol=1e-12)


def test_a_jump_is_capped_at_one_step_per_step_and_no_gap_means_no_move():
    pos = np.array([[10.0, 0.0], [1.0, 1.0]])
    prev = np.array([[0.0, 0.0], [0.0, 1.0]])  # a respawn 10 away; and a duplicate time below
    out = extrapolate(pos, prev, np.array([1.0, 0.0]), np.array([2.0, 2.0]), step=0.44)
    assert np.allclose(out[0], [10.0 + 2 * 0.44, 0.0])
    assert np.array_equal(out[1], pos[1])


def test_a_batch_with_scalar_gap_and_age_broadcasts():
    rng = np.random.default_rng(3)
    pos = rng.uniform(0, 20, (4, 80, 2))
    prev = pos - rng.normal(0, 0.1, (4, 80, 2))
    out = extrapolate(pos, prev, 1.0, 2.0, step=0.44)
    assert out.shape == pos.shape
    assert np.allclose(out, pos + 2.0 * (pos - prev))
    assert np.array_equal(extrapolate(pos, prev, 1.0, 0.0, step=0.44), pos)

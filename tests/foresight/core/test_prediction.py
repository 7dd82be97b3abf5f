"""Trace prediction (Sec. III), time scaling (Eq. 8-12) and the discrete sum (Eq. 15)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from foresight.core.params import PredictionParams
from foresight.core.prediction import fit_trace, horizon, predicted_repulsion, scaling_weights


def _eval(c, t):
    c0, c1, c2 = c
    return c0 + c1 * t + c2 * t * t


def test_consecutive_records_match_the_closed_form():
    p0, p1, p2 = np.array([3.0, 1.0]), np.array([2.0, 0.5]), np.array([1.2, 0.4])
    c = fit_trace(np.stack([p0, p1, p2]), np.array([10.0, 9.0, 8.0]), np.array(3), 10.0)
    np.testing.assert_allclose(c[0], p0)
    np.testing.assert_allclose(c[1], (3 * p0 - 4 * p1 + p2) / 2)
    np.testing.assert_allclose(c[2], (p0 - 2 * p1 + p2) / 2)


@settings(max_examples=200, deadline=None)
@given(
    a=st.tuples(*[st.floats(-5, 5)] * 6),
    gaps=st.tuples(st.floats(0.2, 3.0), st.floats(0.2, 3.0)),
    lag=st.floats(0.0, 2.0),
)
def test_exact_on_constant_acceleration_with_irregular_times(a, gaps, lag):
    """Non-successive and irregular records: any quadratic path is recovered exactly."""
    q0, q1, q2 = np.array(a[:2]), np.array(a[2:4]), np.array(a[4:])
    now = 7.0
    t0 = now - lag  # the newest record may itself be a little old
    times = np.array([t0, t0 - gaps[0], t0 - gaps[0] - gaps[1]])

    def path(t):
        s = t - now
        return q0 + q1 * s + q2 * s * s

    c = fit_trace(np.stack([path(t) for t in times]), times, np.array(3), now)
    for s in (0.0, 1.0, 5.5, 20.0):
        np.testing.assert_allclose(_eval(c, s), path(now + s), rtol=1e-7, atol=1e-6)


def test_uniform_circular_motion_equals_the_geometric_construction():
    """Vertex at p(-1), axis orthogonal to the chord p(-2)p(0), through the circle's centre."""
    centre, radius, dtheta, theta1 = np.array([2.0, -1.0]), 3.0, 0.3, 0.7
    ang = theta1 + dtheta * np.array([1.0, 0.0, -1.0])  # p(0), p(-1), p(-2)
    pts = centre + radius * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    c = fit_trace(pts, np.array([0.0, -1.0, -2.0]), np.array(3), 0.0)

    # passes through all three records
    for k, t in enumerate([0.0, -1.0, -2.0]):
        np.testing.assert_allclose(_eval(c, t), pts[k], atol=1e-12)
    # velocity at p(-1) (t = -1) is parallel to the chord: p(-1) is the vertex
    vel_m1 = c[1] + 2 * c[2] * (-1.0)
    chord = pts[0] - pts[2]
    assert abs(vel_m1[0] * chord[1] - vel_m1[1] * chord[0]) < 1e-12
    # the acceleration (the axis) is orthogonal to the chord and points at the centre
    acc = 2 * c[2]
    assert abs(acc @ chord) < 1e-12
    to_centre = centre - pts[1]
    assert abs(acc[0] * to_centre[1] - acc[1] * to_centre[0]) < 1e-12 and acc @ to_centre > 0

    # The geometric construction, built independently: in the frame (u along the chord,
    # v along the axis) with origin p(-1), the parabola v = k u^2 through p(0) and p(-2).
    u_dir = chord / np.linalg.norm(chord)
    v_dir = to_centre / np.linalg.norm(to_centre)
    u0 = (pts[0] - pts[1]) @ u_dir
    k = ((pts[0] - pts[1]) @ v_dir) / u0**2
    for t in np.linspace(-3, 8, 23):
        q = _eval(c, t) - pts[1]
        assert abs(q @ v_dir - k * (q @ u_dir) ** 2) < 1e-9


def test_fallbacks_for_one_and_two_records():
    pos = np.array([[4.0, 4.0], [3.0, 4.5], [99.0, 99.0]])
    times = np.array([5.0, 4.0, -1e12])
    c = fit_trace(pos, times, np.array(2), 5.0)
    np.testing.assert_allclose(c[1], [1.0, -0.5])  # constant velocity
    np.testing.assert_allclose(c[2], [0.0, 0.0])
    c = fit_trace(pos, times, np.array(1), 5.0)
    np.testing.assert_allclose(c[0], pos[0])
    np.testing.assert_allclose(c[1], 0.0)
    np.testing.assert_allclose(c[2], 0.0)
    c = fit_trace(pos, times, np.array(0), 5.0)
    assert all(np.all(ci == 0) for ci in c)


def test_coincident_record_times_fall_back_instead_of_dividing_by_zero():
    pos = np.array([[1.0, 0.0], [0.5, 0.0], [0.0, 0.0]])
    c = fit_trace(pos, np.array([3.0, 3.0, 2.0]), np.array(3), 3.0)
    assert np.all(np.isfinite(np.stack(c)))
    np.testing.assert_allclose(c[0], pos[0])


def test_rho_puts_the_inflection_point_at_tau0():
    """Eq. (10)-(12): d^2/dt^2 of 1/(1 + rho t^2) vanishes at tau0 = eta d / vhat."""
    eta, d, vhat = 0.6, 5.0, 0.75
    rho = vhat**2 / (3 * eta**2 * d**2)
    tau0 = eta * d / vhat
    f = lambda t: 1.0 / (1.0 + rho * t * t)  # noqa: E731
    hstep = 1e-3
    second = (f(tau0 + hstep) - 2 * f(tau0) + f(tau0 - hstep)) / hstep**2
    assert abs(second) < 1e-6
    assert abs(1 - 3 * rho * tau0**2) < 1e-12


def test_scaling_weights_golden_values():
    p = PredictionParams(scaling="poly")
    np.testing.assert_allclose(scaling_weights(p, np.array([0.0, 1.0, 2.0]), np.array(0.25)),
                               [1.0, 0.8, 0.5])
    e = PredictionParams(scaling="exp", alpha=0.5, exp_time_unit=2.0)
    np.testing.assert_allclose(scaling_weights(e, np.array([0.0, 2.0, 4.0])), [1.0, 0.5, 0.25])


def test_horizon_poly_and_exp():
    p = PredictionParams(scaling="poly", tau_factor=4.0, tau_max=50)
    assert list(horizon(p, np.array([0.1, 2.2, 100.0, np.inf]))) == [1, 9, 50, 50]
    e = PredictionParams(scaling="exp", alpha=0.5, exp_tail=1e-3, exp_time_unit=1.0, tau_max=500)
    assert int(horizon(e, np.array(3.0))) == math.ceil(math.log(1e-3) / math.log(0.5))


def _reference_sum(p, c, params, w, h):
    """Eq. (15) written out literally, one t at a time."""
    c0, c1, c2 = c
    d = np.linalg.norm(p - c0)
    vhat = np.linalg.norm(c1)
    rho = vhat**2 / (3 * params.eta**2 * d**2)
    tau = int(horizon(params, np.array(params.eta * d / vhat if vhat else np.inf)))
    zs, fs = [], []
    for t in range(tau + 1):
        z = 1 / (1 + rho * t * t) if params.scaling == "poly" else params.alpha ** (t / params.exp_time_unit)
        q = c0 + c1 * t + c2 * t * t
        r = np.linalg.norm(p - q)
        zs.append(z)
        fs.append(z * h * w * (p - q) / r ** (h + 2))
    return np.sum(fs, axis=0) / np.sum(zs)


@pytest.mark.parametrize("scaling", ["poly", "exp"])
@pytest.mark.parametrize("h", [1.0, 1.7])
def test_predicted_repulsion_equals_the_literal_sum(scaling, h):
    params = PredictionParams(scaling=scaling, eta=0.8, alpha=0.6, tau_factor=6.0, tau_max=300)
    rng = np.random.default_rng(3)
    for _ in range(20):
        p = rng.uniform(-5, 5, 2)
        c = (p + rng.uniform(2, 6, 2) * rng.choice([-1, 1], 2), rng.normal(0, 0.5, 2), rng.normal(0, 0.02, 2))
        got = predicted_repulsion(p, *c, True, 6.0, h, params)
        np.testing.assert_allclose(got, _reference_sum(p, c, params, 6.0, h), rtol=1e-10)


def test_static_obstacle_gives_exactly_the_naive_force():
    """The discrete normaliser Z makes the weights sum to one."""
    params = PredictionParams(scaling="poly", eta=0.8)
    p, q = np.array([1.0, 2.0]), np.array([4.0, -2.0])
    got = predicted_repulsion(p, q, np.zeros(2), np.zeros(2), True, 6.0, 1.0, params)
    naive = 6.0 * (p - q) / np.linalg.norm(p - q) ** 3
    np.testing.assert_allclose(got, naive, rtol=1e-13)


def test_prediction_pushes_across_the_obstacle_path():
    """Fig. 2: an obstacle heading past the robot pushes it sideways more than the naive law."""
    params = PredictionParams(scaling="poly", eta=0.8)
    p = np.array([0.0, 0.0])
    q = np.array([-4.0, 1.0])
    v = np.array([0.75, 0.0])  # moving along y = 1, passing just above the robot
    pred = predicted_repulsion(p, q, v, np.zeros(2), True, 6.0, 1.0, params)
    naive = 6.0 * (p - q) / np.linalg.norm(p - q) ** 3
    # normalised direction: the predictive force points more along -y (away from the path)
    assert pred[1] / np.linalg.norm(pred) < naive[1] / np.linalg.norm(naive) - 0.1


def test_invalid_rows_are_zero_and_shapes_broadcast():
    params = PredictionParams()
    p = np.zeros((3, 4, 2))
    c0 = np.ones((3, 4, 2))
    valid = np.zeros((3, 4), dtype=bool)
    valid[1, 2] = True
    out = predicted_repulsion(p, c0, np.zeros_like(c0), np.zeros_like(c0), valid, 1.0, 1.0, params)
    assert out.shape == (3, 4, 2)
    assert np.count_nonzero(np.any(out != 0, axis=-1)) == 1


def _fit_trace_numpy(pos, times, count, now):
    """The numpy form fit_trace had before its compiled kernel: the reference it must equal."""
    slots = np.arange(times.shape[-1])
    tau = np.where(slots < count[..., None], times - np.asarray(now, dtype=float)[..., None], 0.0)
    p0, p1 = pos[..., 0, :], pos[..., 1, :]
    t0, t1 = tau[..., 0], tau[..., 1]
    d01 = t1 - t0
    has2 = (count >= 2) & (np.abs(d01) > 1e-12)
    f01 = np.where(has2[..., None], (p1 - p0) / np.where(has2, d01, 1.0)[..., None], 0.0)
    if pos.shape[-2] >= 3:
        p2, t2 = pos[..., 2, :], tau[..., 2]
        d12, d02 = t2 - t1, t2 - t0
        has3 = has2 & (count >= 3) & (np.abs(d12) > 1e-12) & (np.abs(d02) > 1e-12)
        f12 = (p2 - p1) / np.where(has3, d12, 1.0)[..., None]
        f012 = np.where(has3[..., None], (f12 - f01) / np.where(has3, d02, 1.0)[..., None], 0.0)
    else:
        f012 = np.zeros_like(p0)
    c2 = f012
    c1 = f01 - f012 * (t0 + t1)[..., None]
    c0 = p0 - f01 * t0[..., None] + f012 * (t0 * t1)[..., None]
    valid = (count >= 1)[..., None]
    return np.where(valid, c0, 0.0), np.where(valid, c1, 0.0), np.where(valid, c2, 0.0)


def _random_records(rng, lead, h):
    pos = rng.uniform(-10, 10, (*lead, h, 2))
    pos[..., 1, :] = np.where(rng.random((*lead, 1)) < 0.2, pos[..., 0, :], pos[..., 1, :])  # static
    gaps = rng.choice([0.0, 1.0, 1.0, 2.0, 0.5], (*lead, h))  # 0: coincident times
    times = 50.0 - np.cumsum(gaps, axis=-1)
    return pos, times, rng.integers(0, h + 1, lead)


@pytest.mark.parametrize("h", [2, 3, 5])
def test_compiled_fit_is_bit_identical_to_the_numpy_form(h):
    rng = np.random.default_rng(h)
    for lead in [(), (7,), (3, 4)]:
        pos, times, count = _random_records(rng, lead, h)
        now = rng.uniform(50, 53, lead)
        for got, want in zip(fit_trace(pos, times, count, now), _fit_trace_numpy(pos, times, count, now),
                             strict=True):
            np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("scaling", ["poly", "exp"])
def test_fused_force_is_bit_identical_to_fit_then_repulsion(scaling):
    from foresight.core.prediction import predicted_force

    params = PredictionParams(scaling=scaling)
    rng = np.random.default_rng(11)
    pos, times, count = _random_records(rng, (40,), 3)
    p = rng.uniform(-10, 10, (40, 2))
    p[0] = pos[0, 0]  # the observer on the obstacle: d = 0
    got = predicted_force(p, pos, times, count, 50.0, 6.0, 1.0, params)
    c = fit_trace(pos, times, count, 50.0)
    want = predicted_repulsion(p, *c, count >= 1, 6.0, 1.0, params)
    assert (count == 0).any() and (count >= 1).any()
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(got[count == 0], 0.0)

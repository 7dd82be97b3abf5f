"""The evasive layer (foresight.core.safety, foresight.core.traces): properties, fallbacks, batch = per-robot."""

import math

import numpy as np
import pytest

from foresight.core.control import velocity
from foresight.core.params import Config, ConfigError, SafetyParams, load_config
from foresight.core.perception import Perception
from foresight.core.safety import evade, heading_offsets
from foresight.core.traces import predicted_future, reflect_inside

CFG = Config()


def _perc(pos, obs_pos, obs_time, now=0.0, nbr=None):
    return Perception.build(np.asarray(pos, float), nbr_pos=nbr, obs_pos=np.asarray(obs_pos, float),
                            obs_time=np.asarray(obs_time, float), now=now)


def test_heading_offsets_start_at_the_field_and_widen_symmetrically():
    off = heading_offsets(8)
    assert off[0] == 0.0 and len(off) == 8
    assert np.allclose(np.abs(off), np.array([0, 1, 1, 2, 2, 3, 3, 4]) * math.pi / 4)
    assert off[1] > 0 > off[2]
    assert len(set(np.round(np.mod(off, 2 * math.pi), 9))) == 8  # each direction once


def test_no_obstacle_or_a_harmless_one_gives_the_paper_field_bit_for_bit():
    pos = np.array([1.0, 2.0])
    nbr = np.array([[2.0, 2.5], [0.0, 1.0]])
    p0 = _perc(pos, np.zeros((0, 3, 2)), np.zeros((0, 3)), nbr=nbr)
    assert np.array_equal(velocity(p0, CFG, "safe"), velocity(p0, CFG, "pred"))
    # an obstacle 7 away, moving away at speed 0.66
    far = [[[8.0, 2.0], [7.34, 2.0], [6.68, 2.0]]]
    p1 = _perc(pos, far, [[0.0, -1.0, -2.0]], nbr=nbr)
    assert np.array_equal(velocity(p1, CFG, "safe"), velocity(p1, CFG, "pred"))


def _headon():
    """A robot at the origin whose field points at an obstacle rushing at it along the x axis."""
    obs = [[[3.0, 0.0], [4.5, 0.0], [6.0, 0.0]]]
    return _perc([0.0, 0.0], obs, [[0.0, -1.0, -2.0]])


def test_a_head_on_obstacle_makes_the_layer_leave_the_field_for_a_clear_heading():
    perc = _headon()
    fut = predicted_future(perc, CFG.safety, CFG.obstacles.turn_radius_min)
    field = np.array([CFG.robot.step, 0.0])  # straight at it
    move, keep, clear = evade(perc.pos, field, fut, perc.obs_mask, CFG.robot.step, CFG.safety)
    _, _, clear_field = evade(perc.pos, field, fut, perc.obs_mask, CFG.robot.step,
                              SafetyParams(margin=0.0))  # margin 0: the field's own clearance
    assert clear_field < CFG.safety.margin and not keep
    assert np.isclose(np.linalg.norm(move), CFG.robot.step)
    assert clear > clear_field


def test_when_no_heading_keeps_the_margin_the_largest_clearance_wins():
    perc = _headon()
    fut = predicted_future(perc, CFG.safety, CFG.obstacles.turn_radius_min)
    field = np.array([CFG.robot.step, 0.0])
    big = SafetyParams(margin=100.0, headings=16)
    _move, keep, clear = evade(perc.pos, field, fut, perc.obs_mask, CFG.robot.step, big)
    clears = []
    for a in heading_offsets(16):
        d = CFG.robot.step * np.array([math.cos(a), math.sin(a)])
        clears.append(evade(perc.pos, d, fut, perc.obs_mask, CFG.robot.step, SafetyParams(margin=0.0))[2])
    assert not keep and np.isclose(clear, max(clears))


def test_the_batched_layer_equals_a_loop_over_robots():
    rng = np.random.default_rng(3)
    R, n, m = 2, 5, 3
    pos = rng.uniform(-3, 3, (R, n, 2))
    obs = rng.uniform(-4, 4, (R, n, m, 3, 2))
    times = np.broadcast_to(np.array([0.0, -1.0, -2.0]), (R, n, m, 3))
    count = rng.integers(0, 4, (R, n, m))
    perc = Perception(pos, np.asarray(0.0), pos[:, None], np.ones((R, n, n), bool), obs, times.copy(), count)
    v = velocity(perc, CFG, "safe")
    for r in range(R):
        for i in range(n):
            nb = np.delete(pos[r], i, axis=0)
            one = Perception(pos[r, i], np.asarray(0.0), nb, np.ones(n - 1, bool), obs[r, i], times[r, i].copy(),
                             count[r, i])
            assert np.allclose(velocity(one, CFG, "safe"), v[r, i], rtol=0, atol=1e-12)


def _circle(ts, radius=3.0, w=0.4):
    return np.stack([radius * np.cos(w * ts), radius * np.sin(w * ts)], -1)


@pytest.mark.parametrize("now", [0.0, 1.5])
def test_the_circle_trace_is_exact_on_uniform_circular_motion_and_at_the_present(now):
    ts = np.array([0.0, -1.0, -2.0])
    perc = _perc([0.0, 0.0], _circle(ts)[None], ts[None], now=now)
    p = SafetyParams(horizon=6, reflect=False)
    fut = predicted_future(perc, p, r_min=2.0)
    assert np.allclose(fut[0], _circle(now + np.arange(7.0)), atol=1e-12)
    par = predicted_future(perc, SafetyParams(horizon=6, reflect=False, trace="parabola"), r_min=2.0)
    assert np.abs(par[0] - _circle(now + np.arange(7.0))).max() > 1.0  # why the circle is the default


def test_a_turn_tighter_than_the_model_allows_is_read_as_a_wall_and_goes_straight():
    # a reflection between the records: p(-2) -> p(-1) along +x, p(-1) -> p(0) along -y
    recs = [[[1.0, -1.0], [1.0, 0.0], [0.0, 0.0]]]
    perc = _perc([5.0, 5.0], recs, [[0.0, -1.0, -2.0]])
    fut = predicted_future(perc, SafetyParams(horizon=3, reflect=False), r_min=2.0)
    assert np.allclose(fut[0], [[1.0, -1.0], [1.0, -2.0], [1.0, -3.0], [1.0, -4.0]])


def test_records_choose_static_constant_velocity_or_the_curve():
    ts = np.array([0.0, -1.0, -2.0])
    perc = _perc([0.0, 0.0], _circle(ts)[None], ts[None])
    one = predicted_future(perc, SafetyParams(horizon=2, records=1, reflect=False), 2.0)
    assert np.allclose(one[0], _circle(ts)[0])
    two = predicted_future(perc, SafetyParams(horizon=2, records=2, reflect=False), 2.0)
    v = _circle(ts)[0] - _circle(ts)[1]
    assert np.allclose(two[0], _circle(ts)[0] + np.arange(3.0)[:, None] * v)


def test_reflect_inside_mirrors_across_the_wall():
    from foresight.core.geometry import make_arena

    arena = make_arena(CFG.arena)
    inside = np.array([[0.0, 0.0], [3.0, 1.0]])
    assert np.array_equal(reflect_inside(inside, arena), inside)
    apothem = CFG.arena.radius * math.cos(math.pi / CFG.arena.sides)
    out = reflect_inside(np.array([[apothem + 0.5, 0.0]]), arena)
    assert np.allclose(out, [[apothem - 0.5, 0.0]])


def test_bound_needs_the_true_future():
    with pytest.raises(ValueError, match="bound"):
        velocity(_headon(), CFG, "bound")


@pytest.mark.parametrize("text, key", [("[safety]\nhorizn = 3\n", "safety.horizn"),
                                       ("[safety]\nrecords = 4\n", "safety.records"),
                                       ("[safety]\ntrace = \"spline\"\n", "safety.trace"),
                                       ("[safety]\ntrace = \"parabola\"\nenvelope = true\n", "safety.envelope"),
                                       ("[delay]\nsteps = -1\n", "delay.steps")])
def test_safety_and_delay_keys_are_checked(tmp_path, text, key):
    f = tmp_path / "c.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_config(f)


def test_first_sight_keeps_away_from_a_once_seen_obstacle_by_how_far_it_may_have_gone():
    """One record, 2 steps old, 3 to the side of the robot's path: static, it is clear; seen
    once with no heading (first_sight "disc"), at 3x it may be 2.64 nearer already, so the layer
    leaves the field and moves away from it. With two records it has a heading: no change."""
    cfg = Config().replace(obstacles__speed_ratio=3.0, safety__first_sight="disc")
    field = np.array([CFG.robot.step, 0.0])
    seen = Perception.build(np.array([5.0, 5.0]), obs_pos=np.array([[[5.0, 8.0], [5.0, 8.0], [5.0, 8.0]]]),
                            obs_time=np.array([[-2.0, -2.0, -2.0]]), obs_count=np.array([1]), now=0.0)
    fut = predicted_future(seen, cfg.safety, cfg.obstacles.turn_radius_min)
    _, keep_static, _ = evade(seen.pos, field, fut, seen.obs_mask, CFG.robot.step, cfg.safety)
    from foresight.core.safety import stale_spread
    w0, w1 = stale_spread(seen, cfg)
    assert np.allclose(w0, 2 * 3.0 * CFG.robot.step) and np.allclose(w1, 3.0 * CFG.robot.step)
    move, keep, _ = evade(seen.pos, field, fut, seen.obs_mask, CFG.robot.step, cfg.safety, w0, w1)
    assert keep_static and not keep and move[1] < 0
    twice = Perception.build(seen.pos, obs_pos=seen.obs_pos, obs_time=np.array([[-2.0, -3.0, -3.0]]),
                             obs_count=np.array([2]), now=0.0)
    assert not stale_spread(twice, cfg)[0].any()
    assert np.array_equal(velocity(twice, cfg, "safe"), velocity(twice, cfg.replace(safety__first_sight="static"), "safe"))

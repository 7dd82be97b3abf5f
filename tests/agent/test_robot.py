"""One robot's decision: exact range, id order, obstacle records, respawn vs place."""

import numpy as np

from agent.robot import Robot, warm_up
from foresight.core.params import Config
from foresight.core.perception import Perception

CFG = Config().replace(run__method="pred")


def test_range_is_exact_and_self_is_ignored():
    r = Robot(3, [0.0, 0.0], CFG, 2)
    rng = CFG.robot.sensing_range
    perc = r.perceive(0, {3: np.array([0.0, 0.0]), 9: np.array([rng, 0.0]), 1: np.array([rng + 1e-9, 0.0]),
                          5: np.array([1.0, 1.0])}, {0: np.array([0.0, rng]), 1: np.array([0.0, rng * 1.01])})
    # neighbours sorted by id: 1, 5, 9; the one just outside the range is masked
    np.testing.assert_array_equal(perc.nbr_pos[:, 0], [rng + 1e-9, 1.0, rng])
    np.testing.assert_array_equal(perc.nbr_mask, [False, True, True])
    np.testing.assert_array_equal(perc.obs_count, [1, 0])


def test_records_accumulate_and_respawn_forgets_but_place_does_not():
    r = Robot(0, [0.0, 0.0], CFG, 1)
    for t in range(3):
        perc = r.perceive(t, {}, {0: np.array([2.0 + t, 0.0])})
    assert perc.obs_count[0] == 3
    np.testing.assert_array_equal(perc.obs_time[0], [2.0, 1.0, 0.0])
    r.place([0.5, 0.0])
    assert r.perceive(3, {}, {0: np.array([5.0, 0.0])}).obs_count[0] == 3
    r.respawn([1.0, 1.0])
    assert r.lives == 2
    np.testing.assert_array_equal(r.pos, [1.0, 1.0])
    assert r.perceive(4, {}, {0: np.array([6.0, 0.0])}).obs_count[0] == 1


def test_empty_world_and_warm_up():
    for method in ("naive", "pred", "voro"):
        cfg = CFG.replace(run__method=method)
        warm_up(cfg)
        r = Robot(0, [0.5, -0.3], cfg, 0)
        perc = r.perceive(0, {}, {})
        assert isinstance(perc, Perception) and perc.obs_pos.shape[0] == 0
        new = r.step(0, {}, {})
        assert new.shape == (2,) and np.all(np.isfinite(new))


def test_without_compensation_the_newest_obstacle_sample_is_taken_for_the_present():
    """Realtime: decide at `now` from samples taken earlier. Compensating evaluates the
    trace at `now`; not compensating acts as if `now` were the newest sample's time."""
    cfg = Config().replace(run__method="pred", obstacles__count=1)
    robots = {c: Robot(0, [5.0, 5.0], cfg.replace(delay__compensate=c), 1) for c in (True, False)}
    for r in robots.values():
        for t in range(3):  # an obstacle coming straight at the robot, sampled at t = 0, 1, 2
            r.observe(float(t), np.array([[9.0 - 0.66 * t, 5.0]]), np.array([True]))
    late = robots[False].decide(4.0, [], np.zeros((0, 2)))
    fresh = Robot(0, [5.0, 5.0], cfg.replace(delay__compensate=True), 1)
    for t in range(3):
        fresh.observe(float(t), np.array([[9.0 - 0.66 * t, 5.0]]), np.array([True]))
    assert np.array_equal(late, fresh.decide(2.0, [], np.zeros((0, 2))))
    assert not np.array_equal(robots[True].decide(4.0, [], np.zeros((0, 2))), late)

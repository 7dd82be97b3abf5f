"""The batch side of issue 10: methods safe and bound, sensing delay, `experiment beyond`."""

import numpy as np
import pytest

from agent.robot import Robot
from foresight.core.params import Config, ConfigError
from orchestrator.fleet.launch import LaunchOptions, launch
from orchestrator.sim.batch import simulate
from orchestrator.sim.delay import DelayedSensing
from orchestrator.sim.dense import MAX_DENSE_ROBOTS

SMALL = Config().replace(run__runs=2, run__robots=12, run__steps=60, run__seed=5, obstacles__count=2,
                         obstacles__speed_ratio=3.0)


def _traj(cfg):
    out = []
    simulate(cfg, trajectory_hook=lambda t, p, o: out.append(p.copy()))
    return np.stack(out)


def test_without_obstacles_safe_and_bound_move_exactly_as_the_paper_method():
    cfg = SMALL.replace(obstacles__count=0)
    ref = _traj(cfg.replace(run__method="pred"))
    assert np.array_equal(_traj(cfg.replace(run__method="safe")), ref)
    assert np.array_equal(_traj(cfg.replace(run__method="bound")), ref)


def test_the_layer_changes_moves_only_near_obstacles_and_bound_sees_the_truth():
    pred = _traj(SMALL.replace(run__method="pred"))
    safe = _traj(SMALL.replace(run__method="safe"))
    assert not np.array_equal(safe, pred)  # it does act at 3x speed
    # the equivalence test's pinned config: the paper's method collides there
    hard = Config().replace(run__runs=1, run__robots=20, obstacles__count=2, run__steps=300, run__seed=2,
                            robot__collision_radius=1.0, obstacles__speed_ratio=3.0)
    ref = simulate(hard.replace(run__method="pred")).collisions.sum()
    assert ref > 0
    assert simulate(hard.replace(run__method="bound")).collisions.sum() < ref


def test_delayed_sensing_sees_the_past_and_compensation_extrapolates_it():
    cfg = SMALL.replace(delay__steps=2, run__robots=3)
    R, n = 1, 3
    v = np.array([[0.3, 0.0], [0.0, -0.2], [0.1, 0.1]])
    pos = lambda t: np.array([[[-2.0, 0.0], [0.0, 2.0], [1.0, -1.0]]]) + t * v  # noqa: E731
    traj = np.arange(10.0)[None, :, None, None] * np.ones((R, 10, 2, 2))
    for comp, expect in ((False, 3), (True, 5)):
        late = DelayedSensing(cfg.replace(delay__compensate=comp), pos(0))
        for t in range(1, 6):
            late.push(pos(t))
        nbr, mask, obs, _sensed, now = late.sense(5, pos(5), traj)
        assert np.allclose(nbr[0, 0], pos(expect)[0]) and now == expect
        assert np.array_equal(obs, traj[:, 3])  # obstacles as they were at t - d
        assert not mask[0, np.arange(n), np.arange(n)].any()


def test_compensated_delay_runs_and_delay_zero_is_the_plain_simulator():
    base = SMALL.replace(run__method="pred")
    assert np.array_equal(_traj(base.replace(delay__compensate=False)), _traj(base))
    a = simulate(base.replace(delay__steps=2, delay__compensate=False))
    b = simulate(base.replace(delay__steps=2, delay__compensate=True))
    assert a.collisions.shape == b.collisions.shape == (2,)


@pytest.mark.parametrize("over", [{"run__method": "bound"}, {"delay__steps": 1}])
def test_the_fleet_refuses_what_only_the_batch_can_do(tmp_path, over):
    cfg = SMALL.replace(**over)
    with pytest.raises(ConfigError, match="batch"):
        Robot(0, [0.0, 0.0], cfg, 2)
    with pytest.raises(ConfigError, match="batch"):
        launch(cfg, LaunchOptions(out_root=tmp_path))


def test_experiment_beyond_writes_tables_and_figures(tmp_path):
    from orchestrator.cli import main

    assert main(["experiment", "beyond", "--quick", "--parts", "fig5,speed", "--runs", "1", "--steps", "30",
                 "--workers", "1", "--out", str(tmp_path), "--no-progress"]) == 0
    for f in ("fig5/table.md", "fig5/table.csv", "fig5/beyond_fig5.png", "speed/beyond_speed.png",
              "speed/collisions.csv", "speed/provenance.json"):
        assert (tmp_path / f).is_file(), f
    assert "safe speed=4.5" in (tmp_path / "speed/table.md").read_text()


def test_the_all_pairs_methods_refuse_a_swarm_too_big_for_them_before_any_work():
    for over in ({"run__method": "safe"}, {"run__method": "naive", "delay__steps": 1}):
        with pytest.raises(ConfigError, match="all-pairs"):
            simulate(Config().replace(run__robots=MAX_DENSE_ROBOTS + 1, run__steps=1, **over))

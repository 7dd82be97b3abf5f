"""Batch simulator: determinism, common random numbers, run splitting, respawn semantics."""

import numpy as np
import pytest

from foresight.core.geometry import make_arena
from foresight.core.params import Config
from orchestrator.sim.batch import simulate
from orchestrator.sim.experiments import Variant, run_variants

SMALL = Config().replace(run__robots=20, obstacles__count=2, run__steps=120, run__runs=3, run__seed=5)


def _states(cfg, run_ids=None):
    rob, obs = [], []
    res = simulate(cfg, run_ids, trajectory_hook=lambda t, p, o: (rob.append(p.copy()), obs.append(o.copy())))
    return res, np.stack(rob), np.stack(obs)


@pytest.mark.parametrize("method", ["voro", "naive", "pred"])
def test_same_seed_same_result(method):
    cfg = SMALL.replace(run__method=method)
    a, ra, _ = _states(cfg)
    b, rb, _ = _states(cfg)
    np.testing.assert_array_equal(ra, rb)
    np.testing.assert_array_equal(a.events, b.events)


def test_results_do_not_depend_on_how_runs_are_split():
    cfg = SMALL.replace(run__method="pred")
    whole, rw, _ = _states(cfg, [0, 1, 2])
    part, rp, _ = _states(cfg, [2])
    np.testing.assert_array_equal(rw[:, 2], rp[:, 0])
    np.testing.assert_array_equal(whole.collisions[2:], part.collisions)


def test_every_method_sees_the_same_obstacles_and_starts():
    states = {m: _states(SMALL.replace(run__method=m)) for m in ("voro", "naive", "pred")}
    _, r0, o0 = states["voro"]
    for m in ("naive", "pred"):
        _, r, o = states[m]
        np.testing.assert_array_equal(o, o0)  # common random numbers
        np.testing.assert_array_equal(r[0], r0[0])
    assert not np.array_equal(states["naive"][1][-1], r0[-1])  # but the robots behave differently


def test_two_phase_step_moves_every_robot_by_at_most_one_step():
    cfg = SMALL.replace(run__method="naive")
    res, rob, _ = _states(cfg)
    moved = np.linalg.norm(np.diff(rob, axis=0), axis=-1)  # (T, R, n)
    respawned = np.zeros_like(moved, dtype=bool)
    for run, step, robot, _ in res.events:
        respawned[step - 1, run, robot] = True
    assert np.all(moved[~respawned] <= cfg.robot.step + 1e-9)
    assert np.all(make_arena(cfg.arena).inside(rob, margin=-1e-9))


def test_collisions_respawn_at_a_corner():
    # a big collision radius makes collisions certain within a short run
    cfg = SMALL.replace(run__method="voro", robot__collision_radius=1.5, run__steps=60)
    res, rob, _obs = _states(cfg)
    assert len(res.events) > 0
    assert res.collisions.sum() == len(res.events)
    arena = make_arena(cfg.arena)
    corners = arena.corners(cfg.spawn.corner_inset)
    for run, step, robot, _ in res.events:
        p = rob[step, run, robot]
        assert np.min(np.linalg.norm(corners - p, axis=1)) <= cfg.spawn.corner_jitter + 0.06


def test_run_variants_parallel_equals_serial():
    variants = [Variant("Naiv", "naive", family="naive"), Variant("poly", "pred", (("prediction.eta", 0.6),), family="poly")]
    base = Config().replace(run__robots=15, obstacles__count=2)
    serial = run_variants(variants, base, runs=3, steps=40, seed=9, workers=1)
    parallel = run_variants(variants, base, runs=3, steps=40, seed=9, workers=2)
    for v in variants:
        a, b = serial.results[v.label], parallel.results[v.label]
        np.testing.assert_array_equal(a.run_ids, b.run_ids)
        np.testing.assert_array_equal(a.collisions, b.collisions)
        np.testing.assert_array_equal(a.final_positions, b.final_positions)
        np.testing.assert_array_equal(a.potential["V"], b.potential["V"])

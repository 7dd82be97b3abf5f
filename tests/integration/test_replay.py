"""A fleet run's recording is a replay of its run directory: it must show exactly what the
agents saw and fitted, i.e. what the batch simulator's observer sees for the same seed."""

import numpy as np
import pytest

from foresight.core.params import Config
from orchestrator.fleet.launch import LaunchOptions, launch
from orchestrator.sim.batch import simulate
from orchestrator.view.render import load
from orchestrator.view.replay import record_run, replay_run

pytestmark = pytest.mark.timeout(180)


def test_replay_of_a_fleet_run_equals_the_batch_observer(tmp_path):
    cfg = Config().replace(run__robots=8, obstacles__count=2, run__steps=60, run__method="pred", run__seed=6,
                           run__runs=1, robot__collision_radius=1.0, obstacles__speed_ratio=3.0)
    summary = launch(cfg, LaunchOptions(out_root=tmp_path, run_id="rep"))
    run_dir = tmp_path / "rep"

    seen = {}
    simulate(cfg, observer=lambda step, st: seen.__setitem__(step, st))
    _, states = replay_run(run_dir)
    replayed = {st.step: st for st in states}
    assert sorted(replayed) == sorted(seen) == list(range(61))
    n_hits = 0
    for t, b in seen.items():
        r = replayed[t]
        np.testing.assert_allclose(r.robots, b.robots, atol=1e-9)
        np.testing.assert_allclose(r.obstacles, b.obstacles, atol=1e-12)
        np.testing.assert_array_equal(r.collisions, b.collisions)
        n_hits += len(r.collisions)
        if b.predictions is not None:
            np.testing.assert_array_equal(r.predictions.index, b.predictions.index)
            for k in ("c0", "c1", "c2", "tau"):
                np.testing.assert_allclose(getattr(r.predictions, k), getattr(b.predictions, k), atol=1e-9)
    assert n_hits == summary["collisions"]

    out = record_run(run_dir, tmp_path / "rep.mcap")
    rec = load(out, every=1)
    assert len(rec.steps) == 61
    np.testing.assert_allclose(rec.robots[-1], seen[60].robots[0], atol=1e-4)  # float32 in the file

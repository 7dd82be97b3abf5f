"""THE acceptance test: a lockstep distributed run (router + world + 20 agent processes over
real Zenoh, with the launch default: credentials per node and the router's access control)
equals the batch simulator: n = 20, m = 2, 300 ticks, each fleet method (the paper's three
and "safe"); every robot position at every tick bit for bit and the same collision events.
"""

import json
import time

import numpy as np
import pytest

from foresight.core.nodeopts import WorldOptions
from foresight.core.params import Config
from orchestrator.fleet.launch import LaunchOptions, launch
from orchestrator.sim.batch import simulate
from tests.procs import wait_gone

# Pinned so that each method collides a few times in 300 ticks (respawns are exercised).
CFG = Config().replace(run__runs=1, run__robots=20, obstacles__count=2, run__steps=300, run__seed=2,
                       robot__step=0.44, robot__collision_radius=1.0, obstacles__speed_ratio=3.0)


@pytest.mark.timeout(300)
@pytest.mark.parametrize("method", ["naive", "pred", "voro", "safe"])
def test_distributed_lockstep_equals_batch(method, tmp_path):
    # "safe" at its default margin (1.6) dodges everything here; at 0.8 it collides 3 times
    cfg = CFG.replace(run__method=method, **({"safety__margin": 0.8} if method == "safe" else {}))
    traj = []
    res = simulate(cfg, trajectory_hook=lambda t, p, o: traj.append(p[0].copy()))
    expected_events = [tuple(e[1:]) for e in res.events.tolist()]
    assert expected_events, "the configuration must make collisions happen"

    pids = []
    t0 = time.monotonic()
    summary = launch(cfg, LaunchOptions(out_root=tmp_path, run_id=f"eq-{method}", world=WorldOptions(
                                        move_deadline=60.0, pose_deadline=30.0, ready_deadline=60.0)),
                     progress=lambda info: pids.extend(info.get("pids", {}).values()))
    wall = time.monotonic() - t0
    assert wait_gone(pids, 10) == []  # every child has ended

    run_dir = tmp_path / f"eq-{method}"
    ours = np.load(run_dir / "trajectory.npz")["robots"]
    assert ours.shape == (301, 20, 2) and not np.isnan(ours).any()
    diff = float(np.max(np.abs(ours - np.stack(traj))))
    events = [(e["tick"], e["robot"], e["obstacle"])
              for e in map(json.loads, (run_dir / "events.jsonl").read_text().splitlines())
              if e["event"] == "collision"]
    print(f"\n{method}: max |distributed - batch| = {diff:.3g} over all 301 ticks, "
          f"{len(events)} collisions (batch {len(expected_events)}), wall {wall:.1f} s, "
          f"{summary['ticks_per_second']} ticks/s, startup {summary['startup_seconds']} s")
    assert summary["auth"] is True  # the default: every node logged in, the router's ACL enforced
    assert diff == 0.0  # bit for bit, with the roles enforced
    assert events == expected_events
    assert summary["collisions"] == len(expected_events) and summary["agents_lost"] == 0
    assert summary["invalid_moves"] == 0  # the move judge passes every honest move
    assert set(summary["exit_codes"].values()) == {0}
    assert summary["mean_potential"] == pytest.approx(float(res.potential["V"].mean()), rel=1e-9)
    for name in ("config.json", "provenance.json", "summary.json", "events.jsonl", "world.json"):
        assert (run_dir / name).is_file()

"""The constant-density bench and experiment (issue 11); no timing is checked."""

import json

import numpy as np
import pytest

from foresight.core.params import Config
from orchestrator.sim.experiments import run_experiment
from orchestrator.sim.scale import DEFAULT_SIZES, density_overrides, markdown, run_one, scale_config
from orchestrator.sim.scale_experiment import SCALE, SCALE_QUICK, ScaleProtocol, scale_experiment


@pytest.mark.parametrize("n", DEFAULT_SIZES)
def test_the_bench_runs_the_density_the_all_pairs_rows_ran(n):
    """The "before" rows spelled the density out; [density] robots = 80 derives the same."""
    ours = scale_config("pred", n, 10, 1, 0, False)
    theirs = Config().replace(**density_overrides(n))
    assert (ours.arena, ours.obstacles, ours.run.robots) == (theirs.arena, theirs.obstacles, theirs.run.robots)


def test_bench_child_reports_a_row():
    row = run_one("naive", 80, 5, 1, 0, timeout=300)
    assert (row["n"], row["m"], row["steps"], row["runs"], row["full_potential"]) == (80, 3, 5, 1, False)
    assert row["wall_s"] > 0 and row["peak_rss_mib"] >= row["base_rss_mib"] > 0
    assert "| naive | 80 | 3 | 18.0 | no |" in markdown([row])


def test_protocols_give_small_swarms_more_runs():
    assert [SCALE.runs(n) for n in SCALE.sizes] == [128, 32, 8, 2, 1]
    assert [SCALE_QUICK.runs(n) for n in SCALE_QUICK.sizes] == [64, 16, 4, 1]
    labels = [v.label for v in SCALE_QUICK.variants()]
    assert len(labels) == len(set(labels)) == 3 * len(SCALE_QUICK.sizes)


def test_scale_experiment_rates_and_report(tmp_path):
    proto = ScaleProtocol(sizes=(20, 80), steps=40, big_runs=1)
    res = run_experiment(scale_experiment(proto, proto), Config().replace(robot__collision_radius=1.5), seed=3)
    assert res.experiment.name == "scale" and res.runs == 1 and res.steps == 40
    rows = res.rows()
    assert len(rows) == 6
    for r in rows:
        v = next(v for v in res.variants if v.label.startswith(r["label"]) and v.x == r["n"])
        got = res.results[v.label]
        assert r["runs"] == proto.runs(r["n"]) == len(got.collisions)
        assert r["collisions"] == int(got.collisions.sum())
        assert r["rate"] == pytest.approx(r["collisions"] / (r["n"] * r["runs"] * 40 / 1000))
        assert r["rate_lo"] <= r["rate"] <= r["rate_hi"]
        cfg = res.configs[v.label]
        assert (cfg.density.robots, cfg.run.full_potential) == (80, False)
        assert np.isnan(got.potential["V"]).all() and np.isfinite(got.potential["V_sensed"]).all()
    assert sum(r["collisions"] for r in rows) > 0, "the configuration must make collisions happen"
    files = res.write(tmp_path / "scale")
    table = files["table_md"].read_text()
    assert "| 20 | 1 | 9.0 | 4 × 40 |" in table and "| 80 | 3 | 18.0 | 1 × 40 |" in table
    prov = json.loads(files["provenance"].read_text())
    assert prov["experiment"] == "scale" and prov["protocol"]["runs"] == {"20": 4, "80": 1}
    assert files["figure"].stat().st_size > 10_000
    assert not (tmp_path / "scale" / "potential.npz").exists()  # the full-range potential is not sampled

"""The world-alone bench runs the node's real per-tick code (no timings are checked)."""

from world.bench import bench_world, markdown


def test_world_bench_runs_the_per_tick_parts():
    row = bench_world(40, 5)
    assert (row["n"], row["m"], row["ticks"]) == (40, 2, 5)
    # one cell message per occupied cell and tick; every robot is in one
    assert 1 <= row["cell_messages_per_tick"] <= 40 + 2
    assert row["tick_cpu_ms"] > 0 and row["ticks_per_s_wall"] > 0
    assert "| 40 | 2 |" in markdown([row])

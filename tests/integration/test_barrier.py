"""The tick barriers of `foresight bench fleet` with real processes: a router, a coordinator
and N echoes (orchestrator/fleet/barrier.py, orchestrator/fleet/traffic.py). No timing is asserted, only that
they complete, count what they were sent, and end every process they start."""

import json
import subprocess
import sys

import pytest

from foresight.core.params import Config
from orchestrator.fleet.bench import run_barrier
from orchestrator.fleet.layout import fleet_layout
from orchestrator.fleet.supervise import Fleet, read_line
from orchestrator.fleet.traffic import cells_of
from tests.procs import wait_gone

pytestmark = pytest.mark.timeout(180)

N, TICKS = 6, 30


def _run(tmp_path, layout_path=None, handoff="ring"):
    """Start router + coordinator + N echoes; return (the coordinator's result, every pid, exit codes)."""
    extra = [] if layout_path is None else ["--layout", str(layout_path)]
    with Fleet(tmp_path / "run") as fleet:
        endpoint = fleet.start_router()
        coord = fleet.start("coordinator", "orchestrator.fleet.barrier",
                            ["coordinator", "--run", "bt", "--connect", endpoint, "-n", str(N),
                             "--ticks", str(TICKS), "--warmup", "2", "--startup-timeout", "90", *extra],
                            capture_stdout=True)
        echoes = [fleet.start(f"echo-{i}", "orchestrator.fleet.barrier",
                              ["echo", "--run", "bt", "--connect", endpoint, "--id", str(i),
                               "--handoff", handoff, *extra]) for i in range(N)]
        pids = [c.pid for c in fleet.children]
        first = read_line(coord.popen, 90)
        assert json.loads(first)["running"] == N, first
        result = json.loads(read_line(coord.popen, 90))
        # the end tick ends every echo and the coordinator on their own, before the Fleet would
        assert wait_gone([coord.pid, *(e.pid for e in echoes)], 30) == []
        codes = [c.popen.poll() for c in (coord, *echoes)]
    assert wait_gone(pids, 30) == []  # the router too, ended by PID on leaving the Fleet
    return result, codes


@pytest.fixture
def layout_file(tmp_path):
    path = tmp_path / "layout.json"
    path.write_text(json.dumps(fleet_layout(Config().replace(run__robots=N, obstacles__count=3, run__seed=0))))
    return path


def test_bare_barrier_completes_with_one_delivery_per_echo_and_tick(tmp_path):
    res, codes = _run(tmp_path)
    assert "error" not in res, res
    assert res["ticks"] == TICKS and res["robots"] == N and res["traffic"] == "bare"
    assert res["deliveries_per_agent_per_tick"] == 1.0
    assert codes == [0] * (N + 1)


@pytest.mark.parametrize("handoff", ["ring", "inbox"])
def test_same_traffic_barrier_delivers_the_cells_around_each_echo(tmp_path, layout_file, handoff):
    res, codes = _run(tmp_path, layout_file, handoff)
    assert "error" not in res, res
    assert res["ticks"] == TICKS and res["traffic"] == "cells"
    layout = json.loads(layout_file.read_text())
    occupied = {(c[0], c[1]) for c in cells_of(layout)}
    assert res["cells"] == len(occupied)
    # each echo takes in the tick plus the state of every occupied cell of its 3x3 block, exactly
    size = layout["cell_size"]
    expect = 0
    for x, y in layout["robots"]:
        cx, cy = int(x // size), int(y // size)
        expect += 1 + sum((cx + dx, cy + dy) in occupied for dx in (-1, 0, 1) for dy in (-1, 0, 1))
    assert res["deliveries_per_agent_per_tick"] == round(expect / N, 2)
    assert res["deliveries_per_agent_per_tick"] > 1
    # the tick names the cells, and their states were sent before it: nobody waits or misses one
    assert res["late_ticks"] == 0 and res["missing_cell_states"] == 0
    assert res["cpu_ms_per_echo_tick"] > 0
    assert codes == [0] * (N + 1)


def test_the_bench_runs_the_same_traffic_barrier(tmp_path):
    cfg = Config().replace(run__robots=N, obstacles__count=3, run__seed=0)
    row = run_barrier(N, TICKS, tmp_path, timeout=90, layout=fleet_layout(cfg))
    assert row["deliveries_per_agent_tick"] > 1 and row["late_ticks"] == 0
    assert row["ticks_per_second"] > 0 and row["memory_mib"] is not None and row["cpu_ms_per_agent_tick"] > 0


def test_bench_fleet_command_runs_the_three_of_them(tmp_path):
    """`foresight bench fleet` end to end, small: bare barrier, same-traffic barrier, fleet."""
    out = tmp_path / "bench.json"
    p = subprocess.run([sys.executable, "-m", "orchestrator", "bench", "fleet", "--robots", "4", "--steps", "15",
                        "--barrier-ticks", "20", "--cell-size", "16.000016", "--timeout", "120", "--out", str(out)],
                       capture_output=True, text=True, timeout=170, cwd=tmp_path)
    assert p.returncode == 0, p.stderr[-2000:]
    (row,) = json.loads(out.read_text())["rows"]
    assert row["barrier"]["deliveries_per_agent_tick"] == 1.0
    assert row["traffic"]["deliveries_per_agent_tick"] > 1 and row["traffic"]["late_ticks"] == 0
    assert row["fleet"]["move_misses"] == 0
    assert row["percent_of_barrier"] > 0 and row["percent_of_traffic"] > 0
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("| 4 |")]
    assert [ln.split(" | ")[1] for ln in lines] == ["bare barrier", "same-traffic barrier", "fleet"]

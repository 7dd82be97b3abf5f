"""The launcher ends every child, by PID, whatever way it stops: SIGTERM, Ctrl-C, its own
death (SIGKILL: the children's PR_SET_PDEATHSIG), or an exception inside `launch`."""

import json
import os
import signal
import subprocess
import sys

import pytest

from foresight.core.params import Config
from orchestrator.fleet.launch import LaunchOptions, launch
from tests.procs import alive, lines, wait_gone

pytestmark = pytest.mark.timeout(120)


def _start_endless_launch(tmp_path):
    p = subprocess.Popen([sys.executable, "-m", "orchestrator", "launch", "--robots", "3", "--obstacles", "1",
                          "--steps", "1000000", "--method", "naive", "--json", "--out", str(tmp_path)],
                         cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    pids = []
    try:
        for info in map(json.loads, lines(p.stdout, 90)):
            if info["event"] == "started":
                pids = list(info["pids"].values())
            elif info["event"] == "tick" and info["tick"] >= 2:
                return p, pids
        raise AssertionError("the fleet never ticked")
    except BaseException:
        _kill_all(p, pids)
        raise


def _kill_all(p, pids):
    for pid in [p.pid, *pids]:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    p.wait(10)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_to_the_launcher_ends_every_child(tmp_path, sig):
    p, pids = _start_endless_launch(tmp_path)
    try:
        assert len(pids) == 6 and all(alive(pid) for pid in pids)  # router, world, spawner, 3 agents
        p.send_signal(sig)
        assert p.wait(60) == 130
        assert wait_gone(pids, 30) == []
    finally:
        _kill_all(p, pids)


def test_children_die_with_a_killed_launcher(tmp_path):
    p, pids = _start_endless_launch(tmp_path)
    try:
        p.kill()
        p.wait(10)
        assert wait_gone(pids, 30) == []  # PR_SET_PDEATHSIG
    finally:
        _kill_all(p, pids)


def test_an_exception_inside_launch_ends_every_child(tmp_path):
    pids = []

    def progress(info):
        if info["event"] == "started":
            pids.extend(info["pids"].values())
        elif info["tick"] >= 2:
            raise RuntimeError("boom")

    cfg = Config().replace(run__robots=3, obstacles__count=1, run__steps=100000, run__method="naive")
    with pytest.raises(RuntimeError, match="boom"):
        launch(cfg, LaunchOptions(out_root=tmp_path), progress=progress)
    assert len(pids) == 6 and wait_gone(pids, 30) == []


def test_the_command_runs_a_small_fleet_and_writes_the_run_directory(tmp_path, capsys):
    from orchestrator.cli import main

    assert main(["launch", "--robots", "3", "--obstacles", "1", "--steps", "30", "--method", "voro",
                 "--seed", "4", "--out", str(tmp_path), "--run-id", "cmd", "--json",
                 "--set", "robot.collision_radius=0.5"]) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert lines[0]["event"] == "started" and lines[-1]["event"] == "summary"
    summary = json.loads((tmp_path / "cmd" / "summary.json").read_text())
    assert summary == {k: v for k, v in lines[-1].items() if k != "event"}
    for key in ("method", "robots", "obstacles", "steps", "seed", "mode", "collisions", "mean_potential",
                "agents_lost", "agents_replaced", "ticks_per_second"):
        assert key in summary
    assert (summary["method"], summary["robots"], summary["steps"], summary["ticks"]) == ("voro", 3, 30, 30)
    config = json.loads((tmp_path / "cmd" / "config.json").read_text())
    assert config["robot"]["collision_radius"] == 0.5
    assert json.loads((tmp_path / "cmd" / "provenance.json").read_text())["git"]["revision"]
    assert main(["launch", "--out", str(tmp_path), "--set", "robot.nope=1"]) == 2


def test_launch_can_use_an_existing_router(tmp_path):
    from orchestrator.fleet.supervise import Fleet

    with Fleet(tmp_path / "own") as fleet:
        endpoint = fleet.start_router()
        router_pid = fleet.children[0].pid
        pids = []
        cfg = Config().replace(run__robots=2, obstacles__count=1, run__steps=10, run__method="naive")
        summary = launch(cfg, LaunchOptions(out_root=tmp_path, router=endpoint),
                         progress=lambda info: pids.extend(info.get("pids", {}).values()))
        assert summary["router"] == endpoint and summary["ticks"] == 10
        assert "router" not in summary["exit_codes"] and alive(router_pid)  # not ours to end
        assert wait_gone(pids, 10) == []
    assert wait_gone([router_pid], 10) == []


def test_exec_spawn_runs_one_python_per_agent(tmp_path):
    """--spawn exec: no zygote, every agent its own `python -m agent` (what compose runs)."""
    pids = []
    cfg = Config().replace(run__robots=3, obstacles__count=1, run__steps=15, run__method="pred")
    summary = launch(cfg, LaunchOptions(out_root=tmp_path, run_id="exec", spawn="exec"),
                     progress=lambda info: pids.extend(info.get("pids", {}).values()))
    assert summary["ticks"] == 15 and summary["spawn"] == "exec"
    assert set(summary["exit_codes"]) == {"router", "world", "agent-0", "agent-1", "agent-2"}
    assert set(summary["exit_codes"].values()) == {0}
    assert summary["fleet_up_seconds"] > 0 and wait_gone(pids, 10) == []

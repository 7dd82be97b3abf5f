"""Infrastructure faults of a single-host launch, with real processes (docs/protocol.md, "Faults"):

- the router killed and started again on its endpoint: every session reconnects by itself
  (Zenoh 1.10 clients retry their router); the robots behind it are lost, each once, and
  with --replace-lost replaced, so the run completes; without, it fails, "every robot was lost";
- the world stopped (SIGSTOP): the agents give up within their bound, the launcher ends the
  run after its world grace and the summary says "failed", why, and the last tick;
- the world killed: the agents give up within their bound, the summary says "failed".
(A killed launcher leaves "running": tests/integration/test_launch.py.)
"""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest

from foresight.core.nodeopts import AgentOptions, WorldOptions
from foresight.core.params import Config
from orchestrator.fleet.launch import LaunchError, LaunchOptions, launch
from tests.procs import end, kill_and_restart, wait_gone

BASE = Config().replace(run__runs=1, obstacles__count=2, run__seed=3, run__method="naive", run__robots=4,
                        run__steps=200)
AT = 10
DEADLINES = WorldOptions(move_deadline=2.0, pose_deadline=1.0, max_missed=2)
AGENTS = AgentOptions(world_grace=3.0)  # an agent gives up 3 s after the world's token went


class At:
    """progress: at the launcher's tick AT, action(started) once."""

    def __init__(self, action):
        self.action, self.started, self.fired, self.t = action, None, None, None

    def __call__(self, info):
        if info["event"] == "started":
            self.started = info
        elif self.fired is None and info["event"] == "tick" and info["tick"] >= AT:
            self.fired = info["tick"]
            self.t = time.monotonic()
            self.action(self.started)


def agent_exits(run_dir: Path) -> dict[int, str]:
    return {s["id"]: s["exit"] for s in map(json.loads, map(Path.read_text, (run_dir / "agents").glob("agent-*.json")))}


@pytest.mark.timeout(240)
@pytest.mark.parametrize("replace", [True, False], ids=["replaced", "not-replaced"])
def test_a_restarted_router_loses_its_robots_once_and_replacements_carry_the_run(tmp_path, replace):
    again = {}

    def restart(started):  # the same command: the same endpoint, users, ACL
        p, ready = kill_and_restart(started["pids"]["router"], tmp_path / "router-again.log")
        again.update(popen=p, ready=ready)

    at = At(restart)
    run = f"router-restart-{'r' if replace else 'n'}"
    try:
        summary = launch(BASE, LaunchOptions(out_root=tmp_path, run_id=run, replace_lost=replace, world=DEADLINES,
                                             agent=AGENTS), progress=at)
    finally:
        end(again.get("popen"))  # the test's own router: ended by the test, by PID
    assert again["ready"].startswith("READY"), again
    assert wait_gone(at.started["pids"].values(), 10) == []
    lost = [e["robot"] for e in summary["lost"]]
    print(f"\nrouter restarted at tick {at.fired}: {summary['status']}, lost {summary['lost']}, "
          f"replaced {summary['agents_replaced']}, exits {agent_exits(tmp_path / run)}")
    assert lost and len(lost) == len(set(lost)) == summary["agents_lost"]  # each loss once
    assert {e["reason"] for e in summary["lost"]} <= {"liveliness", "deadline"}
    assert summary["ticks"] == BASE.run.steps and summary["exit_codes"]["world"] == 0  # the world went on
    if replace:
        assert summary["status"] == "complete"
        assert summary["agents_replaced"] == len(lost)  # one replacement per loss, through the new router
    else:
        assert summary["status"] == "failed" and summary["reason"] == "every robot was lost"
        assert summary["agents_lost"] == BASE.run.robots


@pytest.mark.timeout(180)
def test_a_stopped_world_ends_the_run_failed_with_the_reason_and_the_last_tick(tmp_path):
    at = At(lambda started: os.kill(started["pids"]["world"], signal.SIGSTOP))
    o = LaunchOptions(out_root=tmp_path, run_id="world-stopped", world=DEADLINES, agent=AGENTS, world_grace=8.0)
    with pytest.raises(LaunchError, match="liveliness token was gone for 8 s"):
        launch(BASE, o, progress=at)
    waited = time.monotonic() - at.t
    assert wait_gone(at.started["pids"].values(), 10) == []  # the stopped world too: woken and ended
    s = json.loads((tmp_path / "world-stopped" / "summary.json").read_text())
    assert s["status"] == "failed" and "liveliness token was gone" in s["reason"], s
    assert s["last_tick"] >= AT
    # bounded: the lease (3 s) + the launcher's grace (8 s), with room for a loaded machine
    assert waited < 3 + 8 + 15, waited
    # every agent gave up by itself, its own grace after the world's token went
    assert set(agent_exits(tmp_path / "world-stopped").values()) == {"world gone"}


@pytest.mark.timeout(180)
def test_a_killed_world_makes_every_agent_give_up_within_its_grace(tmp_path):
    at = At(lambda started: os.kill(started["pids"]["world"], signal.SIGKILL))
    with pytest.raises(LaunchError, match="the world exited with -9"):
        launch(BASE, LaunchOptions(out_root=tmp_path, run_id="world-killed", agent=AGENTS,
                                   agent_grace=AGENTS.world_grace + 10), progress=at)
    agents = [pid for name, pid in at.started["pids"].items() if name.startswith("agent")]
    assert wait_gone(agents, 10) == []
    s = json.loads((tmp_path / "world-killed" / "summary.json").read_text())
    assert s["status"] == "failed" and s["last_tick"] >= AT
    assert set(agent_exits(tmp_path / "world-killed").values()) == {"world gone"}

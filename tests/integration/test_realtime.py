"""The realtime clock on real fleets: every node on its own period, samples with sender time.

Timings are not pass/fail here (the machine is shared, its speed unknown): the tests check
that the run is complete and consistent, that the rates and data ages are reported, and the
causal bounds that hold whatever the load (a neighbour's pose is never used after it
expired). What the loops do period by period is tested on a clock the test moves
(tests/agent, tests/world).
"""

import json

import numpy as np
import pytest

from foresight.core.nodeopts import WorldOptions
from foresight.core.params import Config
from orchestrator.fleet.faults import parse_plan
from orchestrator.fleet.launch import LaunchOptions, launch
from tests.procs import wait_gone

pytestmark = pytest.mark.timeout(240)

CFG = Config().replace(run__runs=1, run__robots=8, obstacles__count=3, run__steps=120, run__seed=0,
                       run__method="pred", robot__collision_radius=1.0, obstacles__speed_ratio=3.0)
RATE = 20.0
EPS = 0.02  # s: see the stopped robot's bound below


def _run(tmp_path, run_id, cfg, plan=None, world=None, **opts):
    """world: the world's options beyond the realtime clock at RATE; opts: the launcher's."""
    pids = []
    faults = parse_plan(plan, f"{run_id}.toml").resolve(cfg.run.robots, "realtime") if plan else None
    world = WorldOptions(clock="realtime", rate=RATE, **(world or {}))
    summary = launch(cfg, LaunchOptions(out_root=tmp_path, run_id=run_id, world=world, faults=faults, **opts),
                     progress=lambda info: pids.extend(info.get("pids", {}).values()))
    d = tmp_path / run_id
    events = [json.loads(x) for x in (d / "events.jsonl").read_text().splitlines()]
    agents = {int(p.stem.split("-")[1]): json.loads(p.read_text()) for p in (d / "agents").glob("agent-*.json")}
    assert wait_gone(pids, 30) == []
    return summary, events, agents, np.load(d / "trajectory.npz")


@pytest.mark.parametrize("poses", ["relay", "direct"])
def test_a_realtime_run_reports_its_control_rate_and_the_age_of_its_data(tmp_path, poses):
    summary, events, agents, traj = _run(tmp_path, "rt", CFG, world=dict(poses=poses))
    assert summary["mode"] == "realtime" and summary["ticks"] == CFG.run.steps
    assert set(summary["exit_codes"].values()) == {0} and summary["agents_lost"] == 0
    assert sum(summary["malformed"].values()) == 0 and summary["invalid_moves"] == 0  # the judge passes honest poses
    rate, age = summary["control_rate_hz"], summary["data_age_ms"]
    assert rate["mean"] > 0 and rate["min"] > 0  # (its value is a timing: see the bench, not here)
    assert 0 < age["p50"] <= age["p99"]
    for a in agents.values():
        assert a["ticks"] > 0 and a["control_rate_hz"] > 0 and a["data_age_ms"]["p99"] >= a["data_age_ms"]["p50"]
    robots = traj["robots"]
    assert not np.isnan(robots).any() and np.abs(robots[-1] - robots[0]).max() > 0  # they moved
    hits = [(e["tick"], e["robot"]) for e in events if e["event"] == "collision"]
    assert len(hits) == len(set(hits)) == summary["collisions"] == summary["collisions_heard_distinct"]
    # robots sensed each other, through whichever path carried the poses
    assert any(a["sensed_time"] for a in agents.values())
    respawned = {r for _, r in hits}
    for rid in respawned:  # a hit is a new life for that robot
        assert agents[rid]["lives"] == 1 + sum(1 for _, r in hits if r == rid)


def test_realtime_faults_kill_and_stop_are_detected_and_stale_poses_expire(tmp_path):
    expire = 0.4
    plan = {"action": [{"at_seconds": 1.0, "do": "kill", "robots": [1]},
                       {"at_seconds": 1.5, "do": "stop", "robots": [2]},
                       {"at_seconds": 4.0, "do": "cont", "robots": [2]},
                       {"at": 30, "do": "drop", "robots": [3], "share": 1.0},  # at its 30th period: mute
                       {"at": 10, "until": 60, "do": "delay", "robots": [4], "seconds": 0.05}]}
    world = dict(expire=expire, silent_timeout=1.5, alive_grace=0.5)  # the kill is seen 0.5 s after
    summary, events, agents, _ = _run(tmp_path, "rtf", CFG, plan, world, lease_ms=20000, replace_lost=True,
                                      agent_grace=5.0)
    assert summary["ticks"] == CFG.run.steps
    kill, stop, cont = sorted(summary["faults"], key=lambda r: r["at"])  # the signals
    assert [r["do"] for r in (kill, stop, cont)] == ["kill", "stop", "cont"]
    assert not any("skipped" in r for r in (kill, stop, cont)) and kill["elapsed"] >= 1.0 and stop["elapsed"] >= 1.5
    lost = {e["robot"]: e for e in events if e["event"] == "lost"}
    assert lost[1]["reason"] == "liveliness" and lost[2]["reason"] == "silent" and lost[3]["reason"] == "silent"
    assert set(lost) == {1, 2, 3}  # 4 was late, never silent long
    # (counted in the robot's own periods: 10..59 at most, however many it got to)
    assert agents[3]["faults"]["dropped_out"] > 0 and 0 < agents[4]["faults"]["delayed_out"] <= 50
    joined = [e for e in events if e["event"] == "joined"]
    assert {e["robot"] for e in joined} == {8, 9, 10}  # all three were replaced, with new ids
    # nobody used robot 2's pose once it had expired: its last pose is stamped before the
    # stop's time (taken once the signal was sent), and a pose is used only while younger
    # than `expire`: a causal bound, whatever the load. EPS: the records' rounding (0.1 ms)
    # and the nodes' clocks' offsets to the epoch, each fixed at its node's start (the wall
    # clock may be slewed by up to 0.5 ms/s meanwhile): not a guess of any delay
    users = {rid: a["sensed_time"]["2"] for rid, a in agents.items() if rid != 2 and "2" in a["sensed_time"]}
    assert users, "robot 2 should have had neighbours (pick another seed)"
    assert all(t <= stop["time"] + expire + EPS for t in users.values()), (stop["time"], users)
    assert sum(a["expired"] for a in agents.values()) > 0
    # woken after the world had dropped it, it saw so in the next tick and left
    assert summary["exit_codes"]["agent-2"] == 4 and agents[2]["exit"] == "removed"

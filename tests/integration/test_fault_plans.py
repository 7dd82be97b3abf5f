"""Fault plans on real fleets: real processes, real signals, real message faults.

Each test runs a small lockstep fleet through `launch(..., LaunchOptions(faults=plan))` and
checks the run's own records: the world's events and per-tick timings (world.json,
trajectory.npz), the agents' stats, the orchestrator's summary. Only causal bounds are
checked (a fault happens at or after its tick; a deadline that ran out was waited for), never
how long anything took: the outcome must not depend on the machine's speed or load.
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

# a few collisions in 200 ticks (orchestrator.sim.batch: 6 for seed 0), so respawns happen too
BASE = Config().replace(run__runs=1, run__robots=8, obstacles__count=3, run__steps=200, run__seed=0,
                        run__method="naive", robot__collision_radius=1.0, obstacles__speed_ratio=3.0)


def _run(tmp_path, run_id, cfg, plan, world, **opts):
    """world: the world's options (foresight.core.nodeopts.WorldOptions); opts: the launcher's."""
    pids = []
    plan = parse_plan(plan, f"{run_id}.toml").resolve(cfg.run.robots)
    summary = launch(cfg, LaunchOptions(out_root=tmp_path, run_id=run_id, faults=plan, world=WorldOptions(**world),
                                        **opts),
                     progress=lambda info: pids.extend(info.get("pids", {}).values()))
    d = tmp_path / run_id
    events = [json.loads(x) for x in (d / "events.jsonl").read_text().splitlines()]
    agents = {int(p.stem.split("-")[1]): json.loads(p.read_text()) for p in (d / "agents").glob("agent-*.json")}
    world = json.loads((d / "world.json").read_text())
    ticks = np.load(d / "trajectory.npz")
    assert wait_gone(pids, 30) == []  # every child has ended, the stopped ones too
    return summary, events, agents, world, ticks


def _collisions_are_each_counted_once(summary, events):
    hits = [(e["tick"], e["robot"]) for e in events if e["event"] == "collision"]
    assert len(hits) == len(set(hits))  # no (tick, robot) twice
    assert summary["collisions"] == len(hits) == summary["collisions_heard_distinct"] == summary["collisions_heard"]


def test_killed_agents_are_recorded_replaced_and_never_stall_the_tick(tmp_path):
    plan = {"seed": 3, "action": [{"at": 40, "do": "kill", "robots": [2]},
                                  {"at": 90, "do": "kill", "random": 2}]}
    move_deadline, refill = 3.0, 20.0
    summary, events, _, _, _ = _run(
        tmp_path, "kills", BASE, plan, dict(move_deadline=move_deadline, pose_deadline=1.0), replace_lost=True,
        refill_timeout=refill)
    assert summary["ticks"] == BASE.run.steps  # the run finished
    sent = [r for r in summary["faults"] if "skipped" not in r]
    assert len(sent) == 3 and {r["do"] for r in sent} == {"kill"}
    lost = {e["robot"]: e for e in events if e["event"] == "lost"}
    assert set(lost) == {r["robot"] for r in sent}  # every loss recorded, no other
    for r in sent:  # ... with its tick: killed when the launcher saw tick r["tick"], so lost at it or later
        assert lost[r["robot"]]["reason"] == "liveliness"
        assert r["at"] <= r["tick"] <= lost[r["robot"]]["tick"]
        assert summary["exit_codes"][f"agent-{r['robot']}"] == -9
    joined = [e for e in events if e["event"] == "joined"]
    assert len(joined) == 3 and {e["robot"] for e in joined} == {8, 9, 10}  # replacements, new ids
    for e in joined:
        assert e["tick"] > min(v["tick"] for v in lost.values())
    assert summary["agents_lost"] == 3 and summary["agents_replaced"] == 3
    assert {c for n, c in summary["exit_codes"].items() if n.startswith("agent-r")} == {0}
    # liveliness made every loss immediate: no move deadline ran out, and the run went on to
    # its end (the refill waits ended when the replacements joined)
    assert summary["move_misses"] == 0
    _collisions_are_each_counted_once(summary, events)


def test_a_stopped_agent_is_detected_and_its_neighbours_stop_using_it(tmp_path):
    cfg = BASE.replace(run__robots=6, run__steps=150, run__seed=4)
    plan = {"action": [{"at": 30, "do": "stop", "robots": [2]}, {"at": 60, "do": "cont", "robots": [2]}]}
    deadline = 1.0
    # a long lease, so the move deadline (not the transport lease) is what catches the hang
    summary, events, agents, world, _ = _run(
        tmp_path, "stop", cfg, plan, dict(move_deadline=deadline, pose_deadline=0.4, max_missed=2), lease_ms=20000,
        agent_grace=5.0)
    assert summary["ticks"] == cfg.run.steps
    stop, cont = summary["faults"]
    assert stop["do"] == "stop" and cont["do"] == "cont" and "skipped" not in stop
    (lost,) = [e for e in events if e["event"] == "lost"]
    assert lost["robot"] == 2 and lost["reason"] == "deadline"
    assert stop["tick"] <= lost["tick"]  # stopped when the launcher saw stop["tick"]: lost at it or later
    assert summary["move_misses"] == 2
    # once the world dropped it, nobody sensed robot 2 again (no stale pose used): lost at
    # tick t means it was still part of tick t (held where it stopped), not of t + 1
    users = {rid: a["sensed"]["2"] for rid, a in agents.items() if rid != 2 and "2" in a["sensed"]}
    assert users, "robot 2 should have had neighbours (pick another seed)"
    assert all(last <= lost["tick"] for _, last in users.values()), users
    assert all(a["last_tick"] == cfg.run.steps - 1 for rid, a in agents.items() if rid != 2)  # they went on
    # it woke up after its removal and left on its own
    assert summary["exit_codes"]["agent-2"] == 4 and agents[2]["exit"] == "removed"
    assert world["max_tick_seconds"] >= deadline  # it did wait for the deadline, and went on
    _collisions_are_each_counted_once(summary, events)


def test_message_faults_delay_and_drop_are_absorbed_by_the_deadlines(tmp_path):
    cfg = BASE.replace(run__robots=6, run__steps=150, run__seed=1)
    delay = 0.15
    plan = {"seed": 5, "action": [
        {"at": 20, "until": 60, "do": "delay", "robots": [1], "seconds": delay},  # slow but in time
        {"at": 30, "do": "drop", "robots": [3], "share": 1.0},  # its moves never arrive
        {"at": 70, "until": 100, "do": "drop", "robots": [4], "share": 0.1, "direction": "in"},
    ]}
    move_deadline = 1.0
    summary, events, agents, _, ticks = _run(
        tmp_path, "msgs", cfg, plan, dict(move_deadline=move_deadline, pose_deadline=0.3, max_missed=2))
    assert summary["ticks"] == cfg.run.steps
    lost = {e["robot"]: e for e in events if e["event"] == "lost"}
    # robot 3 sent nothing from tick 30: held at 30, dropped at 31 by the deadline logic
    assert lost[3]["reason"] == "deadline" and lost[3]["tick"] == 31
    assert agents[3]["faults"]["dropped_out"] >= 2
    # robot 1's moves came 0.15 s late, always within the deadline: never missed, never lost
    assert 1 not in lost and agents[1]["faults"]["delayed_out"] == 40 and agents[1]["ticks"] == cfg.run.steps
    tick_seconds = ticks["tick_seconds"]
    assert float(np.min(tick_seconds[20:60])) >= delay  # ... and the world waited for them
    # robot 4 lost a tenth of what it received for 30 ticks: a tick sat out here and there
    # (a lost tick costs the world a move deadline), a late cell state costs a pose deadline
    assert agents[4]["faults"]["dropped_in"] > 0
    assert set(lost) <= {3, 4} and all(e["reason"] == "deadline" for e in lost.values())
    assert summary["move_misses"] >= 2
    _collisions_are_each_counted_once(summary, events)

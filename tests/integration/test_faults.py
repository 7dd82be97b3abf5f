"""Real processes, real signals, real garbage: the run always finishes and records what happened."""

import json
import os
import signal

import pytest
import zenoh

from foresight import wire
from foresight.bus import BusConfig
from foresight.core.nodeopts import WorldOptions
from foresight.core.params import Config
from orchestrator.fleet.launch import LaunchOptions, launch
from tests.procs import wait_gone

BASE = Config().replace(run__runs=1, obstacles__count=2, run__seed=3, run__method="naive")


AT = 5  # every fault here happens when the launcher sees this tick


class Injector:
    """progress callback: at the launcher's report of tick AT (it reports every tick), does
    `action(info, started)` once. `prepare(started)`, if given, runs at the start (before any
    tick), so that what the action does at AT is only the fault itself."""

    def __init__(self, action, prepare=None):
        self.action, self.prepare, self.started, self.fired_at, self.pids = action, prepare, None, None, []

    def __call__(self, info):
        if info["event"] == "started":
            self.started = info
            self.pids = list(info["pids"].values())
            if self.prepare is not None:
                self.prepare(info)
        elif self.fired_at is None and info["tick"] == AT and not info["final"]:
            self.fired_at = info["tick"]
            self.action(info, self.started)


@pytest.mark.timeout(180)
def test_garbage_on_real_keys_is_counted_and_the_run_completes(tmp_path):
    cfg = BASE.replace(run__robots=6, run__steps=250)
    run = "garbage"
    sessions = []

    def connect(started):
        sessions.append(zenoh.open(BusConfig(mode="client", connect=(started["router"],)).zenoh_config()))

    def inject(info, started):
        (s,) = sessions
        junk = b"\xc1 not msgpack"
        s.put(wire.tick_key(run), junk)
        for cx in range(-3, 3):
            for cy in range(-3, 3):
                s.put(wire.cell_key(run, (cx, cy)), junk if (cx + cy) % 2 else b"\x81\xa1v\x02")  # {"v": 2} only
                s.put(wire.view_key(run, (cx, cy)), b"\x81\xa1v\x02" if (cx + cy) % 2 else junk)  # what robots read
        s.put(wire.move_key(run, 0), junk)
        s.put(f"swarm/{run}/move/zero", junk)
        s.put(wire.move_key(run, 1), b"\x84\xa1v\x01\xa3seq\x01\xa4time\xcb\x7f\xf8\x00\x00\x00\x00\x00\x00\xa1t\x00")
        s.put(wire.event_key(run, "collision"), junk)
        for rid in range(6):
            s.put(wire.respawn_key(run, rid), junk)
        # Last, and answered: the world has taken everything above (one session, one router:
        # in order) and the rest went out before the world's later ticks, so it all lands
        # while the run goes on, however fast it ticks.
        replies = list(s.get(wire.join_key(run), payload=junk, timeout=5.0))
        assert replies and not wire.decode("join_reply", replies[0].ok.payload.to_bytes())["ok"]

    inj = Injector(inject, prepare=connect)
    try:
        # auth off: the garbage comes from a session of its own on every key. With the roles
        # on such a session cannot even connect (tests/integration/test_auth.py); this checks
        # the nodes' own validation, which still stands against a buggy peer that may connect.
        summary = launch(cfg, LaunchOptions(out_root=tmp_path, run_id=run, auth=False), progress=inj)
    finally:
        for s in sessions:
            s.close()
    assert inj.fired_at == AT
    assert summary["ticks"] == cfg.run.steps
    assert set(summary["exit_codes"].values()) == {0}
    m = summary["malformed"]
    assert m["world"] > 0 and m["agents"] > 0 and m["orchestrator"] > 0, m
    assert wait_gone(inj.pids, 10) == []


@pytest.mark.timeout(180)
def test_a_killed_agent_is_recorded_replaced_and_does_not_stall_the_world(tmp_path):
    cfg = BASE.replace(run__robots=8, run__steps=250)

    def kill(info, started):
        os.kill(started["pids"]["agent-3"], signal.SIGKILL)

    inj = Injector(kill)
    summary = launch(cfg, LaunchOptions(out_root=tmp_path, run_id="kill", replace_lost=True,
                                        world=WorldOptions(move_deadline=10.0, pose_deadline=4.0)), progress=inj)
    assert summary["ticks"] == cfg.run.steps  # the run finished
    (lost,) = summary["lost"]
    assert lost["reason"] == "liveliness" and 0 < lost["tick"] < cfg.run.steps
    assert inj.fired_at == AT <= lost["tick"]  # killed once the world had published tick AT
    # the token vanished at once: nobody waited for the deadline (world) or the pose (agents)
    assert summary["move_misses"] == 0 and summary["pose_timeouts"] == 0
    assert summary["exit_codes"]["agent-3"] == -signal.SIGKILL
    assert {c for n, c in summary["exit_codes"].items() if n != "agent-3"} == {0}
    assert summary["agents_lost"] == 1 and summary["agents_replaced"] == 1
    (joined,) = [e for e in map(json.loads, (tmp_path / "kill" / "events.jsonl").read_text().splitlines())
                 if e["event"] == "joined"]
    assert joined["robot"] == 8 and lost["tick"] <= joined["tick"] < cfg.run.steps  # a new id, a new robot
    assert summary["exit_codes"]["agent-r1"] == 0  # the replacement ran to the end
    assert wait_gone(inj.pids, 10) == []


@pytest.mark.timeout(180)
def test_a_hung_agent_costs_at_most_its_deadlines_then_is_dropped(tmp_path):
    cfg = BASE.replace(run__robots=6, run__steps=150)
    deadline = 1.0

    def stop(info, started):
        os.kill(started["pids"]["agent-2"], signal.SIGSTOP)

    inj = Injector(stop)
    # a long lease, so the move deadline (not the transport lease) is what catches the hang
    opts = LaunchOptions(out_root=tmp_path, run_id="hang", lease_ms=20000, agent_grace=3.0,
                         world=WorldOptions(move_deadline=deadline, pose_deadline=0.4, max_missed=2))
    try:
        summary = launch(cfg, opts, progress=inj)
    finally:
        for pid in inj.pids:  # a stopped process left behind would never end by itself
            try:
                os.kill(pid, signal.SIGCONT)
            except ProcessLookupError:
                pass
    assert summary["ticks"] == cfg.run.steps
    (lost,) = summary["lost"]
    assert lost["reason"] == "deadline" and AT <= lost["tick"] < cfg.run.steps and inj.fired_at == AT
    assert summary["move_misses"] == 2  # held once ("place"), dropped at the second miss
    world = json.loads((tmp_path / "hang" / "world.json").read_text())
    assert world["max_tick_seconds"] >= deadline  # it did wait for the deadline, and went on
    assert wait_gone(inj.pids, 10) == []

"""Overload degrades, it never drops a live robot (issue 17; docs/protocol.md section 12).

A realtime fleet starved of CPU — hogs on the same cores, started and ended here by PID,
and every robot's process stopped for 50 of the world's periods twice (SIGSTOP / SIGCONT
sent when the launcher sees the ticks: driven by the world's ticks, not a wall-clock
cadence) — completes with no robot lost, and reports its rates, data age, the world's
lateness and whether it was overloaded (the figures and the flag agree with the rule).
A robot whose token lapses (stopped for longer than the lease) and comes back within
`alive_grace` is not lost. A robot that is really gone is still lost: killed (its token
goes and stays gone for `alive_grace`) or stopped for longer than `silent_timeout` (silent).

The machine's speed decides the figures, not the outcome: 0 lost and the figures reported
always; `overloaded` is asserted to be what the reported figures say, and true only where
the stops make it so whatever the speed (a robot stopped for a third of the run cannot
keep 0.9 of its rate).
"""

import json
import math
import os
import subprocess
import sys

import pytest

from foresight.core.nodeopts import WorldOptions
from foresight.core.params import Config
from orchestrator.fleet.aggregate import KEEP, overload
from orchestrator.fleet.faults import parse_plan
from orchestrator.fleet.launch import LaunchOptions, launch
from orchestrator.fleet.monitor import RunMonitor
from tests.procs import wait_gone

pytestmark = pytest.mark.timeout(300)

RATE = 20.0
CFG = Config().replace(run__runs=1, run__robots=10, obstacles__count=3, run__steps=300, run__seed=0,
                       run__method="pred")
LEASE_MS = 20000  # a stopped process's token outlives its 50-period stops (the lease is another loss)


def _run(tmp_path, run_id, cfg, plan, world, **opts):
    """Launch a realtime fleet at RATE with the fault plan; returns (summary, agents, the
    progress reports). Every process of the fleet is seen gone before it returns."""
    pids, infos = [], []

    def progress(info):
        pids.extend(info.get("pids", {}).values())
        infos.append(info)

    faults = parse_plan(plan, f"{run_id}.toml").resolve(cfg.run.robots, "realtime")
    opts = {"lease_ms": LEASE_MS, **opts}
    summary = launch(cfg, LaunchOptions(out_root=tmp_path, run_id=run_id, faults=faults, agent_grace=5.0,
                                        world=WorldOptions(clock="realtime", rate=RATE, **world), **opts),
                     progress=progress)
    agents = {int(p.stem.split("-")[1]): json.loads(p.read_text())
              for p in (tmp_path / run_id / "agents").glob("agent-*.json")}
    assert wait_gone(pids, 30) == []
    return summary, agents, infos


def _finite(x):
    return isinstance(x, int | float) and math.isfinite(x)


def _check_reported(summary, infos):
    """The overload report is there, finite, and its flag is the rule applied to its figures
    (written out here again, as docs/protocol.md states it)."""
    rates, age, late = summary["control_rate_hz"], summary["data_age_ms"], summary["world_lateness_ms"]
    assert all(_finite(v) for v in (*rates.values(), *age.values(), *late.values()))
    assert 0 < rates["min"] <= rates["p50"] and 0 < age["p50"] <= age["p99"] and late["p50"] <= late["p99"] <= late["max"]
    assert _finite(summary["world_rate_hz"]) and summary["world_stalled_seconds"] >= 0
    assert _finite(summary["poses_taken_hz"]["p50"]) and summary["periods_skipped"] >= 0
    assert summary["tokens_returned"] >= 0
    expire = WorldOptions().expire
    over = {"world_rate_hz": summary["world_rate_hz"] < 0.9 * RATE,
            "world_lateness_ms_p99": summary["world_lateness_ms_p99"] > 1e3 / RATE,
            "control_rate_hz_p50": rates["p50"] < 0.9 * RATE, "data_age_ms_p99": age["p99"] > 1e3 * expire}
    assert {k: c["over"] for k, c in summary["overload"].items()} == over
    assert summary["overloaded"] is any(over.values())
    # while it ran: the launcher's reports carried the world's recent rate and the flag
    live = [i for i in infos if "world_rate_hz" in i]
    assert live and all(_finite(i["world_rate_hz"]) and i["overloaded"] is (i["world_rate_hz"] < KEEP * RATE)
                        for i in live)


def test_a_fleet_starved_of_cpu_loses_no_robot_and_reports_the_overload(tmp_path):
    """Two hogs per core; robots 0..9 stopped at ticks 60 and 170 for 50 periods each
    (2.5 s at 20 Hz, longer than the 2 s that lost robots before): none is lost, with the
    default silent_timeout."""
    every = list(range(CFG.run.robots))
    plan = {"action": [{"at": 60, "do": "stop", "robots": every}, {"at": 110, "do": "cont", "robots": every},
                       {"at": 170, "do": "stop", "robots": every}, {"at": 220, "do": "cont", "robots": every}]}
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2 * (os.cpu_count() or 2))]
    try:
        summary, agents, infos = _run(tmp_path, "starved", CFG, plan, {})
    finally:
        for h in hogs:
            h.kill()
        assert wait_gone([h.pid for h in hogs], 10) == []
        for h in hogs:
            h.wait()
    assert summary["status"] == "complete" and summary["ticks"] == CFG.run.steps
    assert summary["agents_lost"] == 0 and summary["lost"] == []
    assert set(summary["exit_codes"].values()) == {0}
    signals = [r for r in summary["faults"] if "skipped" not in r]
    assert len(signals) == 4 * len(every)  # every stop and cont was sent
    _check_reported(summary, infos)
    # a robot stopped twice for 50 periods fell behind twice (it skips, it does not burst)
    # and cannot have kept 0.9 of its rate over a run of 300: the flag says so
    assert all(agents[r]["skipped"] >= 2 for r in every)
    assert summary["overload"]["control_rate_hz_p50"]["over"] and summary["overloaded"]


def test_a_robot_whose_token_lapses_and_comes_back_is_not_lost(tmp_path):
    """Robot 0 stopped for 60 of the world's periods (3 s at 20 Hz), three times the lease:
    its link goes silent, the router drops its session and its token vanishes; continued,
    it reconnects and declares it again, within alive_grace (5 s of the world's periods):
    no robot lost, the return counted."""
    cfg = CFG.replace(run__robots=4, run__steps=200)
    plan = {"action": [{"at": 40, "do": "stop", "robots": [0]}, {"at": 100, "do": "cont", "robots": [0]}]}
    summary, agents, infos = _run(tmp_path, "lapsed", cfg, plan, {}, lease_ms=1000)
    assert summary["status"] == "complete" and summary["ticks"] == cfg.run.steps
    assert summary["agents_lost"] == 0 and set(summary["exit_codes"].values()) == {0}
    assert summary["tokens_returned"] >= 1 and agents[0]["exit"] == "end"
    _check_reported(summary, infos)


def test_a_robot_really_gone_is_still_lost(tmp_path):
    """Robot 5 killed at tick 20 (its token goes at once, and stays gone: `liveliness`, once
    alive_grace, 1 s here, of the world's periods has passed); robot 4 stopped at tick 20 and
    never continued, silent_timeout 2 s, the lease far longer: `silent`; the others stay."""
    cfg = CFG.replace(run__robots=6, run__steps=200)
    plan = {"action": [{"at": 20, "do": "kill", "robots": [5]}, {"at": 20, "do": "stop", "robots": [4]}]}
    summary, _, infos = _run(tmp_path, "gone", cfg, plan, {"silent_timeout": 2.0, "alive_grace": 1.0})
    assert summary["status"] == "complete" and summary["ticks"] == cfg.run.steps
    lost = {e["robot"]: e for e in summary["lost"]}
    assert set(lost) == {4, 5} and summary["agents_lost"] == 2
    assert lost[5]["reason"] == "liveliness" and lost[4]["reason"] == "silent"
    # each world period counts at most 1 / RATE s of silence or absence: 2 s are 40 periods
    # at least (heard up to 5 periods before the stop), 1 s 20 (the token went after tick 20)
    assert lost[4]["tick"] >= 20 + 2.0 * RATE - 5 and lost[5]["tick"] >= 20 + 1.0 * RATE
    _check_reported(summary, infos)


# -- the rule and the live rate, as functions ----------------------------------------------
def test_the_overload_rule_names_each_figure_with_its_limit():
    ok = overload(10.0, 0.5, world_rate_hz=9.95, world_lateness_ms_p99=12.0, control_rate_hz_p50=9.9,
                  data_age_ms_p99=210.0)
    assert not any(c["over"] for c in ok.values())
    assert ok["world_rate_hz"] == {"value": 9.95, "min": 9.0, "over": False}
    assert ok["data_age_ms_p99"] == {"value": 210.0, "max": 500.0, "over": False}
    bad = overload(10.0, 0.5, world_rate_hz=2.6, world_lateness_ms_p99=2650.0, control_rate_hz_p50=None,
                   data_age_ms_p99=501.0)
    assert {k for k, c in bad.items() if c["over"]} == {"world_rate_hz", "world_lateness_ms_p99", "data_age_ms_p99"}
    assert bad["control_rate_hz_p50"]["over"] is False  # nobody measured it: past nothing


def _tick(t, time):
    from foresight import wire
    from foresight.bus import Sample

    return Sample(wire.tick_key("r1"), wire.encode("tick", seq=t + 1, time=time, t=t, end=False, cells=[],
                                                  respawns=[]))


def test_the_launcher_s_live_rate_is_the_world_s_own_by_its_stamps():
    """Ticks every 0.1 s of the world's clock, then after a stall: the rate over the last 3 s
    of stamps (by tick number: a tick lost on the way changes nothing), or over the last
    two ticks when they are further apart; None while the stamps span under 1 s."""
    mon = RunMonitor("r1", clock=lambda: 0.0)
    for t in range(5):
        mon.handle(_tick(t, 100.05 + 0.1 * t))
    assert mon.world_rate() is None  # 0.4 s of stamps: nothing yet
    for t in range(5, 40):
        if t != 20:  # dropped on the way
            mon.handle(_tick(t, 100.05 + 0.1 * t))
    assert mon.world_rate() == pytest.approx(10.0)
    mon.handle(_tick(40, 106.0))  # the world stalled 2.05 s after tick 39 (103.95)
    assert mon.world_rate() == pytest.approx((40 - 29) / (106.0 - 102.95))  # from the last tick 3 s before
    mon.handle(_tick(41, 110.0))  # and 4 s more: only the last two ticks are left
    assert mon.world_rate() == pytest.approx(1 / 4.0)

"""Fault plans: strict parsing (errors name the key and the file), seeded random targets,
the agents' drop / delay windows, and the runner's signals (against fake children)."""

import json
import signal

import pytest

from foresight.bus.faults import FaultWindow, windows_from_json
from orchestrator.fleet.faults import FaultPlanError, load_plan, parse_plan

PLAN = """
seed = 7

[[action]]
at = 30
do = "kill"
robots = [2]

[[action]]
at = 40
do = "kill"
random = 2

[[action]]
at = 10
do = "drop"
robots = [1, 4]
share = 0.5
direction = "both"
until = 50

[[action]]
at = 12
do = "delay"
robots = [4]
seconds = 0.25

[[action]]
at = 20
do = "stop"
robots = [5]

[[action]]
at = 25
do = "cont"
robots = [5]
"""


def _write(tmp_path, text, name="plan.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_a_plan_parses_and_resolves(tmp_path):
    plan = load_plan(_write(tmp_path, PLAN)).resolve(8)
    kinds = [(a.do, a.at, a.robots) for a in plan.actions]
    assert kinds[0] == ("kill", 30, (2,))
    assert kinds[1][:2] == ("kill", 40) and len(kinds[1][2]) == 2 and 2 not in kinds[1][2]  # not killed twice
    assert kinds[2] == ("drop", 10, (1, 4)) and plan.actions[2].until == 50
    # seeded: the same file gives the same robots, another seed (usually) others
    again = load_plan(_write(tmp_path, PLAN, "again.toml")).resolve(8)
    assert again.actions[1].robots == plan.actions[1].robots
    others = {load_plan(_write(tmp_path, PLAN.replace("seed = 7", f"seed = {s}"), f"s{s}.toml")).resolve(8)
              .actions[1].robots for s in range(10)}
    assert len(others) > 1


def test_agents_get_their_own_windows(tmp_path):
    plan = load_plan(_write(tmp_path, PLAN)).resolve(8)
    assert plan.agent_json(0) is None and plan.agent_json(2) is None
    spec = json.loads(plan.agent_json(4))
    windows, seed = windows_from_json(spec)
    assert windows == [FaultWindow(start=10, until=50, drop_out=0.5, drop_in=0.5),
                       FaultWindow(start=12, until=None, delay_out=0.25)]
    assert seed != json.loads(plan.agent_json(1))["seed"]  # every agent its own stream
    assert windows[0].active(10) and windows[0].active(49) and not windows[0].active(50)


@pytest.mark.parametrize("text, match", [
    ("sed = 1", "plan.toml: unknown key 'sed'"),
    ("[[action]]\nat = 1\ndo = 'kill'\nrobots = [1]\nshare = 0.5", "action 1: unknown key 'share' for do = \"kill\""),
    ("[[action]]\nat = 1\ndo = 'explode'\nrobots = [1]", "'do' must be one of"),
    ("[[action]]\ndo = 'kill'\nrobots = [1]", "exactly one of 'at'"),
    ("[[action]]\nat = 1\nat_seconds = 2.0\ndo = 'kill'\nrobots = [1]", "exactly one of 'at'"),
    ("[[action]]\nat = 1\ndo = 'kill'", "exactly one of 'robots'"),
    ("[[action]]\nat = 1\ndo = 'kill'\nrobots = [1]\nrandom = 1", "exactly one of 'robots'"),
    ("[[action]]\nat = -1\ndo = 'kill'\nrobots = [1]", "'at' must be an integer >= 0"),
    ("[[action]]\nat = 1\ndo = 'kill'\nrobots = []", "non-empty list"),
    ("[[action]]\nat = 1\ndo = 'kill'\nrobots = [true]", "'robots' must be an integer"),
    ("[[action]]\nat = 1\ndo = 'drop'\nrobots = [1]", "needs 'share'"),
    ("[[action]]\nat = 1\ndo = 'drop'\nrobots = [1]\nshare = 1.5", "'share' must be a number in"),
    ("[[action]]\nat = 1\ndo = 'delay'\nrobots = [1]\nseconds = 0.1\ndirection = 'up'", "'direction'"),
    ("[[action]]\nat = 5\ndo = 'delay'\nrobots = [1]\nseconds = 0.1\nuntil = 5", r"'until' \(5\) must be after"),
    ("action = 3", "array of tables"),
    ("not toml [", "not valid TOML"),
])
def test_strict_parsing_names_the_key_and_the_file(tmp_path, text, match):
    with pytest.raises(FaultPlanError, match=match) as e:
        load_plan(_write(tmp_path, text))
    assert "plan.toml" in str(e.value)


def test_resolution_checks_ids_and_the_clock(tmp_path):
    with pytest.raises(FaultPlanError, match=r"robots \[9\] do not exist"):
        parse_plan({"action": [{"at": 1, "do": "kill", "robots": [9]}]}, "p.toml").resolve(4)
    with pytest.raises(FaultPlanError, match="only 3 robots are left"):
        parse_plan({"action": [{"at": 1, "do": "kill", "robots": [0]}, {"at": 2, "do": "stop", "random": 4}]},
                   "p.toml").resolve(4)
    with pytest.raises(FaultPlanError, match="needs the realtime clock"):
        parse_plan({"action": [{"at_seconds": 1.5, "do": "kill", "robots": [0]}]}, "p.toml").resolve(4)
    with pytest.raises(FaultPlanError, match="not found"):
        load_plan(tmp_path / "missing.toml")


class _Proc:
    def __init__(self):
        self.signals = []

    def send_signal(self, sig):
        self.signals.append(sig)


class _Child:
    def __init__(self, pid, alive=True):
        self.pid, self.alive, self.popen = pid, alive, _Proc()


def test_the_runner_signals_at_the_tick_once_and_records_it(tmp_path):
    plan = load_plan(_write(tmp_path, PLAN)).resolve(8)
    kids = {f"agent-{i}": _Child(100 + i) for i in range(8)}
    kids["agent-2"].alive = False  # already gone: recorded as skipped
    runner = plan.runner(lambda: kids)
    for t in range(0, 50):
        runner.on_tick(t)
        runner.on_tick(t)  # the same tick twice (a repeated report) does nothing more
    assert kids["agent-5"].popen.signals == [signal.SIGSTOP, signal.SIGCONT]
    killed = [r for r in runner.record if r["do"] == "kill" and "skipped" not in r]
    assert len(killed) == 2 and all(kids[f"agent-{r['robot']}"].popen.signals == [signal.SIGKILL] for r in killed)
    assert [r for r in runner.record if r["robot"] == 2] == [
        {"do": "kill", "at": 30, "tick": 30, "robot": 2, "skipped": "gone"}]
    assert all(r["tick"] >= r["at"] for r in runner.record)
    signalled = {r for a in plan.actions if a.do in ("kill", "stop", "cont") for r in a.robots}
    for i in set(range(8)) - signalled:  # drop / delay are the agent's own business
        assert kids[f"agent-{i}"].popen.signals == []

"""Three emulated hosts (network namespaces the test makes and removes, tests/netns.py): a
Zenoh router on each, linked router to router, the world on host 1, the agents spread over
hosts 2 and 3, every node a process inside its host's namespace (`ip netns exec`), started
by the launcher's host hook (orchestrator/fleet/hosts.py) with the launch default: every node
and every router logged in, each router's ACL enforced.

- the lockstep run equals the batch simulator bit for bit across the hosts;
- host 2's link cut for a while (its switch port down, then up, each when the launcher has
  seen what it waits for): its robots cost the world at most their deadlines, their losses
  are recorded once each, and replacements (--replace-lost) join on host 2 once it is back;
- host 2's router killed and started again: the run completes, each loss recorded once.

Skipped (with the reason) without root or `ip netns`. Every process is ended by PID by the
launcher (and checked gone), the namespaces deleted in the fixture's teardown.
"""

from __future__ import annotations

import json
import os
import sys

import numpy as np
import pytest

from foresight.core.nodeopts import WorldOptions
from orchestrator.fleet.hosts import Host
from orchestrator.fleet.launch import LaunchOptions, launch
from orchestrator.sim.batch import simulate
from tests.integration.test_equivalence import CFG
from tests.netns import EmulatedHosts, skip_unless_possible
from tests.procs import end, kill_and_restart, wait_gone


@pytest.fixture
def hosts():
    skip_unless_possible()
    net = EmulatedHosts(3)
    try:
        net.create()
        yield net
    finally:
        assert net.remove() == [], "namespaces left behind"


def fleet_hosts(net: EmulatedHosts) -> tuple[Host, ...]:
    return tuple(Host(name=f"h{i}", address=net.address(i), netns=net.names[i - 1]) for i in (1, 2, 3))


def events(run_dir) -> list[dict]:
    return [json.loads(x) for x in (run_dir / "events.jsonl").read_text().splitlines() if x.strip()]


class Watch:
    """The launcher's progress: the pids at the start, and, on each tick, the actions whose
    condition holds (each once, in order)."""

    def __init__(self, steps=()):
        self.started, self.steps, self.done, self.ticks = None, list(steps), [], []

    def __call__(self, info):
        if info["event"] == "started":
            self.started = info
            return
        self.ticks.append(info)
        while self.steps and self.steps[0][0](info):
            _, action = self.steps.pop(0)
            action(info)
            self.done.append(info["tick"])


@pytest.mark.timeout(400)
def test_lockstep_across_three_hosts_equals_batch(hosts, tmp_path):
    cfg = CFG.replace(run__method="pred")
    traj = []
    res = simulate(cfg, trajectory_hook=lambda t, p, o: traj.append(p[0].copy()))
    expected = [tuple(e[1:]) for e in res.events.tolist()]
    where = {}
    watch = Watch()

    def progress(info):
        if info["event"] == "started":  # the namespace of every process the launcher started
            where.update({name: EmulatedHosts.netns_of(pid) for name, pid in info["pids"].items()})
        watch(info)

    summary = launch(cfg, LaunchOptions(out_root=tmp_path, run_id="hosts-eq", hosts=fleet_hosts(hosts),
                                        world=WorldOptions(move_deadline=60.0, pose_deadline=30.0,
                                                           ready_deadline=60.0)), progress=progress)
    assert wait_gone(watch.started["pids"].values(), 10) == []
    # every node ran where it was placed: the world on host 1, agent i on host 2 + i mod 2
    h = [hosts.inode(i) for i in (1, 2, 3)]
    assert where["world"] == where["router-h1"] == h[0]
    assert where["router-h2"] == h[1] and where["router-h3"] == h[2]
    assert all(where[f"agent-{i}"] == h[1 + i % 2] for i in range(cfg.run.robots)), where
    assert EmulatedHosts.netns_of(os.getpid()) not in h  # the launcher: the root namespace, by the Unix socket

    run_dir = tmp_path / "hosts-eq"
    ours = np.load(run_dir / "trajectory.npz")["robots"]
    diff = float(np.max(np.abs(ours - np.stack(traj))))
    got = [(e["tick"], e["robot"], e["obstacle"]) for e in events(run_dir) if e["event"] == "collision"]
    print(f"\nthree hosts: max |distributed - batch| = {diff:.3g}, {len(got)} collisions, "
          f"{summary['ticks_per_second']} ticks/s, wall {summary['wall_seconds']} s")
    assert summary["status"] == "complete" and summary["auth"] is True
    assert set(summary["router"]) == {"h1", "h2", "h3"}
    assert diff == 0.0 and got == expected
    assert summary["agents_lost"] == 0 and set(summary["exit_codes"].values()) == {0}


# -- faults across hosts ------------------------------------------------------------------
SMALL = CFG.replace(run__robots=6, run__steps=300, run__method="naive")
AT = 20  # the launcher's tick at which each fault happens
H2 = [0, 2, 4]  # the robots on host 2 (agent i on host 2 + i mod 2)
DEADLINES = WorldOptions(move_deadline=2.0, pose_deadline=1.0, max_missed=2)


def lost_robots(summary) -> list[int]:
    return sorted(e["robot"] for e in summary["lost"])


@pytest.mark.timeout(400)
def test_a_cut_host_costs_its_robots_their_deadlines_and_is_replaced_when_back(hosts, tmp_path):
    cut = {}

    def pull(info):
        hosts.cut(2)
        cut["tick"] = info["tick"]

    def plug(info):
        hosts.mend(2)
        cut["mended"] = info["tick"]

    # cut at tick AT; mended once the launcher has heard every robot of host 2 lost
    watch = Watch([(lambda i: i["tick"] >= AT, pull), (lambda i: i["lost"] >= len(H2), plug)])
    try:
        summary = launch(SMALL, LaunchOptions(out_root=tmp_path, run_id="hosts-cut", hosts=fleet_hosts(hosts),
                                              replace_lost=True, world=DEADLINES), progress=watch)
    finally:
        hosts.mend(2)
    assert wait_gone(watch.started["pids"].values(), 10) == []
    run_dir = tmp_path / "hosts-cut"
    evs = events(run_dir)
    lost = [e for e in evs if e["event"] == "lost"]
    joined = [e for e in evs if e["event"] == "joined"]
    world = json.loads((run_dir / "world.json").read_text())
    print(f"\ncut at {cut}: lost {[(e['robot'], e['tick'], e['reason']) for e in lost]}, "
          f"joined {[(e['robot'], e['tick']) for e in joined]}, misses {summary['move_misses']}")
    assert summary["status"] == "complete" and summary["ticks"] == SMALL.run.steps
    # host 2's robots, each lost once, by its lease or its deadlines: at most max_missed misses each
    assert lost_robots(summary) == H2 and len(lost) == len(H2)
    assert {e["reason"] for e in lost} <= {"liveliness", "deadline"}
    assert summary["move_misses"] <= DEADLINES.max_missed * len(H2)
    assert all(cut["tick"] <= e["tick"] <= cut["tick"] + 10 for e in lost), (cut, lost)
    # host 3's robots never stopped: in every tick's record
    traj = np.load(run_dir / "trajectory.npz")["robots"]
    assert not np.isnan(traj[:, [1, 3, 5]]).any()
    # replacements, new ids, joined on host 2 once its link was back
    assert sorted(e["robot"] for e in joined) == [6, 7, 8]
    assert all(e["tick"] >= max(x["tick"] for x in lost) for e in joined)
    assert summary["agents_replaced"] == 3 and world["joined"] and summary["agents_lost"] == 3
    assert all(summary["exit_codes"][f"agent-r{k}"] == 0 for k in (1, 2, 3)), summary["exit_codes"]
    assert all(summary["exit_codes"][f"agent-{i}"] == 0 for i in (1, 3, 5))


@pytest.mark.timeout(400)
def test_a_restarted_host_router_is_survived_and_each_loss_counted_once(hosts, tmp_path):
    restarted = {}

    def restart(info):  # the same command, on the same host
        p, ready = kill_and_restart(watch.started["pids"]["router-h2"], tmp_path / "router-h2-again.log",
                                    ["ip", "netns", "exec", hosts.names[1]])
        restarted.update(tick=info["tick"], popen=p, ready=ready)

    watch = Watch([(lambda i: i["tick"] >= AT, restart)])
    try:
        summary = launch(SMALL, LaunchOptions(out_root=tmp_path, run_id="hosts-router", hosts=fleet_hosts(hosts),
                                              replace_lost=True, world=DEADLINES), progress=watch)
    finally:
        end(restarted.get("popen"))  # the test's own process: ended by the test, by PID
    assert restarted["ready"].startswith("READY"), restarted
    assert wait_gone(watch.started["pids"].values(), 10) == []
    run_dir = tmp_path / "hosts-router"
    evs = events(run_dir)
    lost = [e for e in evs if e["event"] == "lost"]
    joined = [e for e in evs if e["event"] == "joined"]
    print(f"\nrouter of host 2 restarted at tick {restarted['tick']}: lost "
          f"{[(e['robot'], e['tick'], e['reason']) for e in lost]}, misses {summary['move_misses']}")
    assert summary["status"] == "complete" and summary["ticks"] == SMALL.run.steps
    robots = [e["robot"] for e in lost]
    assert len(robots) == len(set(robots)) == summary["agents_lost"]  # each loss once
    assert set(robots) <= set(H2)  # only host 2's robots can have been lost
    # each replaced once, on host 2 again, through the new router: the fleet is whole again
    assert len(joined) == len(robots) == summary["agents_replaced"]
    traj = np.load(run_dir / "trajectory.npz")["robots"]
    assert not np.isnan(traj[:, [1, 3, 5]]).any()


# -- docs/deploy.md, as written: processes started by hand on each host, no launcher -------------
def test_the_deploy_recipe_runs_a_fleet_over_three_hosts(hosts, tmp_path):
    """The commands of docs/deploy.md ("Without compose"), each host's under its namespace:
    credentials from `foresight secrets` (the agents hold the joiner's pool and learn their
    ids from the world across the router link), the hub's router with the edges' ids, each
    edge's router connected to it, attach and the world on the hub, two agents per edge."""
    from foresight.bus.auth import compose_secrets
    from tests.integration.test_compose_topology import Procs

    run, n, steps = "deploy", 4, 60
    sec = {k: str(v) for k, v in compose_secrets(tmp_path / "secrets", n).items()}
    runs = tmp_path / "runs"
    conf = tmp_path / "run.json"
    conf.write_text(json.dumps({"run": {"robots": n, "method": "naive", "steps": steps, "seed": 3, "runs": 1},
                                "obstacles": {"count": 2}}))
    ids = {1: "a1", 2: "b2", 3: "c3"}
    local = "tcp/127.0.0.1:7447"
    router = ["foresight.bus.router", "--listen", "tcp/0.0.0.0:7447", "--users", sec["users"], "--acl-run", run]
    cmds = {"router-h1": (1, [*router, "--id", ids[1], "--accept-zid", ids[2], "--accept-zid", ids[3]])}
    for i in (2, 3):
        cmds[f"router-h{i}"] = (i, [*router, "--id", ids[i], "--connect", f"tcp/{hosts.address(1)}:7447",
                                    "--connect-zid", ids[1], "--auth-file", sec["router"]])
    node = ["--run", run, "--mode", "client", "--connect", local]
    cmds["attach"] = (1, ["orchestrator", "attach", *node, "--out", str(runs), "--config-json", str(conf),
                          "--world-dir", str(runs / run / "world"), "--auth-file", sec["orchestrator"]])
    cmds["world"] = (1, ["world", *node, "--config-json", str(conf), "--out", str(runs / run / "world"),
                         "--auth-file", sec["world"]])
    agents = {f"agent-{k}": 2 + k % 2 for k in range(n)}
    for name, i in agents.items():
        cmds[name] = (i, ["agent", *node, "--stats-dir", str(runs / run / "agents"), "--auth-file", sec["agents"]])
    procs = Procs(tmp_path / "logs")

    def start(name, pipe=False):
        i, argv = cmds[name]
        return procs.start(name, ["ip", "netns", "exec", hosts.names[i - 1], sys.executable, "-m", *argv], pipe)

    try:
        for name in ("router-h1", "router-h2", "router-h3"):
            start(name, pipe=True)
            assert procs.first_line(name, 60).startswith("READY"), procs.tail(name)
        start("attach", pipe=True)
        assert procs.first_line("attach", 90).startswith(f"ATTACHED {run}"), procs.tail("attach")
        start("world")
        for name in agents:
            start(name)
        codes = procs.wait(["world"], 300)
        assert codes["world"] == 0, procs.tail("world")
        codes = procs.wait(["attach", *agents], 120)
        assert set(codes.values()) == {0}, (codes, "\n".join(procs.tail(a) for a in codes))
    finally:
        left = procs.end_all()
    assert left == []
    summary = json.loads((runs / run / "summary.json").read_text())
    world = json.loads((runs / run / "world" / "world.json").read_text())
    assert summary["status"] == "complete" and summary["ticks"] == world["ticks"] == steps
    assert summary["agent_ids"] == list(range(n)) and world["lost"] == []
    assert summary["world_record"]["agrees"] is True

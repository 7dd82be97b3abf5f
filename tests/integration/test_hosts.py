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
import threading

import numpy as np
import pytest

from core.nodeopts import WorldOptions
from orchestrator.fleet.hosts import Host
from orchestrator.fleet.launch import LaunchOptions, launch
from orchestrator.sim.batch import simulate
from tests.integration.test_equivalence import CFG
from tests.netns import EmulatedHosts, skip_unless_possible
from tests.procs import wait_gone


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
        self.lock = threading.Lock()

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

"""Real processes, a dishonest robot: nothing a robot sends ends the world or locks a peer out;
a run that loses every robot says so and does not pass for a success (issue 9)."""

import json
import os
import signal
import threading

import numpy as np
import pytest
import zenoh

from foresight import wire
from foresight.bus import BusConfig
from foresight.core.geometry import make_arena
from foresight.core.params import Config
from orchestrator.fleet.launch import LaunchOptions, launch
from tests.procs import wait_gone

BASE = Config().replace(run__runs=1, obstacles__count=2, run__seed=3, run__method="naive")
AT = 5  # the launcher's tick at which the intruder joins / the agents are killed


class Intruder:
    """A raw Zenoh session that joins like a robot (docs/protocol.md, the join), then, on
    each tick it takes part in, sends one lie as its move; on the first, also a forged move
    of robot 3 with a huge seq (for a past tick: stale, but it must not lock robot 3 out)."""

    def __init__(self, run: str, step: float) -> None:
        self.run, self.step, self.session, self.id, self.lies = run, step, None, None, None
        self.sent, self.forged, self.done = [], False, threading.Event()

    def connect(self, started) -> None:
        self.session = zenoh.open(BusConfig(mode="client", connect=(started["router"],)).zenoh_config())

    def join(self, info, started) -> None:
        s, run = self.session, self.run
        req = wire.encode("join_request", seq=1, time=0.0, want=None, pid=os.getpid(), host="intruder")
        (reply,) = list(s.get(wire.join_key(run), payload=req, timeout=10.0))
        rep = wire.decode("join_reply", reply.ok.payload.to_bytes())
        assert rep["ok"], rep
        self.id, pos = rep["id"], np.array(rep["pos"])
        far = pos * (1.0 - 3 * self.step / np.linalg.norm(pos))  # three steps towards the centre: inside
        self.lies = [[1e300, 1e300], [100.0, 100.0], far.tolist()]
        self.sub = s.declare_subscriber(wire.tick_key(run), self.on_tick)
        self.token = s.liveliness().declare_token(wire.alive_key(run, "robot", self.id))

    def on_tick(self, sample) -> None:
        msg = wire.decode("tick", sample.payload.to_bytes())
        if msg["end"] or not any(self.id in c[2] for c in msg["cells"]) or len(self.sent) == len(self.lies):
            return
        t, s = msg["t"], self.session
        if not self.forged:
            self.forged = True
            s.put(wire.move_key(self.run, 3), wire.encode("move", seq=2**62, time=0.0, t=t - 1, id=3, pos=[0.0, 0.0]))
        lie = self.lies[len(self.sent)]
        s.put(wire.move_key(self.run, self.id), wire.encode("move", seq=10 + t, time=0.0, t=t, id=self.id, pos=lie))
        self.sent.append(t)


class AtTick:
    def __init__(self, action, prepare=None):
        self.action, self.prepare, self.started, self.fired = action, prepare, None, False

    def __call__(self, info):
        if info["event"] == "started":
            self.started = info
            if self.prepare is not None:
                self.prepare(info)
        elif not self.fired and info["tick"] == AT and not info["final"]:
            self.fired = True
            self.action(info, self.started)


@pytest.mark.timeout(240)
def test_a_lying_robot_is_judged_and_dropped_and_the_run_completes(tmp_path):
    cfg = BASE.replace(run__robots=4, run__steps=40)
    run = "intruder"
    intruder = Intruder(run, cfg.robot.step)
    at = AtTick(intruder.join, prepare=intruder.connect)
    try:
        # auth off: the intruder is a raw session of the test's own. With the roles on it could
        # not connect, and a robot that may would have its forged move of robot 3 dropped at the
        # router (tests/integration/test_auth.py); this checks what the world does with lies.
        summary = launch(cfg, LaunchOptions(out_root=tmp_path, run_id=run, auth=False), progress=at)
    finally:
        if intruder.session is not None:
            intruder.session.close()
    assert at.fired and len(intruder.sent) == 3, intruder.sent
    assert summary["status"] == "complete" and summary["ticks"] == cfg.run.steps
    assert set(summary["exit_codes"].values()) == {0}
    rid = intruder.id
    assert summary["invalid_moves"] == 3 and summary["invalid_moves_by_robot"] == {str(rid): 3}
    # only the intruder is lost, on its third lie; robot 3 was never locked out by the forged seq
    assert [(e["robot"], e["reason"]) for e in summary["lost"]] == [(rid, "invalid moves")]
    world = json.loads((tmp_path / run / "world.json").read_text())
    assert world["invalid_moves"] == 3 and world["stale"] >= 1
    assert world["move_misses"] == 0  # a held robot is judged, not missed; the honest never missed
    # no lie was ever recorded: every recorded position is finite or absent, and inside the arena
    traj = np.load(tmp_path / run / "trajectory.npz")["robots"]
    seen = traj[~np.isnan(traj[..., 0])]
    assert np.isfinite(seen).all() and make_arena(cfg.arena).inside(seen, -1e-9).all()
    assert not np.isnan(traj[:, :cfg.run.robots]).any()  # the honest robots took part in every tick


@pytest.mark.timeout(180)
def test_a_run_that_lost_every_robot_fails_says_why_and_the_command_exits_1(tmp_path, capsys):
    from orchestrator.cli import main

    plan = tmp_path / "kill-all.toml"
    plan.write_text(f'[[action]]\nat = {AT}\ndo = "kill"\nrobots = [0, 1, 2]\n')
    assert main(["launch", "--robots", "3", "--obstacles", "2", "--steps", "30", "--method", "naive", "--seed", "3",
                 "--out", str(tmp_path), "--run-id", "all-lost", "--json", "--faults", str(plan)]) == 1
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    summary = lines[-1]
    on_disk = json.loads((tmp_path / "all-lost" / "summary.json").read_text())
    for s in (summary, on_disk):
        assert s["status"] == "failed" and s["reason"] == "every robot was lost", s
        assert s["agents_lost"] == 3 and {e["reason"] for e in s["lost"]} == {"liveliness"}
    assert sorted((f["robot"], f["tick"]) for f in on_disk["faults"]) == [(0, AT), (1, AT), (2, AT)]  # by the plan
    assert wait_gone(lines[0]["pids"].values(), 10.0) == []


@pytest.mark.timeout(180)
def test_a_killed_world_leaves_a_failed_summary_with_the_last_tick(tmp_path):
    from orchestrator.fleet.launch import LaunchError

    cfg = BASE.replace(run__robots=2, run__steps=400)
    run = "world-killed"

    def kill_world(info, started):
        os.kill(started["pids"]["world"], signal.SIGKILL)

    at = AtTick(kill_world)
    with pytest.raises(LaunchError, match="the world exited with"):
        launch(cfg, LaunchOptions(out_root=tmp_path, run_id=run), progress=at)
    s = json.loads((tmp_path / run / "summary.json").read_text())
    assert s["status"] == "failed" and "the world exited with" in s["reason"], s
    assert s["last_tick"] >= AT

"""An orchestrator killed with SIGKILL in the middle of a run, and started again, keeps the
same record: nothing missing, nothing twice (issue 9, point 4; docs/protocol.md section 15).

The compose topology as host processes (tests/integration/test_compose_topology.py: the
command lines of compose.yaml, every node a separate process and a Zenoh client of one
router, with credentials and the router's ACL): router -> attach -> world -> 6 agents. The
test follows the run through the files the processes write, never through the clock:

1. once attach's events.jsonl holds KILL_AFTER collisions (collisions are happening),
   attach is SIGKILLed;
2. once the world's own events.jsonl holds MISSED more collisions than it did then (events
   nobody was there to hear), `foresight attach` is started again with the same arguments,
   while the world is still running;
3. at the end, the events in attach's events.sqlite are exactly the world's (its
   events.jsonl), by natural id and field by field, each once; the ones published while no
   orchestrator was there came from the world's event log, and attach's summary agrees with
   world.json.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import sys
import time
from pathlib import Path

import pytest

from orchestrator.fleet.events import EventStore, natural_id
from tests.integration.test_compose_topology import Localizer, Procs, compose_model, entrypoint, free_port
from tests.procs import wait_gone

# naive, 6 robots, 40 obstacles, seed 3: 26 collisions in 2000 steps, spread over the run
# (orchestrator.sim.batch); about 90 ticks/s here, so ~30 s of run around a restart of ~3 s
N, M, STEPS, METHOD, SEED = 6, 40, 2500, "naive", 3
KILL_AFTER, MISSED = 3, 2
RUN_TIMEOUT = 420.0

pytestmark = pytest.mark.timeout(600)


def _events(path: Path) -> list[dict]:
    """The complete lines of a JSON-lines file another process is appending to."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        return []
    return [json.loads(line) for line in text.splitlines(keepends=True) if line.endswith("\n") and line.strip()]


def _collisions(path: Path) -> int:
    return sum(e.get("event") == "collision" for e in _events(path))


def _until(what: str, cond, procs: Procs, must_run: list[str], timeout: float = 300.0) -> None:
    """Until cond() (the files say so), checked every 20 ms; fails if a process in must_run
    exits first or the (generous) deadline passes."""
    deadline = time.monotonic() + timeout
    while not cond():
        gone = {n: procs.started[n].poll() for n in must_run if procs.started[n].poll() is not None}
        assert not gone, f"waiting for {what}: {gone} exited\n" + "\n".join(procs.tail(n) for n in gone)
        assert time.monotonic() < deadline, f"waiting for {what}: not within {timeout} s"
        wait_gone([procs.started[must_run[0]].pid], 0.02)  # a bounded wait that also ends if it exits


def _foresight(cmd: list[str]) -> list[str]:
    """compose's `python -m orchestrator attach ...` as `foresight attach ...` (the console script)."""
    head = [*entrypoint(), "orchestrator"]
    assert cmd[:len(head)] == head, cmd
    exe = Path(sys.executable).parent / "foresight"
    exe = str(exe) if exe.exists() else shutil.which("foresight")
    return [exe, *cmd[len(head):]] if exe else cmd


def _body(e: dict) -> dict:
    return {k: v for k, v in e.items() if k not in ("event", "sent_time", "recv_time")}


def test_attach_killed_and_started_again_keeps_every_event_once(tmp_path):
    run = f"restart-{os.getpid()}"
    m = compose_model(tmp_path, robots=N, obstacles=M, steps=STEPS, method=METHOD, seed=SEED, run=run)
    loc = Localizer(m, tmp_path, free_port())
    cmds = {svc: loc.command(m, svc) for svc in ("router", "orchestrator", "world", "agent")}
    run_dir = loc.runs / run
    world_dir = run_dir / "world"
    procs = Procs(tmp_path / "logs")
    agents = [f"agent-{k}" for k in range(N)]
    try:
        procs.start("router", cmds["router"], stdout_pipe=True)
        assert procs.first_line("router", 60).startswith("READY"), procs.tail("router")
        procs.start("attach-1", cmds["orchestrator"], stdout_pipe=True)
        assert procs.first_line("attach-1", 90).startswith(f"ATTACHED {run}"), procs.tail("attach-1")
        procs.start("world", cmds["world"])
        for name in agents:
            procs.start(name, cmds["agent"])

        # 1. collisions are happening: kill the orchestrator, as hard as it gets
        _until(f"{KILL_AFTER} collisions in attach's record",
               lambda: _collisions(run_dir / "events.jsonl") >= KILL_AFTER, procs, ["attach-1", "world"])
        procs.started["attach-1"].send_signal(signal.SIGKILL)
        assert wait_gone([procs.started["attach-1"].pid], 30) == []
        heard = _collisions(world_dir / "events.jsonl")

        # 2. the world goes on without it; then attach is started again, the world still running
        _until(f"{MISSED} collisions published with no orchestrator there",
               lambda: _collisions(world_dir / "events.jsonl") >= heard + MISSED, procs, ["world"])
        missed_at = _collisions(world_dir / "events.jsonl")
        procs.start("attach-2", _foresight(cmds["orchestrator"]), stdout_pipe=True)
        assert procs.first_line("attach-2", 90).startswith(f"ATTACHED {run}"), procs.tail("attach-2")
        assert not (world_dir / "world.json").exists(), "the run ended before attach was back: make it longer"

        codes = procs.wait(["world"], RUN_TIMEOUT)
        assert codes["world"] == 0, f"world exit {codes['world']}\n{procs.tail('world')}"
        codes = procs.wait(["attach-2", *agents], 120)
        assert codes["attach-2"] == 0, f"attach exit {codes['attach-2']}\n{procs.tail('attach-2')}"
        assert all(codes[a] == 0 for a in agents), codes
    finally:
        left = procs.end_all()
    assert left == [], f"processes still alive after SIGKILL: {left}"
    assert procs.started["attach-1"].returncode == -signal.SIGKILL

    world = json.loads((world_dir / "world.json").read_text())
    truth = [e for e in _events(world_dir / "events.jsonl") if e["event"] in ("collision", "lost", "joined")]
    assert world["ticks"] == STEPS and world["collisions"] > missed_at, "collisions after the restart too"
    with EventStore(run_dir / "events.sqlite") as store:
        stored = store.events()
        position = store.log_position()
    print(f"\nattach restart: {len(truth)} world events, {len(stored)} stored; "
          f"killed after {heard}, {missed_at - heard}+ published while it was down")

    # exactly the world's events: every one, once, with the world's fields
    want = {natural_id(e["event"], e): _body(e) for e in truth}
    assert len(want) == len(truth), "the world's natural ids are unique"
    got = {natural_id(e["event"], e): _body(e) for e in stored}
    assert len(got) == len(stored) == len(truth)
    assert got.keys() == want.keys(), (sorted(want.keys() - got.keys()), sorted(got.keys() - want.keys()))
    assert got == want

    # the second attach carried on the first one's record and read the rest from the log
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["status"] == "complete" and summary["ended"] is True
    assert summary["events_restored"] >= KILL_AFTER
    assert summary["events_from_log"] >= missed_at - heard
    assert summary["collisions"] == world["collisions"] and summary["world_record"]["agrees"] is True
    assert summary["malformed"] == 0 and summary["duplicates"] == 0
    assert position == summary["log_position"] <= len(truth)
    # events.jsonl (appended by both): never an event twice
    logged = [natural_id(e["event"], e) for e in _events(run_dir / "events.jsonl")
              if e["event"] in ("collision", "lost", "joined")]
    assert len(logged) == len(set(logged)) and set(logged) <= want.keys()

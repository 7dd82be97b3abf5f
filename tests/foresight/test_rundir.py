"""The run directory's one owner (foresight/rundir.py): names, atomic writers, readers, run ids."""

import json
import signal
import subprocess
import sys

import numpy as np
import pytest

from foresight import wire
from foresight.core.params import FLEET_METHODS
from foresight.rundir import RunDir, RunDirError, new_run_id
from tests.procs import lines, wait_gone


def test_json_and_trajectory_round_trip_and_leave_no_temporary_files(tmp_path):
    rd = RunDir(tmp_path / "run").create()
    rd.write_json(rd.SUMMARY, {"ticks": 3, "path": tmp_path})
    assert rd.read_summary() == {"ticks": 3, "path": str(tmp_path)}
    assert (rd / rd.SUMMARY).read_text() == json.dumps({"ticks": 3, "path": str(tmp_path)}, indent=1)
    RunDir.write_agent(rd.agents, 7, {"id": 7, "ticks": 2})
    assert (rd.agent_file(7)).read_text() == '{"id": 7, "ticks": 2}'  # one line, as the agents always wrote
    assert rd.read_agents() == [{"id": 7, "ticks": 2}]
    rd.write_trajectory(robots=np.arange(6.0).reshape(3, 1, 2), potential=np.zeros((0, 2)))
    traj = rd.read_trajectory()
    np.testing.assert_array_equal(traj["robots"], np.arange(6.0).reshape(3, 1, 2))
    assert traj["potential"].shape == (0, 2) and sorted(traj) == ["potential", "robots"]
    (rd / rd.EVENTS).write_text('{"event": "collision"}\n\n{"event": "lost"}\n')
    assert [e["event"] for e in rd.read_events()] == ["collision", "lost"]
    assert sorted(p.name for p in rd.path.rglob("*")) == ["agent-7.json", "agents", rd.EVENTS, rd.SUMMARY,
                                                          rd.TRAJECTORY]


def test_the_path_is_absolute_wherever_it_was_named(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert RunDir("runs/x").path == tmp_path / "runs" / "x"
    assert RunDir("runs/x").log_file("world") == tmp_path / "runs" / "x" / "logs" / "world.log"


def test_a_writer_interrupted_mid_file_leaves_the_old_file_whole(tmp_path, monkeypatch):
    rd = RunDir(tmp_path).create(exist_ok=True)
    rd.write_json(rd.WORLD, {"ticks": 1})
    rd.write_trajectory(robots=np.ones((2, 1, 2)))
    real_write_text, real_savez = type(tmp_path).write_text, np.savez

    def half_then_killed(path, text, *a, **k):
        real_write_text(path, text[: len(text) // 2])
        raise KeyboardInterrupt  # the writer stopped half way

    def savez_half(f, **arrays):
        real_savez(f, **arrays)
        f.truncate(f.tell() // 2)
        raise KeyboardInterrupt

    monkeypatch.setattr(type(tmp_path), "write_text", half_then_killed)
    with pytest.raises(KeyboardInterrupt):
        rd.write_json(rd.WORLD, {"ticks": 2, "pad": "x" * 1000})
    monkeypatch.undo()
    monkeypatch.setattr(np, "savez", savez_half)
    with pytest.raises(KeyboardInterrupt):
        rd.write_trajectory(robots=np.zeros((50, 4, 2)))
    monkeypatch.undo()
    assert rd.read_world() == {"ticks": 1}
    np.testing.assert_array_equal(rd.read_trajectory()["robots"], np.ones((2, 1, 2)))
    assert sorted(p.name for p in tmp_path.iterdir()) == [rd.TRAJECTORY, rd.WORLD]  # no temporary left


_WRITER = """
import sys
from foresight.rundir import RunDir
rd = RunDir(sys.argv[1])
pad = "x" * 2_000_000
k = 0
while True:
    rd.write_json(rd.SUMMARY, {"k": k, "pad": pad})
    if k == 0:
        print("ready", flush=True)
    k += 1
"""


@pytest.mark.timeout(120)
def test_a_reader_never_sees_a_partial_json_file_while_a_real_writer_rewrites_it_or_is_killed(tmp_path):
    """A process rewriting a 2 MB summary.json as fast as it can, read meanwhile, then
    killed (SIGKILL) mid-loop: every read is a whole file."""
    p = subprocess.Popen([sys.executable, "-c", _WRITER, str(tmp_path)], stdout=subprocess.PIPE, text=True)
    try:
        assert next(lines(p.stdout, 60), "").strip() == "ready"
        rd = RunDir(tmp_path)
        seen = set()
        for _ in range(300):
            s = rd.read_summary()
            assert len(s["pad"]) == 2_000_000
            seen.add(s["k"])
        assert len(seen) > 1, "the writer did not rewrite the file while it was read"
    finally:
        p.send_signal(signal.SIGKILL)
        assert wait_gone([p.pid], 10) == []
        p.wait()
        p.stdout.close()
    assert len(RunDir(tmp_path).read_summary()["pad"]) == 2_000_000  # killed at any point: still whole
    assert [q.name for q in tmp_path.iterdir() if q.name != "summary.json"] in ([], [f".summary.json.{p.pid}.tmp"])


def test_events_are_appended_a_line_each_and_flushed_as_they_come(tmp_path):
    rd = RunDir(tmp_path)
    with rd.open_events() as ev:
        ev.write({"event": "collision", "tick": 1, "pos": [0.5, 1.0]})
        assert rd.read_events() == [{"event": "collision", "tick": 1, "pos": [0.5, 1.0]}]  # not closed yet
    with rd.open_events(append=True) as ev:  # attach started again: the same record, carried on
        ev.write({"event": "lost", "robot": 3})
    assert (rd / rd.EVENTS).read_text() == ('{"event": "collision", "tick": 1, "pos": [0.5, 1.0]}\n'
                                            '{"event": "lost", "robot": 3}\n')
    with rd.open_events() as ev:  # the world: a new record
        ev.write({"event": "joined", "robot": 4})
    assert rd.read_events() == [{"event": "joined", "robot": 4}]
    with pytest.raises(ValueError, match="closed"):
        ev.write({"event": "lost"})


def test_a_torn_last_line_is_left_out_and_a_bad_line_before_it_is_an_error(tmp_path):
    rd = RunDir(tmp_path)
    whole = '{"event": "collision", "tick": 1}\n{"event": "lost", "robot": 2}\n'
    (rd / rd.EVENTS).write_text(whole + '{"event": "joi')  # its writer killed mid-line
    assert [e["event"] for e in rd.read_events()] == ["collision", "lost"]
    (rd / rd.EVENTS).write_text(whole + '{"event": "joined", "robot": 5}')  # whole, its newline still to come
    assert [e["event"] for e in rd.read_events()] == ["collision", "lost", "joined"]
    (rd / rd.EVENTS).write_text('{"event": "collision"}\n{"ev\n{"event": "lost"}\n')
    with pytest.raises(RunDirError, match=r"events\.jsonl, line 2: not JSON"):
        rd.read_events()
    rd.write_json(rd.WORLD, {})
    (rd / rd.WORLD).write_text('{"ticks": ')
    with pytest.raises(RunDirError, match=r"world\.json: not JSON"):
        rd.read_world()


def test_one_run_id_format_the_wire_accepts():
    run = new_run_id("pred", 80)
    assert wire.check_run_id(run) == run and RunDir.new_id is new_run_id
    stamp_date, stamp_time, method, n, token = run.split("-")
    assert len(stamp_date) == 8 and len(stamp_time) == 6 and (method, n) == ("pred", "n80") and len(token) == 4
    int(token, 16)
    assert all(wire.check_run_id(new_run_id(m, k)) for m in FLEET_METHODS for k in (1, 10_000))

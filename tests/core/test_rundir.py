"""The run directory's one owner: names, atomic writers, readers."""

import numpy as np

from foresight.core.rundir import RunDir


def test_json_and_trajectory_round_trip_and_leave_no_temporary_files(tmp_path):
    rd = RunDir(tmp_path / "run").create()
    rd.write_json(rd.SUMMARY, {"ticks": 3, "path": tmp_path})
    assert rd.read_json(rd.SUMMARY) == {"ticks": 3, "path": str(tmp_path)}
    rd.write_json(rd.agent_file(7).relative_to(rd.path), {"id": 7})
    assert rd.read_agents() == [{"id": 7}]
    rd.write_trajectory(robots=np.arange(6.0).reshape(3, 1, 2))
    np.testing.assert_array_equal(rd.read_trajectory()["robots"], np.arange(6.0).reshape(3, 1, 2))
    (rd / rd.EVENTS).write_text('{"event": "collision"}\n\n{"event": "lost"}\n')
    assert [e["event"] for e in rd.read_events()] == ["collision", "lost"]
    assert not list(rd.path.rglob("*.tmp*"))


def test_the_path_is_absolute_wherever_it_was_named(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert RunDir("runs/x").path == tmp_path / "runs" / "x"

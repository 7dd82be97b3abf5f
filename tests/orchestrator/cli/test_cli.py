"""The command line, run as a real process."""

import json
import subprocess
import sys

import pytest

from foresight.core.nodeopts import AttachOptions, NodeOptionsError
from foresight.core.seeds import seeds_record
from orchestrator.cli.fleet import attach_parser, parse_attach


def _run(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "orchestrator", *args], capture_output=True, text=True,
                          timeout=timeout)


def test_sim_prints_a_json_summary():
    out = _run("sim", "--method", "pred", "-n", "12", "-m", "2", "-T", "30", "-R", "2", "--json", "--no-progress")
    assert out.returncode == 0, out.stderr
    s = json.loads(out.stdout)
    assert s["method"] == "pred" and s["robots"] == 12 and len(s["collisions_per_run"]) == 2


def test_bad_override_names_the_key():
    out = _run("sim", "--set", "robot.sensing_rnage=3", "-T", "5", "--no-progress")
    assert out.returncode == 2
    assert "robot.sensing_rnage" in out.stderr and "Traceback" not in out.stderr


def test_bad_config_file_names_key_and_file(tmp_path):
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[prediction]\neta = -1\n")
    out = _run("sim", "--config", str(cfg), "-T", "5", "--no-progress")
    assert out.returncode == 2
    assert "prediction.eta" in out.stderr and "bad.toml" in out.stderr


def test_quick_experiment_writes_every_artifact(tmp_path):
    out = _run("experiment", "fig8", "--runs", "2", "--steps", "20", "--out", str(tmp_path), "--no-progress", "-j", "1")
    assert out.returncode == 0, out.stderr
    for name in ("table.md", "table.csv", "collisions.csv", "events.csv", "potential.npz", "provenance.json", "fig8.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    prov = json.loads((tmp_path / "provenance.json").read_text())
    assert prov["seeds"] == seeds_record(2012) and "revision" in prov["git"] and len(prov["configs"]) == 9


def test_record_then_render_through_the_cli(tmp_path):
    rec, gif, png = tmp_path / "run.mcap", tmp_path / "run.gif", tmp_path / "frame.png"
    out = _run("sim", "--method", "pred", "-n", "10", "-m", "2", "-T", "25", "-R", "1", "--record", str(rec),
               "--json", "--no-progress")
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["recording_mb"] > 0 and rec.stat().st_size > 0
    out = _run("render", str(rec), "--out", str(gif), "--no-progress", "--dpi", "40")
    assert out.returncode == 0, out.stderr
    assert gif.read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    assert _run("render", str(rec), "--out", str(png), "--stop", "10").returncode == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_render_missing_file_is_a_clear_error(tmp_path):
    out = _run("render", str(tmp_path / "nope.mcap"), "--out", str(tmp_path / "x.mp4"))
    assert out.returncode == 2 and "Traceback" not in out.stderr


def test_the_orchestrator_role_has_both_ways_in():
    for way, expect in (("launch", "--robots"), ("attach", "--world-dir")):
        for argv in (["orchestrator", way, "--help"], [way, "--help"]):
            r = _run(*argv)
            assert r.returncode == 0 and expect in r.stdout, (argv, r.stderr)
    r = _run("orchestrator", "run")
    assert r.returncode == 2 and "launch" in r.stderr and "attach" in r.stderr


def _one_line_error(out, *needles):
    """An operator's mistake: a non-zero exit and one line on stderr that says what to do."""
    lines = [x for x in out.stderr.splitlines() if x.strip()]
    assert out.returncode == 2, (out.returncode, out.stderr)
    assert len(lines) == 1 and "Traceback" not in out.stderr, out.stderr
    for n in needles:
        assert n in lines[0], lines[0]


def test_launch_against_a_router_that_is_not_there_is_one_line(tmp_path):
    import socket

    with socket.socket() as s:  # a port that nothing listens on: bound, never listening
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        out = _run("launch", "-n", "2", "-m", "1", "-T", "5", "--router", f"tcp/127.0.0.1:{port}",
                   "--out", str(tmp_path), timeout=60)
    _one_line_error(out, f"tcp/127.0.0.1:{port}", "no router answers")
    assert not any(tmp_path.iterdir()), "nothing was started or written"


def test_launch_with_a_live_port_in_use_is_one_line(tmp_path):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        out = _run("launch", "-n", "2", "-m", "1", "-T", "5", "--live", "--port", str(port),
                   "--out", str(tmp_path), timeout=60)
    _one_line_error(out, str(port), "--port")
    assert not any(tmp_path.iterdir())


def test_impossible_launch_options_are_refused_before_anything_starts(tmp_path):
    for args, needle in ((("--mode", "realtime", "--rate", "0"), "--rate"),
                         (("--move-deadline", "-1"), "--move-deadline"),
                         (("--cell-size", "nan"), "--cell-size"),
                         (("--router", "localhost"), "tcp/HOST:PORT")):
        out = _run("launch", "-n", "2", "-m", "1", "-T", "5", "--out", str(tmp_path), *args, timeout=60)
        _one_line_error(out, needle)
    assert not any(tmp_path.iterdir())


def test_sim_at_constant_density():
    out = _run("sim", "--method", "naive", "--density", "-n", "320", "-T", "5", "-R", "1", "--json", "--no-progress",
               "--set", "run.full_potential=false")
    assert out.returncode == 0, out.stderr
    s = json.loads(out.stdout)
    assert (s["robots"], s["obstacles"], s["arena_radius"]) == (320, 12, 36.0)
    assert s["potential_V_mean"] != s["potential_V_mean"] and s["potential_V_sensed_mean"] > 0  # NaN: not sampled
    out = _run("sim", "--density", "-n", "320", "-m", "4", "-T", "5", "--no-progress")
    assert out.returncode == 2 and "--density" in out.stderr and "Traceback" not in out.stderr


def test_bench_scale_and_the_scale_experiment(tmp_path):
    out = _run("bench", "scale", "--sizes", "80", "160", "--methods", "naive", "--steps", "5", "--runs", "1",
               "--out", str(tmp_path / "bench.json"))
    assert out.returncode == 0, out.stderr
    assert "| naive | 160 | 6 | 25.5 | no |" in out.stdout and "naive n=160" in out.stderr
    assert [r["n"] for r in json.loads((tmp_path / "bench.json").read_text())["rows"]] == [80, 160]
    out = _run("experiment", "scale", "--quick", "--steps", "10", "-j", "1", "--out", str(tmp_path / "x"),
               "--no-progress")
    assert out.returncode == 0, out.stderr
    assert "| 5120 | 192 | 144.0 | 1 × 10 |" in out.stdout
    for name in ("table.md", "table.csv", "collisions.csv", "events.csv", "provenance.json", "scale.png"):
        assert (tmp_path / "x" / name).stat().st_size > 0, name


def test_bench_scale_world_runs_the_world_bench_in_its_own_process(tmp_path):
    out = _run("bench", "scale", "--world", "--robots", "20", "--ticks", "2", "--out", str(tmp_path / "w.json"))
    assert out.returncode == 0, out.stderr
    assert "| 20 | 1 | no |" in out.stdout and "world N=20" in out.stderr
    rec = json.loads((tmp_path / "w.json").read_text())
    assert [r["n"] for r in rec["world_rows"]] == [20] and "revision" in rec["git"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["w.json"]  # the child's rows file is gone
    # its arguments are the CLI's: the child takes one spec, not options of its own
    child = subprocess.run([sys.executable, "-m", "world.bench", "--robots", "20"], capture_output=True, text=True,
                           timeout=60)
    assert child.returncode == 2 and "foresight bench scale --world" in child.stderr


def test_attach_options_are_its_command_line():
    """`foresight attach`'s flags, helps and defaults come from AttachOptions (written once)."""
    o, bus = parse_attach(["--run", "r3", "--connect", "tcp/127.0.0.1:7447", "--world-grace", "2", "--out", "x"])
    assert o == AttachOptions(run="r3", world_grace=2.0, out="x") and bus.connect == ("tcp/127.0.0.1:7447",)
    assert (o.linger, o.timeout) == (AttachOptions().linger, AttachOptions().timeout)
    helps = attach_parser().format_help()
    assert f"(default: {AttachOptions().world_grace})" in helps and "--ready-file" in helps
    with pytest.raises(SystemExit):  # --run is required, as before
        parse_attach(["--connect", "tcp/127.0.0.1:7447"])
    with pytest.raises(NodeOptionsError, match="--linger"):
        parse_attach(["--run", "r3", "--connect", "tcp/127.0.0.1:7447", "--linger", "-1"])

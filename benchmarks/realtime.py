"""Realtime capacity: the same realtime launches from two checkouts, alternating, in one invocation.

    .venv/bin/python benchmarks/realtime.py --tree before=/tmp/base --tree after=. \\
        --robots 80 160 320 [--obstacles 3 3 6] [--repeat 1] [--rate 10] [--steps 100] [--out F.json]

For each N (and each repeat), each tree runs, one after the other,

    TREE/.venv/bin/python -m orchestrator launch --mode realtime --rate R -n N -m M
        --method pred -T STEPS --seed 1 --json --out TMP

with cwd = TREE (so its own code runs), and its summary.json is read: status, robots lost
(and why), collisions, the achieved control rate, the age of the data decided on, the
world's rate and lateness, the neighbour poses dropped as older than `expire` (so the
ages are those of the data used: at most `expire`), the periods agents skipped, and the
overload flag where the tree reports one. Trees take
turns first, so neither always runs on the machine the other left behind. The 1-minute
load average is recorded before each run. No figure here is asserted; the table is the
result (BENCHMARKS.md, "Realtime capacity").
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from foresight.core.provenance import provenance


def _rev(tree: Path) -> str:
    try:
        return subprocess.run(["git", "-C", str(tree), "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "?"


def _get(d: dict, *path, default=None):
    for k in path:
        if not isinstance(d, dict) or k not in d:
            return default
        d = d[k]
    return d


def run_one(tree: Path, n: int, m: int, rate: float, steps: int, timeout: float) -> dict:
    """One launch from `tree`; the summary's figures (or the failure)."""
    out = Path(tempfile.mkdtemp(prefix=f"rt-{n}-"))
    py = tree / ".venv" / "bin" / "python"
    cmd = [str(py), "-m", "orchestrator", "launch", "--mode", "realtime", "--rate", f"{rate:g}", "-n", str(n), "-m",
           str(m), "--method", "pred", "-T", str(steps), "--seed", "1", "--json", "--out", str(out)]
    load = os.getloadavg()[0]
    t0 = time.monotonic()
    try:
        p = subprocess.run(cmd, cwd=tree, capture_output=True, text=True, timeout=timeout)
        code = p.returncode
    except subprocess.TimeoutExpired:
        code = "timeout"
    wall = time.monotonic() - t0
    summaries = list(out.glob("*/summary.json"))
    row: dict = {"robots": n, "obstacles": m, "exit": code, "load": round(load, 1), "wall_s": round(wall, 1)}
    if summaries:
        s = json.loads(summaries[0].read_text())
        lost = s.get("lost", [])
        row.update(status=s.get("status"), lost=s.get("agents_lost"),
                   lost_why=sorted({str(x.get("reason", x.get("why", "?"))) for x in lost if isinstance(x, dict)}),
                   collisions=s.get("collisions"), rate_mean=_get(s, "control_rate_hz", "mean"),
                   rate_min=_get(s, "control_rate_hz", "min"), age_p50=_get(s, "data_age_ms", "p50"),
                   age_p99=_get(s, "data_age_ms", "p99"), world_rate=s.get("world_rate_hz"),
                   late_p99=_get(s, "world_lateness_ms", "p99", default=s.get("world_lateness_ms_p99")),
                   expired=s.get("neighbours_expired"), skipped=s.get("periods_skipped"),
                   overloaded=s.get("overloaded"))
    shutil.rmtree(out, ignore_errors=True)
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tree", action="append", required=True, help="NAME=PATH of a checkout with its own .venv")
    ap.add_argument("--robots", type=int, nargs="+", default=[80, 160, 320])
    ap.add_argument("--obstacles", type=int, nargs="+", help="per N (default: 3, and 6 from N = 320)")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--rate", type=float, default=10.0)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--timeout", type=float, default=600.0)
    ap.add_argument("--out", type=Path)
    a = ap.parse_args(argv)
    trees = []
    for spec in a.tree:
        name, sep, path = spec.partition("=")
        if not sep or not (Path(path) / ".venv" / "bin" / "python").exists():
            ap.error(f"--tree {spec!r}: expected NAME=PATH of a checkout with a .venv")
        trees.append((name, Path(path).resolve()))
    obstacles = a.obstacles or [6 if n >= 320 else 3 for n in a.robots]
    if len(obstacles) != len(a.robots):
        ap.error("--obstacles: one per --robots value")
    rows = []
    turn = 0
    for n, m in zip(a.robots, obstacles, strict=True):
        for _ in range(a.repeat):
            order = trees[turn % len(trees):] + trees[:turn % len(trees)]
            turn += 1
            for name, tree in order:
                row = {"tree": name, "rev": _rev(tree), **run_one(tree, n, m, a.rate, a.steps, a.timeout)}
                rows.append(row)
                print(json.dumps(row), flush=True)
    print()
    print("| N | m | tree | status | lost | collisions | control rate mean / min Hz | data age p50 / p99 ms "
          "| poses expired | periods skipped | world Hz | world late p99 ms | overloaded | load |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['robots']} | {r['obstacles']} | {r['tree']} ({r['rev']}) | {r.get('status', r['exit'])} "
              f"| {r.get('lost')} | {r.get('collisions')} | {r.get('rate_mean')} / {r.get('rate_min')} "
              f"| {r.get('age_p50')} / {r.get('age_p99')} | {r.get('expired')} | {r.get('skipped')} "
              f"| {r.get('world_rate')} | {r.get('late_p99')} "
              f"| {r.get('overloaded')} | {r['load']} |")
    meta = provenance(rows=rows)  # the project's record: command, git, versions, machine
    print(f"\nmachine: {meta['machine']['cpus']} cpus ({meta['machine']['cpu']['model']}); {meta['created']}")
    if a.out:
        a.out.write_text(json.dumps(meta, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

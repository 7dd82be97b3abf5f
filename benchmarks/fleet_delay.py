"""Collisions of a realtime fleet under added network delay, with and without delay
compensation (issue 10, part 2), in one run.

    .venv/bin/python benchmarks/fleet_delay.py --robots 40 80 --delays 0 0.05 0.1 0.2 \
        --steps 1000 --speed 3 --out docs/results/beyond/fleet-delay

Every run is `foresight launch --mode realtime --rate 10 --method pred` (the paper's method,
poly eta = 0.8 as in the batch delay table; `--method safe`: with the evasive layer) with obstacles at `--speed` x the robot's speed,
and, for a delay > 0, a fault plan that holds back everything every agent receives by that
many seconds from tick 0 to the end (`do = "delay"`, `direction = "in"`). Each (N, delay)
runs compensation on and off back to back, in an order that alternates, with the same world
seed (the same obstacle paths; the robots' own timing is not repeatable). Reports collisions
per 1,000 ticks, the robots lost, and the data age the fleet reports (p50 / p99 of the
agents' age samples, pooled). Every process is ended by PID by the launcher.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def plan(path: Path, n: int, seconds: float) -> Path:
    path.write_text(f'seed = 1\n\n[[action]]\nat = 0\ndo = "delay"\nrandom = {n}\nseconds = {seconds}\n'
                    'direction = "in"\n')
    return path


def one(n: int, delay: float, comp: bool, a: argparse.Namespace, work: Path) -> dict:
    run = f"{a.method}-n{n}-d{round(delay * 1000)}-{'comp' if comp else 'raw'}"
    cmd = [sys.executable, "-m", "orchestrator.cli", "launch", "--mode", "realtime", "--rate", str(a.rate),
           "-n", str(n), "-m", "3", "--method", a.method, "-T", str(a.steps), "--seed", str(a.seed),
           "--set", "prediction.scaling=poly", "--set", "prediction.eta=0.8", "--set", f"obstacles.speed_ratio={a.speed}",
           "--set", f"delay.compensate={'true' if comp else 'false'}", "--out", str(work / run),
           "--no-progress"]
    if delay > 0:
        cmd += ["--faults", str(plan(work / f"{run}.toml", n, delay))]
    load = os.getloadavg()[0]
    t0 = time.time()
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"{run}: exit {p.returncode}\n{p.stderr[-2000:]}")
    (summary,) = (work / run).glob("*/summary.json")
    s = json.loads(summary.read_text())
    ticks = s["ticks"]
    return {"method": a.method, "robots": n, "delay_ms": round(delay * 1000), "compensate": comp, "status": s["status"],
            "ticks": ticks, "collisions": s["collisions"],
            "per_1000_ticks": round(1000 * s["collisions"] / ticks, 2) if ticks else None,
            "agents_lost": s["agents_lost"], "data_age_ms": s.get("data_age_ms"),
            "control_rate_hz": s.get("control_rate_hz"), "mean_potential": s.get("mean_potential"),
            "faults": s.get("faults"), "load_start": round(load, 1), "wall_seconds": round(time.time() - t0, 1)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robots", type=int, nargs="+", default=[40, 80])
    ap.add_argument("--delays", type=float, nargs="+", default=[0.0, 0.05, 0.1, 0.2], metavar="SECONDS")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--rate", type=float, default=10.0)
    ap.add_argument("--speed", type=float, default=3.0, help="obstacle speed / robot speed")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--method", default="pred", choices=["naive", "pred", "safe"])
    ap.add_argument("--out", type=Path, help="directory for rows.json and table.md")
    a = ap.parse_args()
    rows = []
    t0 = time.time()
    with tempfile.TemporaryDirectory(prefix="bench-delay-") as tmp:
        k = 0
        for n in a.robots:
            for delay in a.delays:
                for comp in ((True, False) if k % 2 == 0 else (False, True)):
                    r = one(n, delay, comp, a, Path(tmp))
                    rows.append(r)
                    print(json.dumps({x: r[x] for x in r if x != "faults"}), file=sys.stderr, flush=True)
                k += 1
    lines = [f"method {a.method}, obstacle speed {a.speed:g}x, {a.steps} ticks at {a.rate:g} Hz, world seed {a.seed}",
             "", "| N | added delay ms | compensation | collisions per 1000 ticks | collisions | robots lost | "
             "data age p50 / p99 ms | status |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        age = r["data_age_ms"] or {}
        lines.append(f"| {r['robots']} | {r['delay_ms']} | {'on' if r['compensate'] else 'off'} | "
                     f"{r['per_1000_ticks']} | {r['collisions']} | {r['agents_lost']} | "
                     f"{age.get('p50')} / {age.get('p99')} | {r['status']} |")
    rev = subprocess.run(["git", "describe", "--always", "--dirty"], capture_output=True, text=True,
                         cwd=Path(__file__).resolve().parent).stdout.strip() or None
    info = {"date": time.strftime("%Y-%m-%d %H:%M %Z"), "seconds": round(time.time() - t0), "revision": rev,
            "cpus": os.cpu_count(), "platform": platform.platform(), "load_average_end": os.getloadavg(),
            "argv": sys.argv[1:]}
    print("\n".join(lines))
    print(f"\n{info}")
    if a.out:
        a.out.mkdir(parents=True, exist_ok=True)
        (a.out / "rows.json").write_text(json.dumps({"rows": rows, **info}, indent=1))
        (a.out / "table.md").write_text("\n".join(lines) + f"\n\n{info}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

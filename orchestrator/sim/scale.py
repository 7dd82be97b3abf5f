"""`foresight bench scale`: the batch simulator's cost per robot-step at constant density.

For each method and each swarm size n (default 80, 320, 1280, 5120, 10240) the arena's
radius is 18 sqrt(n / 80) and there are m = round(3 n / 80) obstacles, so every robot
sees on average what it sees in the paper's setup (80 robots, radius 18, 3 obstacles).
Each (method, n) runs in its own child process (`python -m orchestrator.sim.scale
--child ...`): it loads the compiled kernels with a tiny run first, then times one
`simulate` of R runs x T steps. Reported: wall seconds of that call, microseconds per
robot-step (wall / (R n T)), and the child's peak resident memory (getrusage ru_maxrss of
the child itself, which includes the interpreter, numpy and numba: `base` is its RSS
just before the timed call). Progress goes to stderr, the table to stdout.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from core.params import METHODS, Config

__all__ = ["DEFAULT_SIZES", "add_arguments", "bench_scale", "density_overrides", "markdown"]

DEFAULT_SIZES = (80, 320, 1280, 5120, 10240)


def density_overrides(n: int) -> dict[str, Any]:
    """The paper's density (80 robots, radius 18, 3 obstacles) for n robots."""
    return {"run__robots": n, "arena__radius": 18.0 * math.sqrt(n / 80),
            "obstacles__count": math.floor(3 * n / 80 + 0.5)}


def _rss_kib() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


def _child(method: str, n: int, steps: int, runs: int, seed: int) -> dict[str, Any]:
    from orchestrator.sim.batch import simulate

    cfg = Config().replace(run__method=method, run__steps=steps, run__runs=runs, run__seed=seed,
                           **density_overrides(n))
    simulate(cfg.replace(run__steps=3, run__runs=1, **density_overrides(80)))  # load the kernels
    base = _rss_kib()
    t0 = time.perf_counter()
    res = simulate(cfg)
    wall = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    return {"method": method, "n": n, "m": cfg.obstacles.count, "radius": cfg.arena.radius, "runs": runs,
            "steps": steps, "wall_s": wall, "us_per_robot_step": 1e6 * wall / (runs * n * steps),
            "peak_rss_mib": peak / 1024, "base_rss_mib": base / 1024,
            "collisions": int(res.collisions.sum()), "loadavg": os.getloadavg()}


def run_one(method: str, n: int, steps: int, runs: int, seed: int, timeout: float) -> dict[str, Any]:
    cmd = [sys.executable, "-m", "orchestrator.sim.scale", "--child", method, str(n), str(steps), str(runs), str(seed)]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=False)
    if out.returncode != 0:
        raise RuntimeError(f"{method} n={n}: child exited {out.returncode}: {out.stderr.strip()[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def markdown(rows: list[dict[str, Any]]) -> str:
    head = "| method | n | m | radius | wall s | µs per robot-step | peak RSS MiB (base) | collisions | load (1 min) |"
    lines = [head, "|---" * 9 + "|"]
    for r in rows:
        lines.append(f"| {r['method']} | {r['n']} | {r['m']} | {r['radius']:.1f} | {r['wall_s']:.2f} | "
                     f"{r['us_per_robot_step']:.2f} | {r['peak_rss_mib']:.0f} ({r['base_rss_mib']:.0f}) | "
                     f"{r['collisions']} | {r['loadavg'][0]:.2f} |")
    return "\n".join(lines) + "\n"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sizes", type=int, nargs="+", default=list(DEFAULT_SIZES), help="swarm sizes n")
    p.add_argument("--methods", nargs="+", choices=METHODS, default=["naive", "pred", "voro"])
    p.add_argument("--steps", "-T", type=int, default=200)
    p.add_argument("--runs", "-R", type=int, default=2)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--timeout", type=float, default=3600.0, help="seconds per (method, n) child")
    p.add_argument("--out", type=Path, help="write the rows and the machine as JSON here")


def bench_scale(args: argparse.Namespace) -> int:
    rows = []
    t0 = time.perf_counter()
    for method in args.methods:
        for n in args.sizes:
            print(f"[{time.perf_counter() - t0:6.0f} s] {method} n={n} ...", file=sys.stderr, flush=True)
            row = run_one(method, n, args.steps, args.runs, args.seed, args.timeout)
            print(f"    {row['wall_s']:.2f} s, {row['us_per_robot_step']:.2f} µs per robot-step, "
                  f"peak {row['peak_rss_mib']:.0f} MiB", file=sys.stderr, flush=True)
            rows.append(row)
    print(markdown(rows), end="")
    print(f"load average (1, 5, 15 min) at the end: {os.getloadavg()}")
    if args.out:
        from core.provenance import provenance

        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"rows": rows, **provenance()}, indent=1, default=str))
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--child"]:
        method, n, steps, runs, seed = argv[1], *map(int, argv[2:6])
        print(json.dumps(_child(method, n, steps, runs, seed)))
        return 0
    ap = argparse.ArgumentParser(prog="python -m orchestrator.sim.scale", description=__doc__.splitlines()[0])
    add_arguments(ap)
    return bench_scale(ap.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())

"""`foresight bench scale`: the batch simulator's cost per robot-step at constant density.

For each method and each swarm size n (default 80, 320, 1280, 5120, 10240) the arena's
radius is 18 sqrt(n / 80) and there are m = round(3 n / 80) obstacles, so every robot
sees on average what it sees in the paper's setup (80 robots, radius 18, 3 obstacles).
Each (method, n) runs in its own child process (`python -m orchestrator.sim.scale
--child ...`): it loads the compiled kernels with a tiny run first, then times one
`simulate` of R runs x T steps. Reported: wall seconds of that call, microseconds per
robot-step (wall / (R n T), and the same from the child's CPU time, steadier on a shared
machine), and the child's peak resident memory (VmHWM of the child itself, the peak
resident set that getrusage's ru_maxrss also reports, which includes the interpreter,
numpy and numba: in brackets its RSS just before the timed call). The full-range potential (every pair of robots) is sampled only with
`--full-potential`. Progress goes to stderr, the table to stdout.

`--world` measures the world process instead (world/bench.py, in its own process). The
command's arguments are the CLI's (orchestrator/cli/sim.py); this module does the work.
"""

from __future__ import annotations

import json
import math
import os
import resource
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from foresight.core.params import METHODS, Config
from foresight.core.provenance import provenance

from .dense import DENSE_METHODS

__all__ = ["BENCH_METHODS", "DEFAULT_SIZES", "bench_scale", "bench_world", "density_overrides", "markdown", "run_one"]

DEFAULT_SIZES = (80, 320, 1280, 5120, 10240)
# the cell-list methods (safe and bound run on the all-pairs step: docs/beyond.md)
BENCH_METHODS = tuple(m for m in METHODS if m not in DENSE_METHODS)


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def density_overrides(n: int) -> dict[str, Any]:
    """The paper's density (80 robots, radius 18, 3 obstacles) for n robots, spelled out
    (what `[density] robots = 80` derives; the all-pairs code of the "before" rows had no
    density option)."""
    return {"run__robots": n, "arena__radius": 18.0 * math.sqrt(n / 80),
            "obstacles__count": math.floor(3 * n / 80 + 0.5)}


def scale_config(method: str, n: int, steps: int, runs: int, seed: int, full_potential: bool) -> Config:
    """The scale bench's config: `method` at n robots, the paper's density (80 robots of
    the defaults' arena and obstacles) scaled to n."""
    return Config().replace(density__robots=80, run__robots=n, run__method=method, run__steps=steps, run__runs=runs,
                            run__seed=seed, run__full_potential=full_potential)


def _status_kib(field: str) -> int:
    """VmRSS (now) or VmHWM (the peak so far) of this process, KiB; ru_maxrss where there
    is no /proc (it is the same peak, but the kernel updates it lazily)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(f"{field}:"):
                return int(line.split()[1])
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _child(method: str, n: int, steps: int, runs: int, seed: int, full_potential: bool) -> dict[str, Any]:
    from orchestrator.sim.batch import simulate

    cfg = scale_config(method, n, steps, runs, seed, full_potential)
    simulate(cfg.replace(run__steps=3, run__runs=1, run__robots=80))  # load the kernels
    base = _status_kib("VmRSS")
    load = os.getloadavg()
    t0, c0 = time.perf_counter(), _cpu()
    res = simulate(cfg)
    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    peak = _status_kib("VmHWM")
    return {"method": method, "n": n, "m": cfg.obstacles.count, "radius": cfg.arena.radius, "runs": runs,
            "steps": steps, "full_potential": full_potential, "wall_s": wall, "cpu_s": cpu,
            "us_per_robot_step": 1e6 * wall / (runs * n * steps), "cpu_us_per_robot_step": 1e6 * cpu / (runs * n * steps),
            "peak_rss_mib": peak / 1024, "base_rss_mib": base / 1024,
            "collisions": int(res.collisions.sum()), "loadavg": load}


def run_one(method: str, n: int, steps: int, runs: int, seed: int, timeout: float,
            full_potential: bool = False) -> dict[str, Any]:
    """One (method, n) timed in its own child process; its row."""
    cmd = [sys.executable, "-m", "orchestrator.sim.scale", "--child", method, str(n), str(steps), str(runs), str(seed),
           str(int(full_potential))]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=False)
    if out.returncode != 0:
        raise RuntimeError(f"{method} n={n}: child exited {out.returncode}: {out.stderr.strip()[-2000:]}")
    row: dict[str, Any] = json.loads(out.stdout.strip().splitlines()[-1])
    return row


def markdown(rows: list[dict[str, Any]]) -> str:
    """The rows as a markdown table (also the all-pairs code's "before" rows)."""
    head = ("| method | n | m | radius | full-range V | wall s | µs per robot-step | CPU µs per robot-step | "
            "peak RSS MiB (before the run) | collisions | load (1 min) |")
    lines = [head, "|---" * 11 + "|"]
    for r in rows:
        fp = r.get("full_potential", True)  # the all-pairs code always sampled it
        cpu = r.get("cpu_us_per_robot_step")
        lines.append(f"| {r['method']} | {r['n']} | {r['m']} | {r['radius']:.1f} | {'yes' if fp else 'no'} | "
                     f"{r['wall_s']:.2f} | {r['us_per_robot_step']:.2f} | {'' if cpu is None else f'{cpu:.2f}'} | "
                     f"{r['peak_rss_mib']:.0f} ({r['base_rss_mib']:.0f}) | {r['collisions']} | {r['loadavg'][0]:.2f} |")
    return "\n".join(lines) + "\n"


def bench_world(*, robots: Sequence[int], ticks: int, full_potential: bool, timeout: float,
                out: Path | None = None) -> None:
    """The world alone, in its own process (`python -m world.bench`: the orchestrator never
    imports the world), which prints its table to our stdout; with `out`, its rows and the
    provenance are written there as JSON."""
    prov = provenance()  # before the work: the code that ran
    spec: dict[str, Any] = {"robots": list(robots), "ticks": ticks, "full_potential": full_potential}
    if out:
        out.parent.mkdir(parents=True, exist_ok=True)
        spec["out"] = str(out.with_suffix(".rows.json"))
    subprocess.run([sys.executable, "-m", "world.bench", json.dumps(spec)], timeout=timeout, check=True)
    if out:
        rows = json.loads(out.with_suffix(".rows.json").read_text())
        out.write_text(json.dumps({"world_rows": rows, **prov}, indent=1, default=str))
        out.with_suffix(".rows.json").unlink()


def bench_scale(*, sizes: Sequence[int] = DEFAULT_SIZES, methods: Sequence[str] = ("naive", "pred", "voro"),
                steps: int = 200, runs: int = 2, seed: int = 1, timeout: float = 3600.0,
                full_potential: bool = False, out: Path | None = None,
                say: Callable[[str], None] = _say) -> list[dict[str, Any]]:
    """Every (method, n), each in its own child process; say(line) gets the progress. A size
    that fails is said and skipped. With `out`, the rows so far and the provenance are
    written there as JSON after every size. Returns the rows."""
    prov = provenance()  # before the work: the code that ran
    rows: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    say(f"full-range potential {'sampled' if full_potential else 'not sampled (run.full_potential = false)'}")
    for method in methods:
        for n in sizes:
            say(f"[{time.perf_counter() - t0:6.0f} s] {method} n={n} ...")
            try:
                row = run_one(method, n, steps, runs, seed, timeout, full_potential)
            except (RuntimeError, subprocess.TimeoutExpired) as e:  # say so, keep the other sizes
                say(f"    failed: {e}")
                continue
            say(f"    {row['wall_s']:.2f} s, {row['us_per_robot_step']:.2f} µs per robot-step, "
                f"peak {row['peak_rss_mib']:.0f} MiB")
            rows.append(row)
            if out:  # after every size: a long run that is stopped keeps what it measured
                out.parent.mkdir(parents=True, exist_ok=True)
                out.write_text(json.dumps({"rows": rows, **prov}, indent=1, default=str))
    return rows


def main(argv: list[str] | None = None) -> int:
    """The child of run_one: `--child method n steps runs seed full_potential` (nothing else:
    the command is `foresight bench scale`)."""
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] != ["--child"] or len(argv) != 7:
        print("python -m orchestrator.sim.scale is bench scale's child process; run: foresight bench scale",
              file=sys.stderr)
        return 2
    method, n, steps, runs, seed, full = argv[1], *map(int, argv[2:7])
    print(json.dumps(_child(method, n, steps, runs, seed, bool(full))))
    return 0


if __name__ == "__main__":
    sys.exit(main())

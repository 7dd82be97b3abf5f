"""What the roles cost: a lockstep fleet with auth + ACL off, on (the launch default), and with
mutual TLS as well, in one run, alternating, at each N.

    .venv/bin/python benchmarks/fleet_auth.py --robots 10 40 80 --repeat 2 --out auth.json

Each (N, repeat) runs the three variants back to back, in an order rotated per repeat (so no
variant always runs first on a machine whose load drifts), through the very launcher that
`foresight launch` uses (predictive controller, m = 3, fork spawn). Reports the medians of
the world's ticks/s, tick p50 / p99 and the time until the fleet is up, and each variant's
rate relative to "off" from the same repeat. The machine is shared: the load average is
recorded with every run. Every process is ended by PID by the launcher.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

from foresight.core.params import Config
from orchestrator.fleet.launch import LaunchOptions, launch

VARIANTS = {"off": {"auth": False}, "auth": {"auth": True}, "tls": {"auth": True, "tls": True}}


def one(n: int, steps: int, variant: str, work: Path, rep: int) -> dict:
    cfg = Config().replace(run__runs=1, run__robots=n, obstacles__count=3, run__steps=steps, run__method="pred")
    load = os.getloadavg()[0]
    s = launch(cfg, LaunchOptions(out_root=work, run_id=f"{variant}-n{n}-r{rep}", timeout=900.0, **VARIANTS[variant]))
    if s["ticks"] != steps or s["agents_lost"]:
        raise SystemExit(f"{variant} N={n}: {s['ticks']} of {steps} ticks, {s['agents_lost']} lost")
    return {"ticks_per_second": s["ticks_per_second"], "tick_p50_ms": s["tick_p50_ms"],
            "tick_p99_ms": s["tick_p99_ms"], "up_seconds": s["fleet_up_seconds"], "load": round(load, 1),
            "router": s["router"].split("/")[0], "auth": s["auth"], "tls": s["tls"]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robots", type=int, nargs="+", default=[10, 40, 80])
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    names = list(VARIANTS)
    runs: dict[tuple[int, str], list[dict]] = {}
    t0 = time.time()
    with tempfile.TemporaryDirectory(prefix="bench-auth-") as tmp:
        for n in args.robots:
            steps = 200 if n <= 10 else 150 if n <= 40 else 100
            for rep in range(args.repeat):
                order = names[rep % 3:] + names[:rep % 3]
                for v in order:
                    r = one(n, steps, v, Path(tmp), rep)
                    runs.setdefault((n, v), []).append(r)
                    print(f"N={n} rep {rep} {v}: {r}", file=sys.stderr, flush=True)
    rows = []
    print("| N | variant | ticks/s (median) | vs off (per repeat) | tick p50 / p99 ms | fleet up s | load avg (1 min) during |")
    print("|---|---|---|---|---|---|---|")
    for n in args.robots:
        for v in names:
            rs = runs[(n, v)]
            ratios = [r["ticks_per_second"] / o["ticks_per_second"] for r, o in zip(rs, runs[(n, "off")], strict=True)]
            med = {k: round(statistics.median(r[k] for r in rs), 1) for k in
                   ("ticks_per_second", "tick_p50_ms", "tick_p99_ms", "up_seconds")}
            rows.append({"robots": n, "variant": v, **med, "ratio_to_off": [round(x, 2) for x in ratios], "runs": rs})
            print(f"| {n} | {v} | {med['ticks_per_second']} | {' / '.join(f'{x:.2f}' for x in ratios)} | "
                  f"{med['tick_p50_ms']} / {med['tick_p99_ms']} | {med['up_seconds']} | "
                  f"{min(r['load'] for r in rs)}–{max(r['load'] for r in rs)} |")
    info = {"date": time.strftime("%Y-%m-%d %H:%M %Z"), "seconds": round(time.time() - t0),
            "cpus": os.cpu_count(), "platform": platform.platform(), "load_average_end": os.getloadavg()}
    print(f"\n{info}")
    if args.out:
        args.out.write_text(json.dumps({"rows": rows, **info}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

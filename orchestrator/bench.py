"""`foresight bench sim`: batch-simulator speed per method, and the full Fig. 5 protocol."""

from __future__ import annotations

import json
import os
import platform
import sys
import time

from core.params import Config

from .batch import simulate
from .experiments import EXPERIMENTS, run_variants
from .provenance import provenance

__all__ = ["bench_sim"]

BENCH_VARIANTS = (("voro", {}), ("naive", {}), ("pred", {"prediction__scaling": "poly", "prediction__eta": 0.8}),
                  ("pred", {"prediction__scaling": "exp", "prediction__alpha": 0.6}))


def bench_sim(args) -> int:
    prov = provenance()  # taken before the work: the code that ran, not the code at the end
    rows = []
    for method, over in BENCH_VARIANTS:
        cfg = Config().replace(run__method=method, run__runs=args.runs, run__steps=args.steps, run__seed=1, **over)
        simulate(cfg.replace(run__steps=3, run__runs=2))  # compile / load the kernels first
        best = None
        for _ in range(3):  # best of three: the machine is shared and noisy
            t0 = time.perf_counter()
            simulate(cfg)
            dt = time.perf_counter() - t0
            best = dt if best is None else min(best, dt)
        label = method if not over else f"{method} ({over.get('prediction__scaling')})"
        ms = 1e3 * best / (args.runs * args.steps)
        rows.append({"variant": label, "runs": args.runs, "steps": args.steps, "ms_per_run_step": ms})
        print(f"{label:<14} {ms:7.3f} ms per run-step  (n=80, m=3, R={args.runs} batched, best of 3)", flush=True)
    result = {"per_method": rows, "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                                              "load_average_1_5_15": os.getloadavg()}}
    print(f"load average (1, 5, 15 min): {os.getloadavg()}", flush=True)
    if args.full:
        exp = EXPERIMENTS["fig5"]
        print(f"full Fig. 5 protocol: {len(exp.variants)} variants x R={exp.runs} x T={exp.steps}, "
              f"{args.workers} workers ...", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        res = run_variants(exp.variants, Config(), exp.runs, exp.steps, 2012, args.workers)
        wall = time.perf_counter() - t0
        result["fig5_full_seconds"] = wall
        result["load_average_after_fig5"] = os.getloadavg()
        result["fig5_collisions"] = {k: float(r.collisions.mean()) for k, r in res.results.items()}
        print(f"full Fig. 5 protocol wall time: {wall:.1f} s ({wall / 60:.2f} min) with {args.workers} workers")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({**result, **prov}, indent=2, default=str))
    return 0

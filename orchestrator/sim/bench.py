"""`foresight bench sim`: batch-simulator speed per method, and the full Fig. 5 protocol."""

from __future__ import annotations

import json
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from foresight.core.params import Config
from foresight.core.provenance import provenance

from .batch import simulate
from .experiments import EXPERIMENTS
from .variants import run_variants

__all__ = ["bench_sim"]

BENCH_VARIANTS: tuple[tuple[str, dict[str, Any]], ...] = (("voro", {}), ("naive", {}), ("pred", {"prediction__scaling": "poly", "prediction__eta": 0.8}),
                  ("pred", {"prediction__scaling": "exp", "prediction__alpha": 0.6}),
                  ("safe", {"prediction__scaling": "poly", "prediction__eta": 0.8}),
                  ("bound", {"prediction__scaling": "poly", "prediction__eta": 0.8}))


def bench_sim(*, runs: int = 20, steps: int = 300, full: bool = False, workers: int = 2,
              out: Path | None = None, say: Callable[[str], None] = lambda line: None) -> dict[str, Any]:
    """Time every method (best of three, R = runs batched); with full, the whole Fig. 5
    protocol too. say(line) gets a line per result as it comes; returns the results (also
    written as JSON to `out`)."""
    prov = provenance()  # taken before the work: the code that ran, not the code at the end
    rows = []
    for method, over in BENCH_VARIANTS:
        cfg = Config().replace(run__method=method, run__runs=runs, run__steps=steps, run__seed=1, **over)
        simulate(cfg.replace(run__steps=3, run__runs=2))  # compile / load the kernels first
        best = float("inf")
        for _ in range(3):  # best of three: the machine is shared and noisy
            t0 = time.perf_counter()
            simulate(cfg)
            dt = time.perf_counter() - t0
            best = min(best, dt)
        label = method if not over or method != "pred" else f"{method} ({over.get('prediction__scaling')})"
        ms = 1e3 * best / (runs * steps)
        rows.append({"variant": label, "runs": runs, "steps": steps, "ms_per_run_step": ms})
        say(f"{label:<14} {ms:7.3f} ms per run-step  (n=80, m=3, R={runs} batched, best of 3)")
    result: dict[str, Any] = {"per_method": rows, "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                                              "load_average_1_5_15": os.getloadavg()}}
    say(f"load average (1, 5, 15 min): {os.getloadavg()}")
    if full:
        exp = EXPERIMENTS["fig5"]
        say(f"full Fig. 5 protocol: {len(exp.variants)} variants x R={exp.runs} x T={exp.steps}, "
            f"{workers} workers ...")
        t0 = time.perf_counter()
        res = run_variants(exp.variants, Config(), exp.runs, exp.steps, 2012, workers)
        wall = time.perf_counter() - t0
        result["fig5_full_seconds"] = wall
        result["load_average_after_fig5"] = os.getloadavg()
        result["fig5_collisions"] = {k: float(r.collisions.mean()) for k, r in res.results.items()}
        say(f"full Fig. 5 protocol wall time: {wall:.1f} s ({wall / 60:.2f} min) with {workers} workers")
    if out:
        out.parent.mkdir(parents=True, exist_ok=True)
        # the provenance's own "machine" (platform, cpu) and the bench's (its load) in one record
        machine = {**prov.get("machine", {}), **result["machine"]}
        out.write_text(json.dumps({**result, **prov, "machine": machine}, indent=2, default=str))
    return result

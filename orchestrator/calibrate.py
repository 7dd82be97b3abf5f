"""Calibration of the paper's open parameters on the two baselines only.

The paper fixes the arena, sensing range and weights but not the robot's step length or
the collision radius. We fit those two on Voro (58 ± 6.7) and Naiv (11 ± 3.0) collisions
per 5000 steps at n = 80, m = 3 by a grid search, with a seed kept apart from the one the
experiments use. The paper's own method is never run here.
"""

from __future__ import annotations

import itertools
import json
import math
import sys

from core.params import Config

from .experiments import Variant, run_variants
from .provenance import provenance

__all__ = ["TARGETS", "calibrate"]

TARGETS = {"voro": (58.0, 6.7), "naive": (11.0, 3.0)}  # paper, Fig. 5
GRID = {"robot.step": (0.40, 0.45, 0.50), "robot.collision_radius": (0.30, 0.35, 0.40)}


def score(means: dict[str, float], runs: int) -> float:
    """Sum of squared z-scores of the baselines' means against the paper's (std / sqrt(R))."""
    return sum(((means[m] - mu) / (sd / math.sqrt(runs))) ** 2 for m, (mu, sd) in TARGETS.items())


def calibrate(args) -> int:
    from .cli import _progress_bar

    keys = list(GRID)
    points = list(itertools.product(*GRID.values()))
    variants = []
    for pt in points:
        over = tuple(zip(keys, pt))
        tag = ",".join(f"{k.split('.')[-1]}={v:g}" for k, v in over)
        variants += [Variant(f"voro[{tag}]", "voro", over, family="voro"),
                     Variant(f"naive[{tag}]", "naive", over, family="naive")]
    update, close = _progress_bar("calibrate", not args.no_progress)
    try:
        res = run_variants(variants, Config(), args.runs, args.steps, args.seed, args.workers, progress=update)
    finally:
        close()
    rows = []
    for pt in points:
        tag = ",".join(f"{k.split('.')[-1]}={v:g}" for k, v in zip(keys, pt))
        means = {m: float(res.results[f"{m}[{tag}]"].collisions.mean()) for m in TARGETS}
        stds = {m: float(res.results[f"{m}[{tag}]"].collisions.std(ddof=1)) for m in TARGETS}
        rows.append({**dict(zip(keys, pt)), "voro_mean": means["voro"], "voro_std": stds["voro"],
                     "naive_mean": means["naive"], "naive_std": stds["naive"],
                     "score": score(means, args.runs)})
    rows.sort(key=lambda r: r["score"])
    args.out.mkdir(parents=True, exist_ok=True)
    lines = ["| step | collision_radius | Voro mean ± std | Naiv mean ± std | score |", "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['robot.step']:g} | {r['robot.collision_radius']:g} | "
                     f"{r['voro_mean']:.1f} ± {r['voro_std']:.1f} | {r['naive_mean']:.2f} ± {r['naive_std']:.2f} | "
                     f"{r['score']:.2f} |")
    table = "\n".join(lines) + "\n"
    (args.out / "calibration.md").write_text(table)
    (args.out / "calibration.json").write_text(json.dumps(
        {"rows": rows, "targets": TARGETS, "grid": GRID, "runs": args.runs, "steps": args.steps,
         "seed": args.seed, "seconds": res.seconds, **provenance()}, indent=2, default=str))
    print(table)
    best = rows[0]
    print(f"best: robot.step={best['robot.step']:g} robot.collision_radius={best['robot.collision_radius']:g} "
          f"(Voro {best['voro_mean']:.1f}, Naiv {best['naive_mean']:.2f}); {res.seconds:.0f} s", file=sys.stderr)
    return 0

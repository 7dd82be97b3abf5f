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
from collections.abc import Callable
from pathlib import Path

from foresight.core.params import Config
from foresight.core.provenance import provenance

from .variants import Variant, run_variants

__all__ = ["TARGETS", "calibrate"]

TARGETS = {"voro": (58.0, 6.7), "naive": (11.0, 3.0)}  # paper, Fig. 5
# Stage 1: a coarse grid over the two parameters that move both baselines.
STAGE1 = {"robot.step": (0.40, 0.45, 0.50), "robot.collision_radius": (0.30, 0.35, 0.40)}
# Stage 2: points on the Voro = 58 contour interpolated from stage 1 (linear in step at
# each radius: 0.437 at 0.40, 0.464 at 0.35), crossed with the boundary density, which
# moves Naiv but cannot move Voro (the Voronoi law has no boundary term).
STAGE2_POINTS = ((0.44, 0.40), (0.455, 0.375), (0.465, 0.35))
STAGE2_W_BOUNDARY = (0.5, 1.0, 2.0)
# Stage 3: the best stage-2 point; Naiv fell from 15.0 (w_b 0.5) to 9.45 (w_b 1), so the
# target 11 lies between them.
STAGE3_POINT = (0.44, 0.40)
STAGE3_W_BOUNDARY = (0.7, 0.8, 0.9)


def stage_variants(stage: int) -> list[tuple[str, tuple[tuple[str, float], ...], str]]:
    """(tag, overrides, method) for every run of a stage."""
    out = []
    if stage == 1:
        keys = list(STAGE1)
        for pt in itertools.product(*STAGE1.values()):
            over = tuple(zip(keys, pt))
            out += [(_tag(over), over, "voro"), (_tag(over), over, "naive")]
    else:
        points, wbs = (STAGE2_POINTS, STAGE2_W_BOUNDARY) if stage == 2 else ((STAGE3_POINT,), STAGE3_W_BOUNDARY)
        for step, rc in points:
            base = (("robot.step", step), ("robot.collision_radius", rc))
            out.append((_tag(base), base, "voro"))
            for wb in wbs:
                over = (*base, ("potential.w_boundary", wb))
                out.append((_tag(over), over, "naive"))
    return out


def _tag(over) -> str:
    return ",".join(f"{k.split('.')[-1]}={v:g}" for k, v in over)


def score(means: dict[str, float], runs: int) -> float:
    """Sum of squared z-scores of the baselines' means against the paper's (std / sqrt(R))."""
    return sum(((means[m] - mu) / (sd / math.sqrt(runs))) ** 2 for m, (mu, sd) in TARGETS.items())


def calibrate(stage: int, runs: int, steps: int, seed: int, workers: int, out: Path,
              progress: Callable[[int, int], None] | None = None) -> tuple[str, str]:
    """Run one stage's grid; write stage<k>.md / .json under `out`; return (table, best line)."""
    prov = provenance()  # before the work: records the code that ran
    plan = stage_variants(stage)
    variants = [Variant(f"{m}[{tag}]", m, over, family=m) for tag, over, m in plan]
    res = run_variants(variants, Config(), runs, steps, seed, workers, progress=progress)

    def stats(m: str, tag: str) -> tuple[float, float]:
        c = res.results[f"{m}[{tag}]"].collisions
        return float(c.mean()), float(c.std(ddof=1))

    rows = []
    for tag, over, m in plan:
        if m != "naive":
            continue
        d = dict(over)
        vtag = _tag((("robot.step", d["robot.step"]), ("robot.collision_radius", d["robot.collision_radius"])))
        (vm, vs), (nm, ns) = stats("voro", vtag), stats("naive", tag)
        rows.append({**d, "voro_mean": vm, "voro_std": vs, "naive_mean": nm, "naive_std": ns,
                     "score": score({"voro": vm, "naive": nm}, runs)})
    rows.sort(key=lambda r: r["score"])
    out.mkdir(parents=True, exist_ok=True)
    lines = ["| step | collision_radius | w_boundary | Voro mean ± std | Naiv mean ± std | score |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['robot.step']:g} | {r['robot.collision_radius']:g} | "
                     f"{r.get('potential.w_boundary', Config().potential.w_boundary):g} | "
                     f"{r['voro_mean']:.1f} ± {r['voro_std']:.1f} | {r['naive_mean']:.2f} ± {r['naive_std']:.2f} | "
                     f"{r['score']:.2f} |")
    table = "\n".join(lines) + "\n"
    (out / f"stage{stage}.md").write_text(table)
    (out / f"stage{stage}.json").write_text(json.dumps(
        {"rows": rows, "targets": TARGETS, "stage": stage, "plan": plan, "runs": runs, "steps": steps,
         "seed": seed, "seconds": res.seconds, **prov}, indent=2, default=str))
    best = rows[0]
    return table, (f"best: {_tag(tuple((k, v) for k, v in best.items() if '.' in k))} "
                   f"(Voro {best['voro_mean']:.1f}, Naiv {best['naive_mean']:.2f}); {res.seconds:.0f} s")

"""One-at-a-time sensitivity of the results to every open choice the paper leaves to us.

Each row perturbs one parameter away from the calibrated default and reruns Voro, Naiv and
the paper's method (poly, eta = 0.8), all on the same seeds, so the table shows which open
choice drives which difference from the paper.
"""

from __future__ import annotations

import json
from pathlib import Path

from foresight.core.params import Config
from foresight.core.provenance import provenance

from .experiments import Variant, run_variants

__all__ = ["PERTURBATIONS", "run_sensitivity"]

# (row label, dotted overrides, which methods it can affect)
PERTURBATIONS: tuple[tuple[str, tuple[tuple[str, object], ...], tuple[str, ...]], ...] = (
    ("default", (), ("voro", "naive", "poly")),
    ("tau_factor = 3", (("prediction.tau_factor", 3.0),), ("poly",)),
    ("tau_factor = 5", (("prediction.tau_factor", 5.0),), ("poly",)),
    ("tau_factor = 20", (("prediction.tau_factor", 20.0),), ("poly",)),
    ("tau fixed 20 steps", (("prediction.tau_factor", 1e6), ("prediction.tau_max", 20)), ("poly",)),
    ("tau fixed 100 steps", (("prediction.tau_factor", 1e6), ("prediction.tau_max", 100)), ("poly",)),
    ("record_spacing = 2", (("prediction.record_spacing", 2),), ("poly",)),
    ("step = 0.40", (("robot.step", 0.40),), ("voro", "naive", "poly")),
    ("step = 0.55", (("robot.step", 0.55),), ("voro", "naive", "poly")),
    ("w_boundary = 0.3", (("potential.w_boundary", 0.3),), ("naive", "poly")),
    ("w_boundary = 3", (("potential.w_boundary", 3.0),), ("naive", "poly")),
    ("speed_mode = saturate", (("robot.speed_mode", "saturate"),), ("naive", "poly")),
    ("turn_rate = 0.003", (("obstacles.turn_rate", 0.003),), ("voro", "naive", "poly")),
    ("turn_rate = 0.03", (("obstacles.turn_rate", 0.03),), ("voro", "naive", "poly")),
    ("respawn_clearance = 4", (("spawn.respawn_clearance", 4.0),), ("voro", "naive", "poly")),
)

_METHOD = {"voro": ("voro", ()), "naive": ("naive", ()),
           "poly": ("pred", (("prediction.scaling", "poly"), ("prediction.eta", 0.8)))}


def build_variants(base: Config) -> list[tuple[str, str, Variant]]:
    rc = base.robot.collision_radius
    radius_rows = tuple((f"collision_radius = {rc + d:g}", (("robot.collision_radius", round(rc + d, 4)),),
                         ("voro", "naive", "poly")) for d in (-0.05, 0.05))
    rows = []
    for label, over, methods in PERTURBATIONS + radius_rows:
        for m in methods:
            method, extra = _METHOD[m]
            rows.append((label, m, Variant(f"{label} | {m}", method, (*extra, *over), family=m)))
    return rows


def run_sensitivity(base: Config, runs: int, steps: int, seed: int, workers: int, out: Path,
                    progress=None) -> str:
    prov = provenance()  # before the work: records the code that ran
    rows = build_variants(base)
    res = run_variants([v for _, _, v in rows], base, runs, steps, seed, workers, progress=progress)
    table: dict[str, dict[str, tuple[float, float]]] = {}
    potential: dict[str, dict[str, float]] = {}
    for label, m, v in rows:
        r = res.results[v.label]
        c = r.collisions
        table.setdefault(label, {})[m] = (float(c.mean()), float(c.std(ddof=1)) if len(c) > 1 else 0.0)
        potential.setdefault(label, {})[m] = float(r.potential["V"].mean())
    lines = [f"Collisions per run, mean ± std, and the time-mean potential V (R = {runs}, T = {steps}, "
             f"seed {seed}; '=' means the row cannot change that method).", "",
             "| perturbation | Voro | Naiv | ours (poly η=0.8) | V Voro | V Naiv | V ours |",
             "|---|---|---|---|---|---|---|"]
    default = table["default"]

    def cell(cells: dict[str, tuple[float, float]], m: str) -> str:
        if m not in cells:
            return "="
        mu, sd = cells[m]
        return f"{mu:.2f} ± {sd:.2f}"

    for label, cells in table.items():
        pv = potential[label]
        vcells = " | ".join(f"{pv[m]:.1f}" if m in pv else "=" for m in ("voro", "naive", "poly"))
        lines.append(f"| {label} | {cell(cells, 'voro')} | {cell(cells, 'naive')} | {cell(cells, 'poly')} | {vcells} |")
    text = "\n".join(lines) + "\n"
    out.mkdir(parents=True, exist_ok=True)
    (out / "sensitivity.md").write_text(text)
    (out / "sensitivity.json").write_text(json.dumps(
        {"table": table, "potential": potential, "default": default, "runs": runs, "steps": steps, "seed": seed,
         "configs": {v.label: res.configs[v.label].to_dict() for _, _, v in rows},
         "seconds": res.seconds, **prov}, indent=2, default=str))
    return text

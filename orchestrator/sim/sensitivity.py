"""One-at-a-time sensitivity of the results to every open choice the paper leaves to us.

Each row perturbs one parameter away from the calibrated default and reruns Voro, Naiv and
the paper's method (poly, eta = 0.8), all on the same seeds, so the table shows which open
choice drives which difference from the paper. It runs as the experiment SENSITIVITY
(orchestrator/sim/protocol.py) and writes sensitivity.md and sensitivity.json.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from foresight.core.params import Config

from .protocol import Experiment, ExperimentResult, Plan, Report, paper_size
from .variants import Variant

__all__ = ["PERTURBATIONS", "SENSITIVITY", "build_variants"]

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
    """(row label, method family, variant) of every row and method it can affect; the
    collision radius rows perturb the base config's own radius."""
    rc = base.robot.collision_radius
    radius_rows = tuple((f"collision_radius = {rc + d:g}", (("robot.collision_radius", round(rc + d, 4)),),
                         ("voro", "naive", "poly")) for d in (-0.05, 0.05))
    rows = []
    for label, over, methods in PERTURBATIONS + radius_rows:
        for m in methods:
            method, extra = _METHOD[m]
            rows.append((label, m, Variant(f"{label} | {m}", method, (*extra, *over), family=m)))
    return rows


def _plan(exp: Experiment, cfg: Config, runs: int | None, steps: int | None, quick: bool) -> Plan:
    """The rows are derived from the base config (its collision radius)."""
    variants = tuple(v for _, _, v in build_variants(cfg))
    return paper_size(dataclasses.replace(exp, variants=variants), cfg, runs, steps, quick)


def _rows(res: ExperimentResult) -> list[dict[str, Any]]:
    """One row per (perturbation, method): collisions per run (mean, std), V (time mean)."""
    rows = []
    for v in res.variants:
        c = res.results[v.label].collisions
        rows.append({"perturbation": v.label.rsplit(" | ", 1)[0], "method": v.family, "label": v.label,
                     "collisions_mean": float(c.mean()), "collisions_std": float(c.std(ddof=1)) if len(c) > 1 else 0.0,
                     "V_mean": float(res.results[v.label].potential["V"].mean())})
    return rows


def _tables(rows: list[dict[str, Any]]) -> tuple[dict[str, dict[str, tuple[float, float]]], dict[str, dict[str, float]]]:
    table: dict[str, dict[str, tuple[float, float]]] = {}
    potential: dict[str, dict[str, float]] = {}
    for r in rows:
        table.setdefault(r["perturbation"], {})[r["method"]] = (r["collisions_mean"], r["collisions_std"])
        potential.setdefault(r["perturbation"], {})[r["method"]] = r["V_mean"]
    return table, potential


def _markdown(res: ExperimentResult, rows: list[dict[str, Any]]) -> str:
    table, potential = _tables(rows)
    lines = [f"Collisions per run, mean ± std, and the time-mean potential V (R = {res.runs}, T = {res.steps}, "
             f"seed {res.seed}; '=' means the row cannot change that method).", "",
             "| perturbation | Voro | Naiv | ours (poly η=0.8) | V Voro | V Naiv | V ours |",
             "|---|---|---|---|---|---|---|"]

    def cell(cells: dict[str, tuple[float, float]], m: str) -> str:
        if m not in cells:
            return "="
        mu, sd = cells[m]
        return f"{mu:.2f} ± {sd:.2f}"

    for label, cells in table.items():
        pv = potential[label]
        vcells = " | ".join(f"{pv[m]:.1f}" if m in pv else "=" for m in ("voro", "naive", "poly"))
        lines.append(f"| {label} | {cell(cells, 'voro')} | {cell(cells, 'naive')} | {cell(cells, 'poly')} | {vcells} |")
    return "\n".join(lines) + "\n"


def _record(res: ExperimentResult) -> dict[str, Any]:
    """sensitivity.json: both tables, the size and seed, every config, the wall time and the provenance."""
    table, potential = _tables(_rows(res))
    return {"table": table, "potential": potential, "default": table["default"], "runs": res.runs,
            "steps": res.steps, "seed": res.seed,
            "configs": {label: c.to_dict() for label, c in res.configs.items()},
            "seconds": res.seconds, **res.provenance}


SENSITIVITY = Experiment(
    "sensitivity", "One-at-a-time sensitivity to the open choices",
    tuple(v for _, _, v in build_variants(Config())), runs=10, steps=5000, quick_runs=2, quick_steps=100,
    report=Report(rows=_rows, markdown=_markdown, provenance=_record,
                  files={"table_md": "sensitivity.md", "provenance": "sensitivity.json"}),
    planner=_plan)

"""The report of the paper's experiments (Figs. 5-8): their table rows, the markdown table
(with the paper's Fig. 5 numbers beside ours) and their figures (orchestrator/sim/figures.py).
The one writer (orchestrator/sim/protocol.py) puts them on disk."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import numpy as np

from .protocol import ExperimentResult, Report
from .variants import Variant

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["FIG5_REPORT", "PAPER_FIG5", "markdown_table", "potential_ratio", "summarize", "sweep_report"]

# The paper's Fig. 5 numbers, shown side by side (never used by any computation).
PAPER_FIG5 = {
    "Voro": (58, 6.7), "Naiv": (11, 3.0),
    "exp alpha=0.4": (2.3, 1.7), "exp alpha=0.6": (0.25, 0.55), "exp alpha=0.8": (0.70, 0.73),
    "poly eta=0.2": (0.50, 0.51), "poly eta=0.4": (0.40, 0.68), "poly eta=0.6": (0.25, 0.72),
    "poly eta=0.8": (0.30, 0.57), "poly eta=1": (0.45, 0.69), "poly eta=1.2": (0.25, 0.44),
}


def potential_ratio(ours: np.ndarray, base: np.ndarray) -> np.ndarray:
    """Ratio of the run-averaged potentials at each sampled step: (R, S), (R, S) -> (S,)."""
    return ours.mean(axis=0) / base.mean(axis=0)


def _baseline_for(res: ExperimentResult, v: Variant, family: str) -> Variant | None:
    for u in res.variants:
        if u.family == family and u.x == v.x:
            return u
    return None


def summarize(res: ExperimentResult, potential: str = "V") -> list[dict[str, Any]]:
    """One row per variant: collisions per run (mean, std), the time-mean potential and, for
    the predictive variants, the ratios of the run-averaged potentials to each baseline's at
    the same x (time mean; V and V_sensed)."""
    rows = []
    for v in res.variants:
        r = res.results[v.label]
        c = r.collisions.astype(float)
        row: dict[str, Any] = {
            "label": v.label, "method": v.method, "family": v.family, "x": v.x,
            "runs": len(c), "steps": res.configs[v.label].run.steps,
            "collisions_mean": float(c.mean()), "collisions_std": float(c.std(ddof=1)) if len(c) > 1 else 0.0,
            "V_mean": float(r.potential[potential].mean()),
        }
        for fam, key in (("voro", "ratio_vs_voro"), ("naive", "ratio_vs_naive")):
            b = _baseline_for(res, v, fam)
            if b is not None and v.family in ("poly", "exp"):
                for pname, suffix in ((potential, ""), ("V_sensed", "_sensed")):
                    if pname in r.potential:
                        row[key + suffix] = float(np.mean(potential_ratio(
                            r.potential[pname], res.results[b.label].potential[pname])))
        rows.append(row)
    return rows


def _fmt(x: float) -> str:
    return f"{x:.2f}" if abs(x) < 10 else f"{x:.1f}"


def markdown_table(rows: list[dict[str, Any]], paper: dict | None = None) -> str:
    """The rows as a markdown table; with `paper`, its numbers (label -> mean, std) beside ours."""
    has_x = any(r["x"] is not None for r in rows)
    head = (["x"] if has_x else []) + ["variant", "runs", "steps", "collisions mean ± std"]
    if paper:
        head.append("paper mean ± std")
    head += ["V (time mean)", "V ratio vs Voro", "V ratio vs Naiv", "V_sensed ratio vs Voro", "vs Naiv"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = ([f"{r['x']:g}"] if has_x else []) + [r["label"], str(r["runs"]), str(r["steps"]),
                                                      f"{_fmt(r['collisions_mean'])} ± {_fmt(r['collisions_std'])}"]
        if paper:
            p = paper.get(r["label"])
            cells.append(f"{p[0]:g} ± {p[1]:g}" if p else "")
        cells.append(f"{r['V_mean']:.1f}")
        cells += [f"{r[k]:.4f}" if k in r else "" for k in
                  ("ratio_vs_voro", "ratio_vs_naive", "ratio_vs_voro_sensed", "ratio_vs_naive_sensed")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _plot_fig5(res: ExperimentResult, rows: list[dict[str, Any]]) -> Figure:
    from .figures import plot_fig5  # matplotlib only when a figure is drawn

    return plot_fig5(res, rows)


def _plot_sweep(res: ExperimentResult, rows: list[dict[str, Any]]) -> Figure:
    from .figures import plot_sweep

    return plot_sweep(res, rows)


# table.md shows the paper's numbers beside ours; the printed table does not (it stays narrow)
FIG5_REPORT = Report(rows=summarize, markdown=lambda res, rows: markdown_table(rows, PAPER_FIG5),
                     printed=lambda res, rows: markdown_table(rows), plot=_plot_fig5, figure="fig5.png")
SWEEP_REPORT = Report(rows=summarize, markdown=lambda res, rows: markdown_table(rows), plot=_plot_sweep)


def sweep_report(name: str) -> Report:
    """The report of a Fig. 6-8 sweep, its figure named after it."""
    return dataclasses.replace(SWEEP_REPORT, figure=f"{name}.png")

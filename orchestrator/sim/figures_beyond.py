"""Figures of `foresight experiment beyond` (orchestrator/sim/beyond.py), one per part
(the ablation has none); each returns the matplotlib Figure, which the writer saves."""

from __future__ import annotations

from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.figure import Figure

from .protocol import ExperimentResult

__all__ = ["plot_delay", "plot_fig5", "plot_speed"]

STYLE = {"naive": ("Naiv", "#1f77b4", "s"), "poly": ("paper's method (poly η=0.8)", "#2ca02c", "o"),
         "safe": ("safe (field + evasive layer)", "#d62728", "^"), "bound": ("bound (true future)", "#7f7f7f", "v"),
         "poly+comp": ("paper's method + delay compensation", "#9467bd", "D"),
         "safe+comp": ("safe + delay compensation", "#ff7f0e", "P"),
         "safe+comp+disc": ("safe + compensation + first-sight disc", "#8c564b", "X")}


def _lines(ax, rows: list[dict[str, Any]], floor: float) -> None:
    for fam, (lab, col, mk) in STYLE.items():
        rs = [r for r in rows if r["family"] == fam]
        if not rs:
            continue
        xs = [r["x"] for r in rs]
        ys = [max(r["collisions_mean"], floor) for r in rs]
        ax.errorbar(xs, ys, yerr=[r["collisions_std"] for r in rs], marker=mk, capsize=3, color=col, label=lab)


def plot_speed(res: ExperimentResult, rows: list[dict[str, Any]]) -> Figure:
    """The speed part: collisions (log) and the potential ratio to the paper's method against speed."""
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    steps, runs = rows[0]["steps"], rows[0]["runs"]
    floor = 0.5 / (runs * 1.0)  # zero drawn at half of one collision in all runs
    _lines(a1, rows, floor)
    a1.set_yscale("log")
    a1.set_xlabel("obstacle speed / robot speed")
    a1.set_ylabel(f"collisions per run of {steps} steps (log; 0 drawn at {floor:g})")
    a1.set_title(f"n=80, m=3, T={steps}, R={runs}, same runs for every method", fontsize=9)
    a1.legend(fontsize=7)
    for fam in ("safe", "bound"):
        rs = [r for r in rows if r["family"] == fam and "V_ratio_vs_ref" in r]
        a2.plot([r["x"] for r in rs], [r["V_ratio_vs_ref"] for r in rs], marker=STYLE[fam][2],
                color=STYLE[fam][1], label=f"{fam} / paper's method")
    a2.axhline(1.0, color="k", lw=0.6, ls=":")
    a2.set_xlabel("obstacle speed / robot speed")
    a2.set_ylabel("potential V ratio (time mean)")
    a2.legend(fontsize=7)
    fig.tight_layout()
    return fig


def plot_fig5(res: ExperimentResult, rows: list[dict[str, Any]]) -> Figure:
    """The Fig. 5 part: V(safe) / V(paper's method) against time."""
    ref = next(v for v in res.variants if v.family == "poly")
    var = next(v for v in res.variants if v.family == "safe")
    a, b = res.results[var.label], res.results[ref.label]
    ratio = a.potential["V"].mean(axis=0) / b.potential["V"].mean(axis=0)
    fig, ax = plt.subplots(figsize=(7, 3.6))
    ax.plot(a.metric_steps, ratio, lw=0.8, color=STYLE["safe"][1])
    ax.axhline(1.0, color="k", lw=0.6, ls=":")
    for lim in (0.99, 1.01):
        ax.axhline(lim, color="k", lw=0.5, ls="--")
    cs = {r["family"]: r for r in rows}
    ax.set_title(f"V(safe) / V(paper's method), n=80, m=3, R={cs['safe']['runs']}; collisions per run: "
                 f"safe {cs['safe']['collisions_mean']:.2f}, paper {cs['poly']['collisions_mean']:.2f}", fontsize=8)
    ax.set_xlabel("time step")
    ax.set_ylabel("potential ratio (±1 % dashed)")
    fig.tight_layout()
    return fig


def plot_delay(res: ExperimentResult, rows: list[dict[str, Any]]) -> Figure:
    """The delay part: collisions against the sensing delay per variant family."""
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    runs, steps = rows[0]["runs"], rows[0]["steps"]
    _lines(ax, rows, 0.0)
    ax.set_xlabel("sensing delay d (steps)")
    ax.set_ylabel(f"collisions per run of {steps} steps")
    ax.set_title(f"n=80, m=3, speed 3x, R={runs}, common random numbers", fontsize=9)
    ax.set_xticks(sorted({r["x"] for r in rows}))
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig

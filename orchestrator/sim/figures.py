"""Figures in the paper's layout: collision table/bars on top, potential ratios below.

Each function returns the matplotlib Figure; ExperimentResult.write saves and closes it.
"""

from __future__ import annotations

from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from .protocol import ExperimentResult

__all__ = ["COLORS", "plot_fig5", "plot_sweep"]

COLORS = {"voro": "#d62728", "naive": "#1f77b4", "poly": "#2ca02c", "exp": "#9467bd"}


def _smooth(y: np.ndarray, k: int) -> np.ndarray:
    if k <= 1 or len(y) < 2 * k:
        return y
    c = np.cumsum(np.insert(y, 0, 0.0))
    out = (c[k:] - c[:-k]) / k
    return np.concatenate([y[: k - 1], out])


def _ratio_panel(ax, res: ExperimentResult, base_family: str, potential: str = "V") -> None:
    base = next(v for v in res.variants if v.family == base_family)
    b = res.results[base.label].potential[potential].mean(axis=0)
    n_samples = len(b)
    k = max(1, n_samples // 50)  # moving average over 2% of the run
    for fam, ls, cmap in (("poly", "-", plt.get_cmap("viridis")), ("exp", "--", plt.get_cmap("plasma"))):
        variants = [v for v in res.variants if v.family == fam]
        for i, v in enumerate(variants):
            r = res.results[v.label]
            ratio = r.potential[potential].mean(axis=0) / b
            ax.plot(r.metric_steps, _smooth(ratio, k), lw=1.0, ls=ls, color=cmap(0.85 * i / max(1, len(variants) - 1)),
                    label=v.label.replace("eta=", "η=").replace("alpha=", "α="))
    ax.axhline(1.0, color="k", lw=0.6, ls=":")
    ax.set_xlabel("time step")
    step = res.results[base.label].metric_steps
    ax.set_ylabel(f"V(ours) / V({base.label})" + (f"  [moving mean, {k * (step[1] - step[0])} steps]" if k > 1 else ""))
    ax.legend(fontsize=7, ncol=3)


def plot_fig5(res: ExperimentResult, rows: list[dict[str, Any]]) -> Figure:
    """Fig. 5: collisions per variant (with the predictive ones again on their own scale),
    and below the potential ratios of ours over each baseline against time."""
    fig = plt.figure(figsize=(11, 7.5))
    gs = fig.add_gridspec(2, 2, height_ratios=[1, 1.1])
    ax = fig.add_subplot(gs[0, :])
    labels = [r["label"].replace("eta=", "η=").replace("alpha=", "α=") for r in rows]
    means = [r["collisions_mean"] for r in rows]
    stds = [r["collisions_std"] for r in rows]
    colors = [COLORS[r["family"]] for r in rows]
    ax.bar(range(len(rows)), means, yerr=stds, color=colors, capsize=3)
    top = max(m + s for m, s in zip(means, stds)) or 1.0
    for i, (m, s) in enumerate(zip(means, stds)):
        ax.text(i, m + s + 0.02 * top, f"{m:.2f}", ha="center", fontsize=7)
    ax.set_xticks(range(len(rows)), labels, rotation=20, fontsize=8)
    ax.set_ylabel("collisions per run (mean ± std)")
    _zoom_inset(ax, rows, labels, means, stds, colors)
    cfg = next(iter(res.configs.values()))
    ax.set_title(f"Fig. 5: collisions, n={cfg.run.robots}, m={cfg.obstacles.count}, "
                 f"T={cfg.run.steps}, R={rows[0]['runs']}")
    for j, fam in enumerate(("voro", "naive")):
        a = fig.add_subplot(gs[1, j])
        _ratio_panel(a, res, fam)
        a.set_title(f"potential ratio, ours over {'Voro' if fam == 'voro' else 'Naiv'}", fontsize=9)
    fig.tight_layout()
    return fig


def _zoom_inset(ax, rows, labels, means, stds, colors) -> None:
    """The predictive variants' bars again, on their own scale: next to Voro's ~60 they are
    a few pixels tall. Drawn over the empty upper right of the main panel."""
    ours = [i for i, r in enumerate(rows) if r["family"] in ("poly", "exp")]
    if not ours:
        return
    top = max(means[i] + stds[i] for i in ours) or 1.0
    ins = ax.inset_axes([0.27, 0.32, 0.72, 0.6])
    ins.bar(range(len(ours)), [means[i] for i in ours], yerr=[stds[i] for i in ours],
            color=[colors[i] for i in ours], capsize=2)
    for k, i in enumerate(ours):
        ins.text(k, means[i] + stds[i] + 0.02 * top, f"{means[i]:.2f}", ha="center", fontsize=6)
    ins.set_ylim(0, 1.15 * top)
    ins.set_xticks(range(len(ours)), [labels[i] for i in ours], fontsize=6, rotation=20)
    ins.tick_params(axis="y", labelsize=6)
    ins.set_title("ours only, own scale (collisions per run)", fontsize=7)


def plot_sweep(res: ExperimentResult, rows: list[dict[str, Any]]) -> Figure:
    """Figs. 6-8: collisions against the swept quantity per method, and the potential ratios
    of ours over each baseline (time mean) against it."""
    exp = res.experiment
    cfg = next(iter(res.configs.values()))
    title = f"{exp.title}: T={cfg.run.steps}, R={rows[0]['runs']}, {exp.fixed}"
    xlabel = exp.xlabel or "x"
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for fam, lab in (("voro", "Voro"), ("naive", "Naiv"), ("poly", "ours (poly η=0.8)")):
        rs = [r for r in rows if r["family"] == fam]
        xs = np.array([r["x"] for r in rs])
        a1.errorbar(xs, [r["collisions_mean"] for r in rs], yerr=[r["collisions_std"] for r in rs],
                    marker="o", capsize=3, color=COLORS[fam], label=lab)
    a1.set_xlabel(xlabel)
    a1.set_ylabel("collisions per run (mean ± std)")
    a1.legend()
    a1.set_title(title)
    rs = [r for r in rows if r["family"] == "poly"]
    poly_x = [r["x"] for r in rs]
    a2.plot(poly_x, [r["ratio_vs_voro"] for r in rs], marker="o", color=COLORS["voro"], label="ours / Voro")
    a2.plot(poly_x, [r["ratio_vs_naive"] for r in rs], marker="s", color=COLORS["naive"], label="ours / Naiv")
    a2.axhline(1.0, color="k", lw=0.6, ls=":")
    a2.set_xlabel(xlabel)
    a2.set_ylabel("potential ratio (time mean)")
    a2.legend()
    fig.tight_layout()
    return fig

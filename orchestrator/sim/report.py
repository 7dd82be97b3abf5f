"""Tables (markdown + CSV), raw data and figures for an experiment's results."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np

from foresight.core.seeds import seeds_record

from .experiments import ExperimentResult, Variant

__all__ = ["potential_ratio", "summarize", "write_events", "write_report", "write_runs"]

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


def write_runs(res: ExperimentResult, path: Path) -> None:
    """collisions.csv: the collisions of every run of every variant (label, run, collisions)."""
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["label", "run", "collisions"])
        for v in res.variants:
            r = res.results[v.label]
            for rid, c in zip(r.run_ids, r.collisions, strict=True):
                w.writerow([v.label, int(rid), int(c)])


def write_events(res: ExperimentResult, path: Path) -> None:
    """events.csv: every collision of every run of every variant (label, run, step, robot, obstacle)."""
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["label", "run", "step", "robot", "obstacle"])
        for v in res.variants:
            for e in res.results[v.label].events:
                w.writerow([v.label, *map(int, e)])


def write_report(res: ExperimentResult, out: Path, name: str, provenance: dict[str, Any]) -> dict[str, Path]:
    out.mkdir(parents=True, exist_ok=True)
    rows = summarize(res)
    paper = PAPER_FIG5 if name == "fig5" else None
    files = {"table_md": out / "table.md", "table_csv": out / "table.csv", "runs_csv": out / "collisions.csv",
             "potential": out / "potential.npz", "provenance": out / "provenance.json",
             "figure": out / f"{name}.png", "events": out / "events.csv"}
    files["table_md"].write_text(markdown_table(rows, paper))
    with files["table_csv"].open("w", newline="") as f:
        keys = list(dict.fromkeys(k for r in rows for k in r))  # first appearance: same order every run
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    write_runs(res, files["runs_csv"])
    write_events(res, files["events"])
    arrays = {}
    for i, v in enumerate(res.variants):
        r = res.results[v.label]
        arrays[f"v{i}_steps"] = r.metric_steps
        for k, a in r.potential.items():
            arrays[f"v{i}_{k}"] = a
    np.savez_compressed(files["potential"], labels=np.array([v.label for v in res.variants]), **arrays)
    prov = dict(provenance)
    prov["experiment"] = name
    prov["seconds"] = res.seconds
    prov["configs"] = {label: c.to_dict() for label, c in res.configs.items()}
    prov["seeds"] = seeds_record(next(iter(res.configs.values())).run.seed)
    files["provenance"].write_text(json.dumps(prov, indent=2, default=str))
    from .figures import plot_experiment  # matplotlib only when a report is written

    plot_experiment(res, rows, name, files["figure"])
    return files

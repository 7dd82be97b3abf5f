"""`foresight experiment scale`: does the predictive method's advantage hold in large swarms?

Collisions per robot per 1000 steps against the swarm size n at the paper's density
(`[density] robots = 80`: arena radius 18 sqrt(n / 80), m = round(3 n / 80) obstacles), for
Voro, Naiv and ours (poly, eta = 0.8, as in Figs. 6-8). Every size gets about the same
number of robot-steps: R(n) = max(1, round(R_big n_big / n)) runs of T steps, so small
swarms are not left with a handful of collisions. The full-range potential is not sampled
(run.full_potential = false: it needs every pair of robots); V_sensed per robot is.

Rates: the total collisions of a (method, n) over its robot-steps, with a 95 % interval
treating the count as Poisson (normal approximation; for a count of 0 the upper bound is
3 / exposure, the rule of three).
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from foresight.core.params import Config
from foresight.core.seeds import seeds_record
from orchestrator.sim.experiments import ExperimentResult, Variant, run_variants
from orchestrator.sim.report import write_events

__all__ = ["SCALE", "SCALE_QUICK", "ScaleProtocol", "rates", "run_scale", "write_scale_report"]

FAMILIES = (("voro", "Voro", "voro", ()), ("naive", "Naiv", "naive", ()),
            ("poly", "ours (poly eta=0.8)", "pred", (("prediction.scaling", "poly"), ("prediction.eta", 0.8))))


@dataclass(frozen=True)
class ScaleProtocol:
    sizes: tuple[int, ...]
    steps: int
    big_runs: int  # runs at the largest size; smaller sizes get proportionally more

    def runs(self, n: int) -> int:
        return max(1, round(self.big_runs * max(self.sizes) / n))

    def variants(self) -> list[Variant]:
        out = []
        for n in self.sizes:
            for family, label, method, over in FAMILIES:
                out.append(Variant(f"{label} n={n}", method, (*over, ("run.robots", n)), float(n), family,
                                   runs=self.runs(n)))
        return out


SCALE = ScaleProtocol(sizes=(80, 320, 1280, 5120, 10240), steps=1000, big_runs=1)
SCALE_QUICK = ScaleProtocol(sizes=(80, 320, 1280, 5120), steps=300, big_runs=1)


def scale_base(cfg: Config) -> Config:
    """The experiment's base: the given configuration at the paper's density (unless it
    sets its own), without the full-range potential."""
    if not cfg.density.robots:
        cfg = cfg.replace(density__robots=80, density__radius=18.0, density__obstacles=3)
    return cfg.replace(run__full_potential=False)


def run_scale(protocol: ScaleProtocol, cfg: Config, seed: int, workers: int,
              progress: Callable[[int, int], None] | None = None) -> ExperimentResult:
    res = run_variants(protocol.variants(), scale_base(cfg), runs=1, steps=protocol.steps, seed=seed,
                       workers=workers, progress=progress)
    res.meta["protocol"] = {"sizes": list(protocol.sizes), "steps": protocol.steps, "big_runs": protocol.big_runs,
                            "runs": {n: protocol.runs(n) for n in protocol.sizes}}
    return res


def rates(res: ExperimentResult) -> list[dict[str, Any]]:
    """One row per (method, n): collisions per robot per 1000 steps with its interval."""
    rows = []
    for v in res.variants:
        r, cfg = res.results[v.label], res.configs[v.label]
        n, runs, steps = cfg.run.robots, len(r.collisions), cfg.run.steps
        exposure = n * runs * steps / 1000.0  # robot-thousand-steps
        count = int(r.collisions.sum())
        half = 1.96 * math.sqrt(count) / exposure
        rows.append({"family": v.family, "label": v.label.rsplit(" n=", 1)[0], "n": n, "m": cfg.obstacles.count,
                     "radius": cfg.arena.radius, "runs": runs, "steps": steps, "robot_steps": n * runs * steps,
                     "collisions": count, "rate": count / exposure,
                     "rate_lo": max(0.0, count / exposure - half),
                     "rate_hi": count / exposure + half if count else 3.0 / exposure,
                     "V_sensed_per_robot": float(r.potential["V_sensed"].mean()) / n})
    return rows


def markdown_table(rows: list[dict[str, Any]]) -> str:
    fams = [f for f, *_ in FAMILIES]
    labels = {f: next(r["label"] for r in rows if r["family"] == f) for f in fams}
    head = ["n", "m", "arena radius", "runs × steps"] + [f"{labels[f]}" for f in fams] + ["ours / Naiv", "ours / Voro"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for n in sorted({r["n"] for r in rows}):
        by = {r["family"]: r for r in rows if r["n"] == n}
        a = by[fams[0]]
        cells = [str(n), str(a["m"]), f"{a['radius']:.1f}", f"{a['runs']} × {a['steps']}"]
        cells += [f"{by[f]['rate']:.3f} [{by[f]['rate_lo']:.3f}, {by[f]['rate_hi']:.3f}] ({by[f]['collisions']})"
                  for f in fams]
        for base in ("naive", "voro"):
            cells.append(f"{by['poly']['rate'] / by[base]['rate']:.3f}" if by[base]["rate"] > 0 else "")
        lines.append("| " + " | ".join(cells) + " |")
    return ("Collisions per robot per 1000 steps [95 % interval] (collisions), constant density\n\n"
            + "\n".join(lines) + "\n")


def write_scale_report(res: ExperimentResult, out: Path, provenance: dict[str, Any]) -> dict[str, Path]:
    out.mkdir(parents=True, exist_ok=True)
    rows = rates(res)
    files = {"table_md": out / "table.md", "table_csv": out / "table.csv", "runs_csv": out / "collisions.csv",
             "events": out / "events.csv", "provenance": out / "provenance.json", "figure": out / "scale.png"}
    files["table_md"].write_text(markdown_table(rows))
    with files["table_csv"].open("w", newline="") as f:
        dw = csv.DictWriter(f, fieldnames=list(rows[0]))
        dw.writeheader()
        dw.writerows(rows)
    with files["runs_csv"].open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["label", "n", "run", "collisions"])
        for v in res.variants:
            r = res.results[v.label]
            for rid, c in zip(r.run_ids, r.collisions, strict=True):
                w.writerow([v.label, res.configs[v.label].run.robots, int(rid), int(c)])
    write_events(res, files["events"])
    prov = dict(provenance)
    prov["experiment"] = "scale"
    prov["seconds"] = res.seconds
    prov["protocol"] = res.meta.get("protocol")
    prov["configs"] = {label: c.to_dict() for label, c in res.configs.items()}
    prov["seeds"] = seeds_record(next(iter(res.configs.values())).run.seed)
    files["provenance"].write_text(json.dumps(prov, indent=2, default=str))
    plot_scale(rows, files["figure"], next(iter(res.configs.values())).run.steps)
    return files


def plot_scale(rows: list[dict[str, Any]], path: Path, steps: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from orchestrator.sim.figures import COLORS

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for k, (fam, label, *_) in enumerate(FAMILIES):
        rs = sorted((r for r in rows if r["family"] == fam), key=lambda r: r["n"])
        xs = np.array([r["n"] for r in rs]) * 1.04 ** (k - 1)  # side by side, so the bars do not hide each other
        y = np.array([r["rate"] for r in rs])
        err = np.array([[r["rate"] - r["rate_lo"] for r in rs], [r["rate_hi"] - r["rate"] for r in rs]])
        a1.errorbar(xs, y, yerr=err, marker="o", capsize=3, color=COLORS[fam], label=label.replace("eta", "η"))
        a2.plot(xs, [r["V_sensed_per_robot"] for r in rs], marker="o", color=COLORS[fam], label=label.replace("eta", "η"))
    sizes = sorted({r["n"] for r in rows})
    for a in (a1, a2):
        a.set_xscale("log", base=2)
        a.set_xticks(sizes, [str(n) for n in sizes])
        a.minorticks_off()
        a.set_xlabel("number of robots n (constant density: radius 18·√(n/80), m = 3n/80)")
        a.legend(fontsize=8)
    a1.set_ylabel("collisions per robot per 1000 steps")
    a1.set_title(f"collisions at constant density, T={steps} (95 % intervals)")
    a2.set_ylabel("V_sensed per robot (time mean)")
    a2.set_title("sensed potential per robot")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)

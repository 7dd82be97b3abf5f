"""The paper's experiments (Figs. 5-8) on the batch simulator, run across worker processes.

Every variant of an experiment uses the same base seed, so run r of every method sees the
same initial robots (for equal n) and the same obstacle trajectories (common random
numbers). Runs are split across workers by run index; results do not depend on the split.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import multiprocessing as mp
import queue as _queue
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from foresight.core.params import Config

from .batch import BatchResult, simulate

__all__ = ["EXPERIMENTS", "Experiment", "ExperimentResult", "Variant", "run_variants"]


@dataclass(frozen=True)
class Variant:
    label: str  # e.g. "Voro", "Naiv", "poly eta=0.8"
    method: str
    overrides: tuple[tuple[str, Any], ...] = ()  # dotted config keys
    x: float | None = None  # the swept value in Figs. 6-8
    family: str = ""  # "voro" | "naive" | "poly" | "exp"
    runs: int | None = None  # this variant's own number of runs (default: the experiment's)

    def config(self, base: Config, runs: int, steps: int, seed: int) -> Config:
        runs = self.runs or runs
        cfg = base.replace(run__method=self.method, run__runs=runs, run__steps=steps, run__seed=seed)
        return cfg.replace(**{k.replace(".", "__"): v for k, v in self.overrides})


def _baselines(x: float | None = None, extra: tuple = ()) -> list[Variant]:
    return [Variant("Voro", "voro", extra, x, "voro"), Variant("Naiv", "naive", extra, x, "naive")]


def _poly(eta: float, x: float | None = None, extra: tuple = ()) -> Variant:
    return Variant(f"poly eta={eta:g}", "pred",
                   (("prediction.scaling", "poly"), ("prediction.eta", eta), *extra), x, "poly")


def _exp(alpha: float) -> Variant:
    return Variant(f"exp alpha={alpha:g}", "pred",
                   (("prediction.scaling", "exp"), ("prediction.alpha", alpha)), None, "exp")


@dataclass(frozen=True)
class Experiment:
    name: str
    title: str
    variants: tuple[Variant, ...]
    runs: int  # the paper's R
    steps: int  # the paper's T
    quick_runs: int
    quick_steps: int
    xname: str | None = None  # swept quantity (Figs. 6-8)
    xlabel: str | None = None
    fixed: str = ""


def _sweep(name: str, title: str, key: str, values, xname: str, xlabel: str, fixed: str) -> Experiment:
    variants = []
    for v in values:
        extra = ((key, v),)
        for var in [*_baselines(v, extra), _poly(0.8, v, extra)]:
            variants.append(dataclasses.replace(var, label=f"{var.label} {xname}={v:g}"))
    return Experiment(name, title, tuple(variants), runs=50, steps=1000, quick_runs=4, quick_steps=300,
                      xname=xname, xlabel=xlabel, fixed=fixed)


EXPERIMENTS: dict[str, Experiment] = {
    "fig5": Experiment(
        "fig5", "Effect of the scaling function (Fig. 5)",
        tuple(_baselines() + [_exp(a) for a in (0.4, 0.6, 0.8)]
              + [_poly(e) for e in (0.2, 0.4, 0.6, 0.8, 1.0, 1.2)]),
        runs=20, steps=5000, quick_runs=4, quick_steps=500, fixed="n=80, m=3"),
    "fig6": _sweep("fig6", "Number of robots (Fig. 6)", "run.robots", (40, 60, 80, 100, 120), "n",
                   "number of robots n", "m=3, eta=0.8"),
    "fig7": _sweep("fig7", "Number of obstacles (Fig. 7)", "obstacles.count", (1, 2, 3, 4, 5), "m",
                   "number of obstacles m", "n=80, eta=0.8"),
    "fig8": _sweep("fig8", "Obstacle speed (Fig. 8)", "obstacles.speed_ratio", (1.5, 3.0, 4.5), "speed",
                   "obstacle speed / robot speed", "n=80, m=3, eta=0.8"),
}


@dataclass
class ExperimentResult:
    experiment: Experiment | None
    variants: list[Variant]
    configs: dict[str, Config]
    results: dict[str, BatchResult]
    seconds: float
    meta: dict[str, Any] = field(default_factory=dict)


def _job(cfg: Config, run_ids: list[int], q: Any) -> BatchResult:
    """Worker body: simulate a chunk of runs, reporting progress every few steps."""
    pending = 0
    every = max(1, cfg.run.steps // 100)

    def tick(k: int) -> None:
        nonlocal pending
        pending += k
        if pending >= every:
            q.put(pending * len(run_ids))
            pending = 0

    res = simulate(cfg, run_ids, progress=tick if q is not None else None)
    if q is not None and pending:
        q.put(pending * len(run_ids))
    return res


def _chunks(runs: int, n_variants: int, workers: int) -> list[list[int]]:
    """Keep a variant's runs in one batch (bigger batches amortise per-step overhead), but
    split them when there are fewer variants than workers so every core has work."""
    parts = 1 if n_variants >= 2 * workers else max(1, math.ceil(2 * workers / n_variants))
    parts = min(parts, runs)
    bounds = np.linspace(0, runs, parts + 1).astype(int)
    return [list(range(a, b)) for a, b in itertools.pairwise(bounds) if b > a]


def run_variants(variants: list[Variant] | tuple[Variant, ...], base: Config, runs: int, steps: int,
                 seed: int, workers: int = 1,
                 progress: Callable[[int, int], None] | None = None) -> ExperimentResult:
    """Run every variant for `runs` x `steps`. progress(done, total) in run-steps."""
    t0 = time.perf_counter()
    labels = [v.label for v in variants]
    if len(set(labels)) != len(labels):
        raise ValueError(f"variant labels must be unique: {labels}")
    configs = {v.label: v.config(base, runs, steps, seed) for v in variants}
    total = sum(c.run.runs * c.run.steps for c in configs.values())
    done = 0
    parts: dict[str, list[BatchResult]] = {v.label: [] for v in variants}
    if workers <= 1:
        for v in variants:
            def tick(k: int, _r=configs[v.label].run.runs) -> None:
                nonlocal done
                done += k * _r
                if progress:
                    progress(done, total)
            parts[v.label].append(simulate(configs[v.label], list(range(configs[v.label].run.runs)), progress=tick))
    else:
        ctx = mp.get_context("spawn")  # never fork a process that may hold threads or sessions
        with ctx.Manager() as manager, ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            q = manager.Queue()
            futures = {}
            # longest jobs first: Voronoi and the largest swarms
            # (the work of a job: robots x runs, Voronoi about twice the others')
            order = sorted(variants, key=lambda v: -(configs[v.label].run.robots * configs[v.label].run.runs
                                                     * (2 if v.method == "voro" else 1)))
            for v in order:
                for chunk in _chunks(configs[v.label].run.runs, len(variants), workers):
                    futures[pool.submit(_job, configs[v.label], chunk, q)] = v.label
            remaining = set(futures)
            while remaining:
                finished, remaining = wait(remaining, timeout=0.2, return_when=FIRST_COMPLETED)
                for f in finished:
                    parts[futures[f]].append(f.result())  # re-raises a worker's error here
                while True:
                    try:
                        done += q.get_nowait()
                    except _queue.Empty:
                        break
                if progress:
                    progress(min(done, total), total)
    results = {}
    for label, ps in parts.items():
        ps.sort(key=lambda r: int(r.run_ids[0]))
        results[label] = BatchResult.concat(ps)
    return ExperimentResult(None, list(variants), configs, results, time.perf_counter() - t0)

"""Variants of a configuration, run on the batch simulator across worker processes: the
engine under every experiment (orchestrator/sim/protocol.py runs an experiment through it).

Every variant of an experiment uses the same base seed, so run r of every method sees the
same initial robots (for equal n) and the same obstacle trajectories (common random
numbers). Runs are split across workers by run index; results do not depend on the split.
"""

from __future__ import annotations

import itertools
import math
import multiprocessing as mp
import queue as _queue
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any

import numpy as np

from foresight.core.params import Config

from .batch import BatchResult, simulate

__all__ = ["Variant", "VariantRuns", "run_variants"]


@dataclass(frozen=True)
class Variant:
    """One configuration of an experiment: a method and dotted overrides of the base config."""

    label: str  # e.g. "Voro", "Naiv", "poly eta=0.8"
    method: str
    overrides: tuple[tuple[str, Any], ...] = ()  # dotted config keys
    x: float | None = None  # the swept value in Figs. 6-8
    family: str = ""  # "voro" | "naive" | "poly" | "exp"
    runs: int | None = None  # this variant's own number of runs (default: the experiment's)

    def config(self, base: Config, runs: int, steps: int, seed: int) -> Config:
        """The base config with this variant's method, overrides and size."""
        runs = self.runs or runs
        cfg = base.replace(run__method=self.method, run__runs=runs, run__steps=steps, run__seed=seed)
        return cfg.replace(**{k.replace(".", "__"): v for k, v in self.overrides})


@dataclass
class VariantRuns:
    """What run_variants returns: every variant's config and batch result, and the wall time."""

    variants: list[Variant]
    configs: dict[str, Config]
    results: dict[str, BatchResult]
    seconds: float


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
                 progress: Callable[[int, int], None] | None = None) -> VariantRuns:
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
    return VariantRuns(list(variants), configs, results, time.perf_counter() - t0)

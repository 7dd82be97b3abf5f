"""Lock-step check of the cell-list simulator against the frozen all-pairs step
(tests/orchestrator/sim/allpairs.py): both run the same config, every robot position of every
step is compared bit for bit (np.array_equal), and the first step where they part is
reported with the run and robot, before any chaos hides where it began.

    python -m tests.orchestrator.sim.lockstep [--runs 20] [--steps 5000] [--seed 2012] [LABEL ...]

LABEL: Fig. 5 variants (default: Voro, Naiv, exp alpha=0.4, poly eta=0.8). Slow for the
defaults (a Fig. 5 run's worth of work, twice); tests/orchestrator/sim/test_bit_identity.py runs
short cases of the same comparison.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from foresight.core.params import Config
from orchestrator.sim.batch import simulate
from orchestrator.sim.experiments import EXPERIMENTS
from tests.orchestrator.sim.allpairs import simulate_all_pairs


def first_difference(cfg: Config) -> str | None:
    """None if the two simulators agree bit for bit on every state, events and potentials."""
    ours: list[np.ndarray] = []
    theirs: list[np.ndarray] = []
    res = simulate(cfg, trajectory_hook=lambda t, p, o: ours.append(p.copy()))
    collisions, events, potential = simulate_all_pairs(cfg, trajectory_hook=lambda t, p, o: theirs.append(p.copy()))
    for t, (a, b) in enumerate(zip(ours, theirs, strict=True)):
        if not np.array_equal(a, b):
            r, i = np.argwhere(a != b)[0][:2]
            return f"positions part at step {t}, run {r}, robot {i}: {a[r, i].tolist()} vs {b[r, i].tolist()}"
    if not np.array_equal(res.events, events):
        return "events differ"
    if not np.array_equal(res.collisions, collisions):
        return "collisions differ"
    for k in potential:
        if not np.array_equal(res.potential[k], potential[k]):
            return f"potential {k} differs"
    return None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("labels", nargs="*", default=["Voro", "Naiv", "exp alpha=0.4", "poly eta=0.8"])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--seed", type=int, default=2012)
    args = ap.parse_args(argv)
    variants = {v.label: v for v in EXPERIMENTS["fig5"].variants}
    bad = 0
    for label in args.labels:
        diff = first_difference(variants[label].config(Config(), args.runs, args.steps, args.seed))
        print(f"{label}: {'bit-identical' if diff is None else diff}", flush=True)
        bad += diff is not None
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())

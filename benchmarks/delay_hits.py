"""What the robots knew when they hit something under sensing delay (docs/beyond.md, part 2).

    .venv/bin/python benchmarks/delay_hits.py --delay 2 --runs 4 --steps 600

Runs `safe` with delayed sensing (speed 3x, compensation on, the batch simulator) and, for
every collision, looks at the step before it: how many records of the obstacle the robot
held (0: not sensed at the sample time; 1: no heading; 2: constant velocity; 3: the
curve) and how far the layer's predicted position of it at the present was from its true
position. The layer is wrapped to keep the futures it computed (foresight.core.control.layer); the
run itself is unchanged.
"""

from __future__ import annotations

import argparse
from collections import Counter

import numpy as np

import foresight.core.control as control
from foresight.core.geometry import make_arena
from foresight.core.params import Config
from foresight.core.traces import predicted_future
from orchestrator.sim.batch import simulate


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--delay", type=int, default=2)
    ap.add_argument("--runs", type=int, default=4)
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--first-sight", default="static", choices=["static", "disc"])
    a = ap.parse_args()
    cfg = Config().replace(run__runs=a.runs, run__steps=a.steps, obstacles__speed_ratio=3.0, run__method="safe",
                           delay__steps=a.delay, safety__first_sight=a.first_sight)
    seen: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    layer = control.layer

    def keep(perc, cfg, v, d, fut=None):
        f = predicted_future(perc, cfg.safety, cfg.obstacles.turn_radius_min, make_arena(cfg.arena))
        seen[int(np.asarray(perc.now).ravel()[0])] = (f[..., 0, :].copy(), perc.obs_count.copy())
        return layer(perc, cfg, v, d, fut)

    truth: dict[int, np.ndarray] = {}
    control.layer = keep
    try:
        res = simulate(cfg, trajectory_hook=lambda t, rob, obs: truth.__setitem__(t, obs.copy()))
    finally:
        control.layer = layer
    by_count: dict[int, list[float]] = {}
    for run, step, robot, obstacle in res.events:
        t = int(step) - 1  # the event is the move from t to t + 1
        if t not in seen or t not in truth:
            continue
        now_pred, count = seen[t]
        err = float(np.linalg.norm(now_pred[run, robot, obstacle] - truth[t][run, obstacle]))
        by_count.setdefault(int(count[run, robot, obstacle]), []).append(err)
    total = sum(len(v) for v in by_count.values())
    print(f"safe, delay {a.delay} steps, compensation on, first_sight {a.first_sight}, speed 3x, "
          f"R={a.runs}, T={a.steps}: {int(res.collisions.sum())} collisions, {total} looked at")
    print("| records held at the step before the hit | hits | share | predicted position now: error median / p90 |")
    print("|---|---|---|---|")
    for c in sorted(by_count):
        e = np.array(by_count[c])
        print(f"| {c} | {len(e)} | {len(e) / total:.0%} | {np.median(e):.2f} / {np.quantile(e, 0.9):.2f} |")
    print(dict(Counter({c: len(v) for c, v in by_count.items()})))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

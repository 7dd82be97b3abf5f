"""Cases and digests for the bit-identity guard (tests/orchestrator/sim/test_bit_identity.py).

The reference digests in tests/data/bit_identity.json were computed by `python -m
tests.orchestrator.sim.bit_identity --write` at revision 989f17c, before the spatial grid of
issue 11 existed (sensing, repulsion and Voronoi over all pairs). Do not regenerate them
to make the test pass: a changed digest means the simulator's results changed.

Constant-density sizes are written as explicit overrides (arena radius 18 sqrt(n/80),
m = round(3 n / 80)) so the cases do not depend on the density option they guard.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
from pathlib import Path

import numpy as np

from foresight.core.params import Config

REFERENCE = Path(__file__).resolve().parents[2] / "data" / "bit_identity.json"
REVISION = "989f17c"


def dense(n: int) -> dict:
    """The constant-density overrides for n robots (80 robots, radius 18, 3 obstacles)."""
    return {"run__robots": n, "arena__radius": 18.0 * math.sqrt(n / 80), "obstacles__count": math.floor(3 * n / 80 + 0.5)}


STRESS = {"robot__collision_radius": 1.0, "obstacles__speed_ratio": 3.0}  # many respawns


def _cases() -> dict[str, dict]:
    out = {}
    for method in ("naive", "pred", "voro"):
        for n in (20, 80, 320):
            out[f"{method}-n{n}"] = {"run__method": method, **dense(n)}
        out[f"{method}-n320-stress"] = {"run__method": method, **dense(320), **STRESS}
    out["pred-exp-n80"] = {"run__method": "pred", "prediction__scaling": "exp", "prediction__alpha": 0.6}
    out["pred-spacing2-n80"] = {"run__method": "pred", "prediction__record_spacing": 2, **STRESS}
    out["pred-h1.5-spacing3-n80"] = {"run__method": "pred", "potential__h": 1.5, "prediction__record_spacing": 3}
    out["naive-h1.5-n80"] = {"run__method": "naive", "potential__h": 1.5, **STRESS}
    out["voro-saturate-n80"] = {"run__method": "voro", "robot__speed_mode": "saturate", **STRESS}
    return out


CASES = _cases()
BASE = {"run__runs": 2, "run__steps": 200, "run__seed": 11}
WORLD_CASES = {"world-n320-stress": {**dense(320), **STRESS, "run__steps": 200, "run__seed": 11},
               "world-n80": {"run__steps": 200, "run__seed": 3, **STRESS}}


class Digest:
    def __init__(self) -> None:
        self.h = hashlib.sha256()

    def add(self, a) -> None:
        a = np.ascontiguousarray(a)
        self.h.update(str((a.dtype.str, a.shape)).encode())
        self.h.update(a.tobytes())

    def hex(self) -> str:
        return self.h.hexdigest()


def _digest(*arrays) -> str:
    d = Digest()
    for a in arrays:
        d.add(a)
    return d.hex()


def batch_digests(name: str) -> dict[str, str]:
    from orchestrator.sim.batch import simulate

    cfg = Config().replace(**BASE, **CASES[name])
    traj = Digest()
    res = simulate(cfg, trajectory_hook=lambda t, p, o: traj.add(p))
    out = {"trajectory": traj.hex(), "events": _digest(res.events), "collisions": _digest(res.collisions),
           "final_positions": _digest(res.final_positions)}
    for k in sorted(res.potential):
        out[f"potential.{k}"] = _digest(res.potential[k])
    out["collisions_total"] = int(res.collisions.sum())
    return out


def world_digests(name: str) -> dict[str, str]:
    """WorldSim driven by synthetic moves (a seeded random walk of at most one step,
    projected into the arena): the judge, the respawns and the potential samples."""
    from world.sim import WorldSim

    cfg = Config().replace(**WORLD_CASES[name])
    w = WorldSim(cfg)
    for _ in range(cfg.run.robots):
        w.activate(w.join()[0])
    w.start()
    g = np.random.default_rng(99)
    pos, hits = Digest(), []
    for _ in range(cfg.run.steps):
        ids = sorted(w.pos)
        cur = np.array([w.pos[i] for i in ids])
        ang = g.uniform(0, 2 * np.pi, len(ids))
        step = cfg.robot.step * np.sqrt(g.random(len(ids)))
        new = w.arena.project_inside(cur + step[:, None] * np.stack([np.cos(ang), np.sin(ang)], -1))
        for h in w.advance({i: new[k] for k, i in enumerate(ids)}):
            hits.append((h.tick, h.robot, h.obstacle, *h.respawn))
        pos.add(w.positions())
    return {"positions": pos.hex(), "collisions": _digest(np.array(hits, dtype=float).reshape(-1, 5)),
            "potential": _digest(np.array(w.potential, dtype=float)), "collisions_total": len(hits)}


def machine_fingerprint() -> str:
    """Digest of the transcendental functions the simulator uses (numpy's, which may be
    SIMD builds, and libm's through numba) on fixed inputs: where it differs from the
    reference's, the stored digests cannot apply, whatever the simulator does."""
    import numba

    @numba.njit
    def libm(x, y):
        out = np.empty((6, x.size))
        for i in range(x.size):
            out[0, i] = math.asinh(x[i])
            out[1, i] = math.atan2(x[i], y[i])
            out[2, i] = math.cos(x[i])
            out[3, i] = abs(x[i]) ** -1.5
            out[4, i] = math.sqrt(abs(x[i]))
            out[5, i] = math.sin(x[i])
        return out

    g = np.random.default_rng(12345)
    x = g.standard_normal(4096) * 10.0 ** g.uniform(-3, 3, 4096)
    y = g.standard_normal(4096)
    return _digest(np.cos(x), np.sin(x), np.arctan2(x, y), np.arcsinh(x), np.abs(x) ** 1.5, np.mod(x, 2 * np.pi),
                   libm(x, y))


def compute_all() -> dict[str, dict]:
    out = {name: batch_digests(name) for name in CASES}
    out.update({name: world_digests(name) for name in WORLD_CASES})
    return out


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        sys.exit("usage: python -m tests.orchestrator.sim.bit_identity --write  (only from the code being guarded)")
    data = {"revision": REVISION, "base": BASE, "machine": machine_fingerprint(), "cases": compute_all()}
    REFERENCE.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    print(f"wrote {REFERENCE}")

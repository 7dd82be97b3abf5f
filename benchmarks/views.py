"""What the per-cell views cost the world, and what they save a robot, per lockstep tick.

    python benchmarks/views.py                 # N = 80, 160, 320; m = 3
    python benchmarks/views.py -n 80 --repeat 50

World: `WorldSession.publish_cells` of one tick (grouping, encoding with the sender's
validation, the puts into a bus that drops them), with the robots at their initial
positions of seed 0: the views alone (the default), views and the cells' own `cell` states
(`cell_states = on`, what the live view needs), and the cells alone (what the world sent
before the views). Robot: decoding and checking what one robot takes in for a tick, the
view of its cell against the `cell` states of every occupied cell of its old focus (the
cells covering sensing range + one step), as the agent's session does (the key's parse
cached, the positions checked against their cells). Best of `--repeat` timings of
`--number` calls each, in ms per tick (world) and µs per robot and tick (robot).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import timeit
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # runnable from a checkout

from agent.session import AgentSession
from agent.terms import JoinTerms
from foresight import wire
from foresight.bus import Sample
from foresight.core.nodeopts import AgentOptions, WorldOptions
from foresight.core.params import Config
from world.session import WorldSession


class _Drop:
    """A bus that takes every put and keeps nothing."""

    def put(self, key: str, payload: bytes, drop: bool = False) -> None:
        pass


class _Keep(_Drop):
    def __init__(self) -> None:
        self.puts: list[tuple[str, bytes]] = []

    def put(self, key: str, payload: bytes, drop: bool = False) -> None:
        self.puts.append((key, payload))


class _Sink:
    def view(self, cell, msg) -> None:
        pass

    def cell(self, cell, msg) -> None:
        pass


def _world(n: int, m: int, cell_states: str, bus) -> WorldSession:
    cfg = Config().replace(run__robots=n, obstacles__count=m, run__seed=0)
    w = WorldSession(WorldOptions(run="bench", cell_states=cell_states), bus, cfg)
    for _ in range(n):
        rid, _ = w.sim.join()
        w.sim.activate(rid)
    return w


def _cells_only(w: WorldSession) -> None:
    """The world before the views: one `cell` message per occupied cell."""
    w._put_cell_states(0, sorted(w._by_cell().items()), True, False, None)


def world_ms(n: int, m: int, number: int, repeat: int) -> dict[str, float]:
    out = {}
    for name, states, fn in (("views", "off", None), ("views+cells", "on", None), ("cells", "off", _cells_only)):
        w = _world(n, m, states, _Drop())
        call = (lambda w=w: w.publish_cells(0)) if fn is None else (lambda w=w, fn=fn: fn(w))
        out[name] = 1e3 * min(timeit.repeat(call, number=number, repeat=repeat)) / number
    return out


def robot_us(n: int, m: int, number: int, repeat: int) -> dict[str, float]:
    """Mean over the robots of one tick: decode + check of its view / of its focus cells."""
    keep = _Keep()
    w = _world(n, m, "on", keep)
    w.publish_cells(0)
    got = {k: p for k, p in keep.puts}
    cfg = w.cfg
    a = AgentSession(AgentOptions(run="bench"), _Drop())
    a.joined(JoinTerms(id=0, pos=(0.0, 0.0), t=0, m=m, steps=cfg.run.steps, cfg=cfg, cell_size=w.cell_size,
                       pose_deadline=2.0))  # the run's geometry, as a join reply would grant it
    a.sink = _Sink()
    focus = cfg.robot.sensing_range + cfg.robot.step * (1.0 + 1e-6)
    views, cells = [], []
    for _, p in sorted(w.sim.pos.items()):
        c = wire.cell_of(p, w.cell_size)
        views.append([Sample(wire.view_key("bench", c), got[wire.view_key("bench", c)])])
        cells.append([Sample(k, got[k]) for k in (wire.cell_key("bench", c)
                                                   for c in wire.cells_covering(p, focus, w.cell_size)) if k in got])

    def take(batches, kind):
        check = a._view if kind == "view" else _check_cell(a)
        for batch in batches:
            for s in batch:
                check(a.keys.parse(s.key).args, wire.decode(kind, s.payload))

    out = {}
    for name, kind, batches in (("view", "view", views), ("cells", "cell", cells)):
        best = min(timeit.repeat(lambda b=batches, k=kind: take(b, k), number=number, repeat=repeat))
        out[name] = 1e6 * best / number / len(batches)
    out["cells_per_robot"] = sum(map(len, cells)) / len(cells)
    return out


def _check_cell(a: AgentSession):
    """The agent's check of a `cell` state before the views (positions inside its key's cell)."""
    import itertools
    import math
    import operator

    def check(cell, msg) -> None:
        size = itertools.repeat(a.terms.cell_size)
        for xy in (msg["robot_xy"], msg["obstacle_xy"]):
            if xy and (set(map(math.floor, map(operator.truediv, xy[0::2], size))) != {cell[0]}
                       or set(map(math.floor, map(operator.truediv, xy[1::2], size))) != {cell[1]}):
                raise wire.WireError("outside")
    return check


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("-n", type=int, nargs="+", default=[80, 160, 320])
    ap.add_argument("-m", type=int, default=3)
    ap.add_argument("--number", type=int, default=5)
    ap.add_argument("--repeat", type=int, default=30)
    args = ap.parse_args()
    print(f"# nproc {os.cpu_count()}, {platform.platform()}, load average {os.getloadavg()}")
    print("| N | world: views ms | views + cells ms | cells only ms | robot: its view µs | its focus cells µs "
          "| cells per robot |")
    print("|---|---|---|---|---|---|---|")
    for n in args.n:
        wm = world_ms(n, args.m, args.number, args.repeat)
        ru = robot_us(n, args.m, args.number, args.repeat)
        print(f"| {n} | {wm['views']:.2f} | {wm['views+cells']:.2f} | {wm['cells']:.2f} | {ru['view']:.1f} | "
              f"{ru['cells']:.1f} | {ru['cells_per_robot']:.1f} |")


if __name__ == "__main__":
    main()

"""The world process's own cost per lockstep tick, without Zenoh (`foresight bench scale
--world`, which runs it as its own process: `python -m world.bench '{"robots": [100, 250]}'`).

For each N at the paper's density (arena radius 18 sqrt(N / 80), m = round(3 N / 80)
obstacles) a WorldSession with a bus that only counts bytes, and the lockstep loop beside
it, run `--ticks` ticks of what the world does per tick besides waiting: decode and accept
N move messages (encoded beforehand, as the agents send them; `WorldSession.dispatch` ->
`LockstepWorld.move`), judge and respawn and step the obstacles (`WorldSim.advance`, the
potential sampled every metric_every ticks) and build and encode the cell states
(`WorldSession.publish_cells`). The moves are synthetic: a seeded random
walk of at most one step per robot, projected into the arena. Reported: CPU ms per tick
of each part (process time: steadier than wall time on a shared machine), and ticks/s of
the world alone (1 / their sum, and from wall time): the ceiling the world puts on a
lockstep fleet of N robots, whatever the agents and the network do.

The command's options are the CLI's (orchestrator/cli/sim.py); this process takes them as
one JSON object (keys robots, ticks, full_potential, out; see DEFAULTS).
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from typing import Any, cast

import numpy as np

from foresight import wire
from foresight.bus import BusLike, Sample
from foresight.core.nodeopts import WorldOptions
from foresight.core.params import Config

from .lockstep import LockstepWorld
from .session import WorldSession

__all__ = ["DEFAULTS", "bench_world", "main", "markdown"]

# what `python -m world.bench` runs without a spec (bench scale --world's defaults)
DEFAULTS: dict[str, Any] = {"robots": [100, 250, 500, 1000], "ticks": 200, "full_potential": None, "out": None}


class _CountingBus:
    """Stands in for foresight.bus.Bus where the bench calls it (`put` only): every put is
    counted, nothing is sent."""

    def __init__(self) -> None:
        self.puts = 0
        self.bytes = 0

    def put(self, key: str, payload: bytes, drop: bool = False) -> None:
        self.puts += 1
        self.bytes += len(payload)


def _config(n: int, full_potential: bool | None) -> Config:
    over = {"run__robots": n, "arena__radius": 18.0 * math.sqrt(n / 80), "obstacles__count": math.floor(3 * n / 80 + 0.5),
            "run__steps": 10**6, "run__method": "pred", "run__seed": 5}
    if full_potential is not None:
        over["run__full_potential"] = full_potential
    return Config().replace(**over)


def bench_world(n: int, ticks: int, full_potential: bool | None = None) -> dict[str, Any]:
    """`ticks` ticks of the world's own work for n robots; the row (CPU ms per part, ticks/s)."""
    cfg = _config(n, full_potential)
    bus = _CountingBus()
    # only bus.put is called: the bench never declares, so no other BusLike member is needed
    session = WorldSession(WorldOptions(run="bench"), cast(BusLike, bus), cfg)
    loop = LockstepWorld(session)  # the session hands it the moves
    sim = session.sim
    for _ in range(n):
        sim.activate(sim.join()[0])
    sim.start()
    g = np.random.default_rng(7)
    parts = {"moves": 0.0, "advance": 0.0, "cells": 0.0}
    collisions = 0
    wall = 0.0
    for _ in range(ticks):
        t = sim.t
        ids = sorted(sim.pos)
        cur = np.array([sim.pos[i] for i in ids])
        ang = g.uniform(0.0, 2 * np.pi, len(ids))
        step = cfg.robot.step * np.sqrt(g.random(len(ids)))
        new = sim.arena.project_inside(cur + step[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=-1))
        samples = [Sample(wire.move_key("bench", rid), wire.encode("move", seq=t + 1, time=0.0, t=t, id=rid,
                                                                    pos=[float(x), float(y)]))
                   for rid, (x, y) in zip(ids, new.tolist(), strict=True)]
        w0, c0 = time.perf_counter(), time.process_time()
        loop.moves = {}
        for s in samples:
            session.dispatch(s)
        c1 = time.process_time()
        collisions += len(sim.advance(loop.moves))
        c2 = time.process_time()
        session.publish_cells(sim.t)
        c3, w3 = time.process_time(), time.perf_counter()
        parts["moves"] += c1 - c0
        parts["advance"] += c2 - c1
        parts["cells"] += c3 - c2
        wall += w3 - w0
    ms = {k: 1e3 * v / ticks for k, v in parts.items()}
    cpu = sum(ms.values())
    return {"n": n, "m": cfg.obstacles.count, "ticks": ticks, **{f"{k}_cpu_ms": v for k, v in ms.items()},
            "tick_cpu_ms": cpu, "tick_wall_ms": 1e3 * wall / ticks, "ticks_per_s_cpu": 1e3 / cpu,
            "ticks_per_s_wall": ticks / wall, "cell_messages_per_tick": bus.puts / ticks,
            "cell_kib_per_tick": bus.bytes / ticks / 1024, "collisions": collisions,
            "full_potential": getattr(cfg.run, "full_potential", True), "loadavg": os.getloadavg()}


def markdown(rows: list[dict[str, Any]]) -> str:
    """The rows as a markdown table."""
    head = ("| N | m | full-range V | moves ms | advance ms | cells ms | tick ms CPU (wall) | world ticks/s CPU "
            "(wall) | cell messages / tick | KiB / tick | load (1 min) |")
    lines = [head, "|---" * 11 + "|"]
    for r in rows:
        lines.append(f"| {r['n']} | {r['m']} | {'yes' if r['full_potential'] else 'no'} | {r['moves_cpu_ms']:.2f} | "
                     f"{r['advance_cpu_ms']:.2f} | {r['cells_cpu_ms']:.2f} | {r['tick_cpu_ms']:.2f} "
                     f"({r['tick_wall_ms']:.2f}) | {r['ticks_per_s_cpu']:.0f} ({r['ticks_per_s_wall']:.0f}) | "
                     f"{r['cell_messages_per_tick']:.0f} | {r['cell_kib_per_tick']:.1f} | {r['loadavg'][0]:.2f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Run the bench for every N of the spec (argv[0], JSON; DEFAULTS without one): progress
    on stderr, the table on stdout, the rows as JSON to spec["out"] if given."""
    argv = sys.argv[1:] if argv is None else argv
    try:
        given = json.loads(argv[0]) if argv else {}
        if len(argv) > 1 or not isinstance(given, dict) or not set(given) <= set(DEFAULTS):
            raise ValueError
    except ValueError:
        print(f"python -m world.bench: give one JSON object with keys among {sorted(DEFAULTS)}, not {argv} "
              "(the command is: foresight bench scale --world)", file=sys.stderr)
        return 2
    spec = {**DEFAULTS, **given}
    bench_world(10, 3)  # load the compiled kernels first
    rows = []
    for n in spec["robots"]:
        print(f"world N={n} ...", file=sys.stderr, flush=True)
        rows.append(bench_world(n, spec["ticks"], spec["full_potential"]))
    print(markdown(rows), end="")
    if spec["out"]:
        with open(spec["out"], "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())

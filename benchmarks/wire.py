"""Encode and decode cost of every wire message kind, in µs per message.

    python benchmarks/wire.py                      # the current foresight.wire
    git show REV:foresight/wire.py > /tmp/wire_old.py   # an older single-file revision ...
    python benchmarks/wire.py --baseline /tmp/wire_old.py   # ... timed in the same run

The messages are the sizes a fleet of 80 robots and 3 obstacles sends (seeded, so every
run times the same bytes): a `cell` state of 4 robots and 1 obstacle (lockstep) and the
same with the relayed `robot_time`, a `tick` listing 80 robots in 28 occupied cells with
one respawn, and one of every other kind. Each figure is the best of `--repeat` timings
of `--number` calls: many short timings (about 1 ms each), because on a shared machine
under load the minimum of short windows still finds some that nobody preempted, where
the minimum of a few long ones does not (at load 30, best of 15 x 2000 calls gave
figures 5-10x off for some kinds; best of 50 x 200 matched a quiet run).
With `--baseline` both modules are timed alternately, kind by kind, so their ratio comes
from one run under the same load.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import platform
import random
import sys
import timeit
from pathlib import Path
from types import ModuleType

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # runnable from a checkout

from foresight import wire
from foresight.core.params import Config


def samples() -> dict[str, dict]:
    """name -> (kind, fields): one representative message per kind, hot ones first."""
    rnd = random.Random(2012)
    n, m, size = 80, 3, 8.000008
    cells: dict[tuple[int, int], tuple[list[int], list[int]]] = {}
    pos = {}
    for rid in range(n):
        x, y = rnd.uniform(-18, 18), rnd.uniform(-18, 18)
        pos[rid] = [x, y]
        cells.setdefault(wire.cell_of((x, y), size), ([], []))[0].append(rid)
    for oid in range(m):
        x, y = rnd.uniform(-18, 18), rnd.uniform(-18, 18)
        cells.setdefault(wire.cell_of((x, y), size), ([], []))[1].append(oid)
    # pad to 28 occupied cells (the count at N = 80 with the default cell size)
    extra = [(cx, cy) for cx in range(-3, 3) for cy in range(-3, 3) if (cx, cy) not in cells]
    rid = n
    while len(cells) < 28:
        cells[extra.pop()] = ([rid], [])
        pos[rid] = [0.5, 0.5]
        rid += 1
    tick_cells = [[cx, cy, rob, obs] for (cx, cy), (rob, obs) in sorted(cells.items())]
    rob = [0, 3, 17, 42]
    cell = dict(t=1234, cx=-1, cy=2, robots=rob, robot_xy=[c for r in rob for c in pos[r]],
                obstacles=[1], obstacle_xy=[rnd.uniform(-8, 0), rnd.uniform(16, 24)])
    vec = [rnd.uniform(-18, 18), rnd.uniform(-18, 18)]
    return {
        "cell": ("cell", cell),
        "cell+robot_time": ("cell", dict(cell, robot_time=[1.7e9 + rnd.random() for _ in rob])),
        "tick": ("tick", dict(t=1234, end=False, cells=tick_cells, respawns=[[5, *vec]])),
        "move": ("move", dict(t=1234, id=42, pos=vec)),
        "pose": ("pose", dict(t=1234, id=42, pos=vec, life=2)),
        "respawn": ("respawn", dict(t=1235, id=42, pos=vec)),
        "ready": ("ready", dict(t=1235, id=42)),
        "join_request": ("join_request", dict(want=None, pid=4242, host="vm-1")),
        "join_reply": ("join_reply", dict(ok=True, error="", id=42, pos=vec, t=0, m=m, cell_size=size,
                                          config=Config().to_dict(), pose_deadline=2.0, steps=300,
                                          clock="realtime", rate=10.0, expire=0.5, relay=True)),
        "collision": ("collision", dict(tick=1235, robot=42, obstacle=1, pos=vec)),
        "lost": ("lost", dict(tick=1235, robot=42, reason="deadline")),
        "joined": ("joined", dict(tick=1235, robot=81, pos=vec)),
    }


def load(path: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location("wire_baseline", path)
    if spec is None or spec.loader is None:
        raise SystemExit(f"cannot load {path}")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def time_one(mod: ModuleType, kind: str, fields: dict, number: int, repeat: int) -> tuple[float, float, int]:
    """(encode µs, decode µs, bytes), each the best of `repeat` runs of `number` calls."""
    encode, decode = mod.encode, mod.decode
    data = encode(kind, seq=987654, time=1.7e9 + 0.125, **fields)
    decode(kind, data)  # warm, and proves the sample valid
    enc = min(timeit.repeat(lambda: encode(kind, seq=987654, time=1.7e9 + 0.125, **fields),
                            number=number, repeat=repeat))
    dec = min(timeit.repeat(lambda: decode(kind, data), number=number, repeat=repeat))
    return enc / number * 1e6, dec / number * 1e6, len(data)


def versions() -> str:
    out = [f"Python {platform.python_version()}"]
    try:
        import msgpack
        out.append("msgpack " + ".".join(map(str, msgpack.version)))
    except ImportError:
        pass
    try:
        import msgspec
        out.append(f"msgspec {msgspec.__version__}")
    except ImportError:
        pass
    return ", ".join(out)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--number", type=int, default=200, help="calls per timing (default 200; tick and "
                    "join_reply: a 20th)")
    ap.add_argument("--repeat", type=int, default=50, help="timings per figure, best kept (default 50)")
    ap.add_argument("--baseline", metavar="WIRE_PY", help="another wire module (a file) to time alongside")
    ap.add_argument("--only", nargs="*", help="sample names to time (default: all)")
    args = ap.parse_args(argv)
    base = load(args.baseline) if args.baseline else None
    print(f"# {versions()}; nproc {os.cpu_count()}; load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"# best of {args.repeat} x {args.number} calls; µs per message")
    if base is None:
        print("| message | bytes | encode µs | decode µs |")
        print("|---|---|---|---|")
    else:
        print("| message | bytes | encode µs, baseline | encode µs, current | encode ratio "
              "| decode µs, baseline | decode µs, current | decode ratio |")
        print("|---|---|---|---|---|---|---|---|")
    for name, (kind, fields) in samples().items():
        if args.only and name not in args.only:
            continue
        number = max(1, args.number // 20) if kind in ("tick", "join_reply") else args.number  # ~1 ms each
        if base is None:
            enc, dec, size = time_one(wire, kind, fields, number, args.repeat)
            print(f"| {name} | {size} | {enc:.2f} | {dec:.2f} |")
        else:
            benc, bdec, bsize = time_one(base, kind, fields, number, args.repeat)
            enc, dec, size = time_one(wire, kind, fields, number, args.repeat)
            same = "" if bsize == size else f" (baseline {bsize})"
            print(f"| {name} | {size}{same} | {benc:.2f} | {enc:.2f} | {enc / benc:.2f} "
                  f"| {bdec:.2f} | {dec:.2f} | {dec / bdec:.2f} |")


if __name__ == "__main__":
    main()

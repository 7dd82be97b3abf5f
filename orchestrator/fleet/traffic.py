"""The same-traffic barrier: the bare barrier plus the fleet's neighbour traffic, no controller.

The coordinator plays the world (`CellTicks`): for tick t it puts one message per occupied
cell under `swarm/<run>/barrier/cell/<cx>/<cy>`, with the fields and sizes of the world's
`cell` state (the ids and flat positions of the robots and obstacles in it), then the tick,
which lists the occupied cells as the world's tick does (`[cx, cy, robot ids, obstacle
ids]`, ascending). The scene is the fleet's tick-0 scene for the same seed
(orchestrator.fleet.layout), so the cells and their occupancy are the fleet's at its start.

An echo (`traffic_echo`) plays a robot without a controller: it subscribes to the 3x3 block
of cells around its own cell (`foresight.wire.cells_around`) before it declares its token, so
every cell state it needs is routed to it (docs/protocol.md, section 8). It knows what to
expect without any timing: the tick names the occupied cells, and the cell states of tick t
were put before tick t by the same session through the same router, so they are there when
the tick is. It answers once it holds this tick's state of every occupied cell of its
block, with a pose-sized message that also says how many messages it took in for that tick
(`d`), whether it had to wait for a cell after the tick (`late`: never, if the ordering
holds; it then re-checks with a short backoff, as the agent does) and its process CPU time
so far (`cpu`, Zenoh's threads included).

Cell states reach an echo as they reach an agent: `handoff="ring"` (the default, the agent's
way) keeps them in one Zenoh ring channel per cell, drained when the tick wakes the loop;
`handoff="inbox"` hands each one to the loop's inbox on the Zenoh thread (without waking it).
No numpy anywhere here: msgpack, math and the bus.
"""

from __future__ import annotations

import asyncio
import math
import time
from typing import Any

import msgpack

from foresight.bus import Bus, Inbox
from foresight.bus.config import BusConfig
from foresight.wire import cells_around

__all__ = ["HANDOFFS", "CellTicks", "cell_key", "cells_of", "traffic_echo"]

HANDOFFS = ("ring", "inbox")
_POLL = (0.0005, 0.008)  # first and longest re-check interval while a cell state is late


def cell_key(run: str, cell: tuple[int, int]) -> str:
    """A barrier cell's key, swarm/<run>/barrier/cell/<cx>/<cy> (not the protocol's)."""
    return f"swarm/{run}/barrier/cell/{int(cell[0])}/{int(cell[1])}"


def cells_of(layout: dict[str, Any]) -> list[tuple[int, int, list[int], list[float], list[int], list[float]]]:
    """The occupied cells of a layout, ascending (cx, cy): (cx, cy, robot ids, robot_xy,
    obstacle ids, obstacle_xy), grouped as the world's `publish_cells` (world/session.py) groups them."""
    size = layout["cell_size"]
    by_cell: dict[tuple[int, int], tuple[list[Any], list[Any], list[Any], list[Any]]] = {}
    for part, ids, xys in (("robots", 0, 1), ("obstacles", 2, 3)):
        for i, (x, y) in enumerate(layout[part]):
            c = by_cell.setdefault((math.floor(x / size), math.floor(y / size)), ([], [], [], []))
            c[ids].append(i)
            c[xys].extend((x, y))
    return [(cx, cy, *v) for (cx, cy), v in sorted(by_cell.items())]


class CellTicks:
    """The coordinator's side: `put(t)` sends tick t's cell states, then the tick."""

    def __init__(self, bus: Bus, run: str, tick_key: str, layout: dict[str, Any]) -> None:
        self.bus, self.tick_key, self.seq = bus, tick_key, 0
        self.cells = [(cell_key(run, (cx, cy)), cx, cy, rob, rxy, obs, oxy)
                      for cx, cy, rob, rxy, obs, oxy in cells_of(layout)]
        self.listing = [[cx, cy, rob, obs] for _, cx, cy, rob, _, obs, _ in self.cells]

    def put(self, t: int, end: bool = False) -> None:
        """Tick t: every occupied cell's state, then the tick (end=True: only the tick, ending it)."""
        pack, put = msgpack.packb, self.bus.put
        if not end:
            for key, cx, cy, rob, rxy, obs, oxy in self.cells:
                self.seq += 1
                put(key, pack({"v": 2, "seq": self.seq, "time": time.time(), "t": t, "cx": cx, "cy": cy,
                               "robots": rob, "robot_xy": rxy, "obstacles": obs, "obstacle_xy": oxy}))
        self.seq += 1
        put(self.tick_key, pack({"v": 2, "seq": self.seq, "time": time.time(), "t": t, "end": end,
                                 "cells": [] if end else self.listing, "respawns": []}))


async def traffic_echo(config: BusConfig, keys: dict[str, str], run: str, rid: int, layout: dict[str, Any],
                       handoff: str = "ring", tick_timeout: float = 30.0) -> int:
    """Echo `rid` of the same-traffic barrier, until the end tick (returns 0)."""
    if handoff not in HANDOFFS:
        raise ValueError(f"handoff must be one of {HANDOFFS}, got {handoff!r}")
    loop = asyncio.get_running_loop()
    x, y = layout["robots"][rid]
    size = layout["cell_size"]
    block = cells_around((math.floor(x / size), math.floor(y / size)))
    tick_key, unpack = keys["tick"], msgpack.unpackb
    got: dict[int, set[tuple[int, int]]] = {}  # tick -> cells whose state for it came in
    deliveries = 0  # messages taken in since the last answer (ticks and cell states)

    def take(payload: bytes) -> None:
        nonlocal deliveries
        deliveries += 1
        m = unpack(payload)
        s = got.get(m["t"])
        if s is None:
            s = got[m["t"]] = set()
        s.add((m["cx"], m["cy"]))

    async with Bus(config) as bus:
        inbox = Inbox()
        bus.subscribe(tick_key, inbox)
        rings = []
        for c in block:  # declared before the token: the coordinator starts once it sees it
            if handoff == "ring":
                rings.append(bus.ring(cell_key(run, c)))
            else:
                bus.subscribe(cell_key(run, c), inbox, urgent=False)
        bus.declare_token(f"{keys['alive']}/{rid}")
        key, pos, seq = f"{keys['echo']}/{rid}", [x, y], 0
        while True:
            tick = None
            for s in await inbox.next_batch(None):
                if s.key == tick_key:
                    deliveries += 1
                    m = unpack(s.payload)
                    if tick is None or m["t"] > tick["t"] or m["end"]:
                        tick = m
                else:
                    take(s.payload)
            if tick is None:
                continue
            if tick["end"]:
                return 0
            t = tick["t"]
            occupied = {(c[0], c[1]) for c in tick["cells"]}
            need = [c for c in block if c in occupied]
            for r in rings:
                for s in r.drain():
                    take(s.payload)
            have = got.setdefault(t, set())
            missing = sum(c not in have for c in need)
            late = int(missing > 0)
            deadline, step = loop.time() + tick_timeout, _POLL[0]
            while missing and loop.time() < deadline:  # only if a cell state was lost or delayed
                if rings:
                    await inbox.wait(min(deadline, loop.time() + step))
                    step = min(2 * step, _POLL[1])
                    for r in rings:
                        for s in r.drain():
                            take(s.payload)
                else:
                    await inbox.wait(deadline, want=missing)
                for s in inbox.drain():  # cell states (inbox hand-off); no newer tick can come before our answer
                    if s.key != tick_key:
                        take(s.payload)
                missing = sum(c not in have for c in need)
            for old in [k for k in got if k <= t]:
                del got[old]
            seq += 1
            bus.put(key, msgpack.packb({"v": 1, "seq": seq, "time": time.time(), "t": t, "id": rid, "pos": pos,
                                        "d": deliveries, "late": late, "missing": missing,
                                        "cpu": time.process_time()}))
            deliveries = 0

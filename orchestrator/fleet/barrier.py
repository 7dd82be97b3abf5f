"""A lockstep tick barrier: the floor a lockstep fleet is measured against, in two kinds.

**Bare** (no `--layout`): `python -m orchestrator.fleet.barrier echo --run R --connect EP --id K` holds a
liveliness token and answers every tick with a pose-sized msgpack message, nothing else (no
neighbour traffic, no numpy, no controller).

**Same traffic** (`--layout FILE`, written by the `layout` role from the fleet's seed): the
coordinator also puts, before every tick, one cell-state-sized message per occupied cell of
the fleet's tick-0 scene under `swarm/<run>/barrier/cell/<cx>/<cy>`, and each echo sits at its
robot's position, reads the 3x3 block of cells around it and answers once it holds this
tick's state of every occupied cell there (orchestrator/fleet/traffic.py): the fleet's messages and
wake-ups per tick, without its controller or its protocol checks.

`python -m orchestrator.fleet.barrier coordinator --run R --connect EP -n N --ticks T [--layout FILE]`:
waits for N echo tokens, then publishes tick t and waits for all N echoes before tick t + 1.
Prints one JSON line {"running": N} once every echo is there, then one with the result:
startup seconds (start -> every token seen and the first tick fully answered), ticks per
second, tick latency p50 / p99 (first put of the tick -> last echo), deliveries per echo per
tick (as the echoes count them), CPU per echo per tick (process time, Zenoh's threads
included, between the first and the last measured tick), and the ticks at which some echo
had to wait for a cell state after the tick (`late_ticks`, 0 when the ordering of
docs/protocol.md section 8 holds).

`python -m orchestrator.fleet.barrier layout -n N -m M --seed S [--cell-size C] --out FILE`: the layout.

Both kinds use foresight.bus exactly as the world and the agents do (same session settings, same
callback -> loop hand-off, cell states in ring channels as the agent keeps them), so the
ratio fleet / barrier measures our protocol and our per-tick work, not the transport.
"""

from __future__ import annotations

import argparse
import asyncio
import io
import json
import os
import sys
import time
from typing import Any

import msgpack

from foresight.bus import Bus, Inbox
from foresight.bus.config import add_bus_args, bus_config_from_args
from foresight.bus.proc import die_with_parent, exit_now, install_stop_signals
from foresight.core.stats import pct_ms

from .traffic import HANDOFFS, CellTicks, traffic_echo

__all__ = ["main"]


def _keys(run: str) -> dict[str, str]:
    root = f"swarm/{run}/barrier"
    return {"tick": f"{root}/tick", "echo": f"{root}/echo", "echo_sub": f"{root}/echo/*",
            "alive": f"{root}/alive", "alive_sub": f"{root}/alive/*"}


async def echo(args: argparse.Namespace) -> int:
    """The bare echo: hold a token, answer every tick with a pose-sized message until the end."""
    k = _keys(args.run)
    async with Bus(bus_config_from_args(args)) as bus:
        inbox = Inbox()
        bus.subscribe(k["tick"], inbox)
        bus.declare_token(f"{k['alive']}/{args.id}")
        key = f"{k['echo']}/{args.id}"
        seq = 0
        pos = [0.5 + args.id, -0.25]
        while True:
            batch = await inbox.next_batch(None)
            for s in batch:
                t, end = msgpack.unpackb(s.payload)
                if end:
                    return 0
                seq += 1
                bus.put(key, msgpack.packb({"v": 1, "seq": seq, "time": time.time(), "t": t,
                                            "id": args.id, "pos": pos, "d": 1, "cpu": time.process_time()}))


class _BareTicks:
    def __init__(self, bus: Bus, tick_key: str) -> None:
        self.bus, self.tick_key = bus, tick_key

    def put(self, t: int, end: bool = False) -> None:
        self.bus.put(self.tick_key, msgpack.packb([t, end]))


def _load_layout(path: str | None, need: int) -> dict[str, Any] | None:
    """The layout file (orchestrator.fleet.layout), with at least `need` robots; None without a path."""
    if path is None:
        return None
    with open(path) as f:
        layout = json.load(f)
    if len(layout["robots"]) < need:
        raise ValueError(f"the layout {path} places {len(layout['robots'])} robots, {need} needed")
    return layout


def _write_layout(args: argparse.Namespace) -> int:
    from foresight.core.params import Config

    from .layout import fleet_layout

    cfg = Config().replace(run__robots=args.n, obstacles__count=args.m, run__seed=args.seed)
    text = json.dumps(fleet_layout(cfg, args.cell_size))
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")
    else:
        print(text)
    return 0


async def coordinator(args: argparse.Namespace, layout: dict[str, Any] | None) -> int:
    """Wait for n echoes, run warmup + ticks ticks, print the result as one JSON line; 1
    (and an error line) if echoes do not come in time."""
    k = _keys(args.run)
    loop = asyncio.get_running_loop()
    t_start = time.monotonic()
    n = args.n
    async with Bus(bus_config_from_args(args)) as bus:
        inbox = Inbox()
        alive: set[str] = set()
        bus.watch_liveliness(k["alive_sub"], inbox)
        bus.subscribe(k["echo_sub"], inbox, urgent=False)  # wake once all N are in
        deadline = loop.time() + args.startup_timeout
        while len(alive) < n:
            batch = await inbox.next_batch(deadline, want=n - len(alive))
            if not batch and loop.time() >= deadline:
                print(json.dumps({"error": f"only {len(alive)} of {n} echoes after {args.startup_timeout} s"}))
                return 1
            for s in batch:
                if s.kind != "put" or "/alive/" not in s.key:
                    alive.discard(s.key)
                else:
                    alive.add(s.key)
        print(json.dumps({"running": n, "startup_seconds": round(time.monotonic() - t_start, 3)}), flush=True)
        ticks: _BareTicks | CellTicks = _BareTicks(bus, k["tick"])
        if layout is not None:
            ticks = CellTicks(bus, args.run, k["tick"], layout)
        lat: list[float] = []
        deliveries = late_ticks = missing = 0
        cpu: dict[int, list[float]] = {}  # echo id -> its CPU time at the first and the last measured tick
        t_first = t_start  # set when tick 0 is fully answered
        t_run = time.monotonic()
        for t in range(args.warmup + args.ticks):
            if t == args.warmup:
                t_run = time.monotonic()
            got = took = late = 0
            t0 = time.perf_counter()
            ticks.put(t)
            deadline = loop.time() + args.tick_timeout
            while got < n:
                batch = await inbox.next_batch(deadline, want=n - got)
                if not batch and loop.time() >= deadline:
                    print(json.dumps({"error": f"tick {t}: {got} of {n} echoes within {args.tick_timeout} s"}))
                    return 1
                for s in batch:
                    if "/echo/" in s.key and (m := msgpack.unpackb(s.payload))["t"] == t:
                        got += 1
                        took += m.get("d", 1)
                        late += m.get("late", 0)
                        missing += m.get("missing", 0)
                        if t >= args.warmup and "cpu" in m:
                            cpu.setdefault(m["id"], [m["cpu"], m["cpu"]])[1] = m["cpu"]
            if t == 0:
                t_first = time.monotonic()
            if t >= args.warmup:
                lat.append(time.perf_counter() - t0)
                deliveries += took
            late_ticks += late > 0
        run_seconds = time.monotonic() - t_run
        ticks.put(args.warmup + args.ticks, end=True)
    print(json.dumps({
        "robots": n, "ticks": args.ticks, "startup_seconds": round(t_first - t_start, 3),
        "ticks_per_second": round(args.ticks / run_seconds, 2),
        "tick_p50_ms": pct_ms(lat, 0.5),  # floor(0.5 n) is n // 2: the median it always reported
        "tick_p99_ms": pct_ms(lat, 0.99),
        "deliveries_per_agent_per_tick": round(deliveries / (n * args.ticks), 2),
        "traffic": "bare" if layout is None else "cells",
        "cells": len(ticks.cells) if isinstance(ticks, CellTicks) else 0,
        "late_ticks": late_ticks, "missing_cell_states": missing,
        "cpu_ms_per_echo_tick": (round(1e3 * sum(b - a for a, b in cpu.values()) / (len(cpu) * (args.ticks - 1)), 3)
                                 if cpu and args.ticks > 1 else None),
        "pid": os.getpid(),
    }), flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    """`python -m orchestrator.fleet.barrier echo|coordinator|layout ...`: its exit code
    (2: a bad layout file; 130: stopped)."""
    ap = argparse.ArgumentParser(prog="python -m orchestrator.fleet.barrier", description=__doc__.split("\n")[0])
    ap.add_argument("role", choices=["echo", "coordinator", "layout"])
    ap.add_argument("--run", default="barrier")
    ap.add_argument("--id", type=int, default=0)
    ap.add_argument("-n", type=int, default=1)
    ap.add_argument("--ticks", type=int, default=200)
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--startup-timeout", type=float, default=120.0)
    ap.add_argument("--tick-timeout", type=float, default=30.0)
    ap.add_argument("--layout", metavar="FILE.json",
                    help="same traffic: the fleet's tick-0 scene (the layout role writes it)")
    ap.add_argument("--handoff", choices=HANDOFFS, default="ring",
                    help="same traffic: cell states wait in ring channels (the agent's way) or go to the inbox")
    ap.add_argument("-m", type=int, default=3, help="layout: obstacles")
    ap.add_argument("--seed", type=int, default=0, help="layout: the fleet's seed")
    ap.add_argument("--cell-size", type=float, help="layout: default the world's (sensing range)")
    ap.add_argument("--out", help="layout: write it here (default: stdout)")
    add_bus_args(ap)
    args = ap.parse_args(argv)
    if args.role == "layout":
        return _write_layout(args)
    die_with_parent()
    try:
        layout = _load_layout(args.layout, args.n if args.role == "coordinator" else args.id + 1)
    except (OSError, ValueError, KeyError) as e:
        print(json.dumps({"error": f"bad layout: {e}"}), flush=True)
        return 2

    async def run() -> int:
        task = asyncio.current_task()
        assert task is not None  # asyncio.run runs us as a task
        install_stop_signals(asyncio.get_running_loop(), task)
        if args.role == "coordinator":
            return await coordinator(args, layout)
        if layout is None:
            return await echo(args)
        return await traffic_echo(bus_config_from_args(args), _keys(args.run), args.run, args.id, layout,
                                  args.handoff, args.tick_timeout)

    try:
        return asyncio.run(run())
    except (asyncio.CancelledError, KeyboardInterrupt):
        return 130


if __name__ == "__main__":
    if isinstance(sys.stdout, io.TextIOWrapper):
        sys.stdout.reconfigure(line_buffering=True)
    exit_now(main())

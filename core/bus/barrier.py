"""A bare lockstep tick barrier: the floor a lockstep fleet is measured against.

`python -m core.bus.barrier echo --run R --connect EP --id K`: holds a liveliness token,
answers every tick with a pose-sized msgpack message, nothing else (no neighbour traffic,
no numpy, no controller).

`python -m core.bus.barrier coordinator --run R --connect EP -n N --ticks T`: waits for N
echo tokens, then publishes tick t and waits for all N echoes before tick t + 1. Prints one
JSON line {"running": N} once every echo is there, then one with the result: startup
seconds (start -> every token seen and the first tick fully answered), ticks per second,
tick latency p50 / p99 (put of the tick -> last echo), deliveries.

Both use core.bus exactly as the world and the agents do (same session settings, same
callback -> loop hand-off), so the ratio fleet / barrier measures our protocol and our
per-tick work, not the transport.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import sys
import time

import msgpack

from .bus import Bus, Inbox
from .config import add_bus_args, bus_config_from_args
from .proc import die_with_parent, exit_now, install_stop_signals

__all__ = ["main"]


def _keys(run: str) -> dict[str, str]:
    root = f"swarm/{run}/barrier"
    return {"tick": f"{root}/tick", "echo": f"{root}/echo", "echo_sub": f"{root}/echo/*",
            "alive": f"{root}/alive", "alive_sub": f"{root}/alive/*"}


async def echo(args: argparse.Namespace) -> int:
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
                                            "id": args.id, "pos": pos}))


async def coordinator(args: argparse.Namespace) -> int:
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
        lat: list[float] = []
        deliveries = 0
        t_first = None
        t_run = time.monotonic()
        for t in range(args.warmup + args.ticks):
            if t == args.warmup:
                t_run = time.monotonic()
            got = 0
            t0 = time.perf_counter()
            bus.put(k["tick"], msgpack.packb([t, False]))
            deadline = loop.time() + args.tick_timeout
            while got < n:
                batch = await inbox.next_batch(deadline, want=n - got)
                if not batch and loop.time() >= deadline:
                    print(json.dumps({"error": f"tick {t}: {got} of {n} echoes within {args.tick_timeout} s"}))
                    return 1
                for s in batch:
                    if "/echo/" in s.key and msgpack.unpackb(s.payload)["t"] == t:
                        got += 1
            if t_first is None:
                t_first = time.monotonic()
            if t >= args.warmup:
                lat.append(time.perf_counter() - t0)
                deliveries += n
        run_seconds = time.monotonic() - t_run
        bus.put(k["tick"], msgpack.packb([args.warmup + args.ticks, True]))
    lat.sort()
    print(json.dumps({
        "robots": n, "ticks": args.ticks, "startup_seconds": round(t_first - t_start, 3),
        "ticks_per_second": round(args.ticks / run_seconds, 2),
        "tick_p50_ms": round(1e3 * lat[len(lat) // 2], 3),
        "tick_p99_ms": round(1e3 * lat[min(len(lat) - 1, int(0.99 * len(lat)))], 3),
        "deliveries_per_agent_per_tick": 1.0, "pid": os.getpid(),
    }), flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m core.bus.barrier", description=__doc__.split("\n")[0])
    ap.add_argument("role", choices=["echo", "coordinator"])
    ap.add_argument("--run", required=True)
    ap.add_argument("--id", type=int, default=0)
    ap.add_argument("-n", type=int, default=1)
    ap.add_argument("--ticks", type=int, default=200)
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--startup-timeout", type=float, default=120.0)
    ap.add_argument("--tick-timeout", type=float, default=30.0)
    add_bus_args(ap)
    args = ap.parse_args(argv)
    die_with_parent()

    async def run() -> int:
        install_stop_signals(asyncio.get_running_loop(), asyncio.current_task())
        return await (echo(args) if args.role == "echo" else coordinator(args))

    try:
        return asyncio.run(run())
    except (asyncio.CancelledError, KeyboardInterrupt):
        return 130


if __name__ == "__main__":
    sys.stdout.reconfigure(line_buffering=True)
    exit_now(main())

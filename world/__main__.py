"""`python -m world --run RUN --connect tcp/127.0.0.1:PORT [--config-json cfg.json] [--out DIR]`."""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
from pathlib import Path

from core.bus import (
    Bus,
    BusError,
    add_bus_args,
    bus_config_from_args,
    exit_now,
    install_stop_signals,
)
from core.bus.proc import run_node
from core.params import Config, ConfigError, config_from_mapping

from .node import WorldNode, WorldOptions
from .realtime import RealtimeOptions, RealtimeWorld


def parse(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python -m world", description="The world of a Foresight run.")
    ap.add_argument("--run", required=True, help="run id: scopes every key")
    ap.add_argument("--config-json", type=Path, help="resolved config (Config.to_dict() as JSON)")
    ap.add_argument("--out", type=Path, help="write events.jsonl, world.json, trajectory.npz here")
    ap.add_argument("--move-deadline", type=float, default=5.0)
    ap.add_argument("--pose-deadline", type=float, default=2.0)
    ap.add_argument("--ready-deadline", type=float, default=5.0)
    ap.add_argument("--startup-timeout", type=float, default=120.0)
    ap.add_argument("--max-missed", type=int, default=2)
    ap.add_argument("--clock", choices=["lockstep", "realtime"], default="lockstep")
    ap.add_argument("--rate", type=float, default=10.0, help="realtime: periods per second (the robots' too)")
    ap.add_argument("--expire", type=float, default=0.5,
                    help="realtime: robots forget a neighbour not heard from for this long (s)")
    ap.add_argument("--silent-timeout", type=float, default=2.0,
                    help="realtime: the world drops a robot not heard from for this long (s)")
    ap.add_argument("--poses", choices=["relay", "direct"], default="relay",
                    help="realtime: robots read each other from the world's cell states (relay) "
                         "or from each other's pose messages (direct)")
    ap.add_argument("--cell-size", type=float, default=None,
                    help="side of the spatial cells (default: the sensing range, plus a hair)")
    ap.add_argument("--refill-timeout", type=float, default=0.0,
                    help="after a loss, wait up to this long at the next tick for a replacement to join")
    add_bus_args(ap)
    return ap.parse_args(argv)


async def amain(args: argparse.Namespace) -> int:
    cfg = Config()
    if args.config_json:
        cfg = config_from_mapping(json.loads(args.config_json.read_text()), str(args.config_json))
    opts = WorldOptions(run=args.run, bus=bus_config_from_args(args), cfg=cfg, out=args.out,
                        move_deadline=args.move_deadline, pose_deadline=args.pose_deadline,
                        ready_deadline=args.ready_deadline, startup_timeout=args.startup_timeout,
                        max_missed=args.max_missed, refill_timeout=args.refill_timeout,
                        cell_size=args.cell_size)
    install_stop_signals(asyncio.get_running_loop(), asyncio.current_task())
    async with Bus(opts.bus) as bus:
        if args.clock == "realtime":
            rt = RealtimeOptions(rate=args.rate, expire=args.expire, silent_timeout=args.silent_timeout,
                                 relay=args.poses == "relay")
            summary = await RealtimeWorld(opts, rt, bus).run()
        else:
            summary = await WorldNode(opts, bus).run()
    logging.getLogger("world").info("done: %d ticks, %d collisions, %.1f ticks/s", summary["ticks"],
                                    summary["collisions"], summary["ticks_per_second"] or 0.0)
    return 0


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    return run_node("world", lambda: amain(args), (ConfigError, ValueError, BusError, OSError))


if __name__ == "__main__":
    exit_now(main())

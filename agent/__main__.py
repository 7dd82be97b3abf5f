"""`python -m agent --run RUN --connect tcp/127.0.0.1:PORT [--id K] [--stats-dir DIR]`.

Exit codes: 0 the run ended, 2 could not join or connect, 3 the world went away,
4 the world dropped this robot, 5 idle timeout, 130 stopped by a signal.
"""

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
from core.bus.faults import FaultyBus, windows_from_json
from core.bus.proc import run_node

from .node import AgentNode, AgentOptions, JoinError, WorldGone

_CODES = {"end": 0, "removed": 4, "idle timeout": 5}


def _faults(text: str):
    try:
        return windows_from_json(json.loads(text))
    except (ValueError, TypeError) as e:
        raise argparse.ArgumentTypeError(f"bad fault spec: {e}") from None


def parse(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python -m agent", description="One Foresight robot.")
    ap.add_argument("--run", required=True, help="run id: scopes every key")
    ap.add_argument("--id", type=int, default=None, help="ask for this robot id (default: the world picks)")
    ap.add_argument("--stats-dir", type=Path, help="write agent-<id>.json with counters on exit")
    ap.add_argument("--join-timeout", type=float, default=60.0)
    ap.add_argument("--idle-timeout", type=float, default=120.0)
    ap.add_argument("--faults-json", metavar="JSON", type=_faults,
                    help='message faults to inject into our own bus: {"seed": S, "windows": [{"from": tick, '
                         '"until": tick, "drop_out": p, "drop_in": p, "delay_out": s, "delay_in": s}]}')
    add_bus_args(ap)
    return ap.parse_args(argv)


async def amain(args: argparse.Namespace) -> int:
    opts = AgentOptions(run=args.run, want_id=args.id, join_timeout=args.join_timeout,
                        idle_timeout=args.idle_timeout, stats_dir=args.stats_dir)
    install_stop_signals(asyncio.get_running_loop(), asyncio.current_task())
    windows, seed = args.faults_json or ([], 0)
    async with Bus(bus_config_from_args(args)) as bus:
        node = AgentNode(opts, bus)
        if windows:
            node.bus = FaultyBus(bus, windows, seed, lambda: node.floor_t)
            node.faults = node.bus.counters
        reason = "stopped"
        try:
            reason = await node.run()
        except JoinError as e:
            reason = f"join failed: {e}"
            logging.getLogger("agent").error("%s", e)
            return 2
        except WorldGone as e:
            reason = "world gone"
            logging.getLogger("agent").error("%s", e)
            return 3
        finally:
            node.write_stats(reason)
    return _CODES.get(reason, 1)


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    return run_node("agent", lambda: amain(args), (BusError,))


if __name__ == "__main__":
    exit_now(main())

"""`python -m world --run RUN --connect tcp/127.0.0.1:PORT [--config-json cfg.json] [--out DIR] [--options-json FILE]`.

The options are core.nodeopts.WorldOptions (`--help` lists them with their defaults). A bad
option or an unreadable config is one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import asyncio

from core.bus import (
    Bus,
    add_bus_args,
    bus_config_from_args,
    exit_now,
    install_stop_signals,
)
from core.bus.proc import run_node
from core.errors import ForesightError
from core.nodeopts import WorldOptions, node_parser, options_from_args

from .node import load_config, run_world


def parser() -> argparse.ArgumentParser:
    ap = node_parser(WorldOptions, "python -m world", "The world of a Foresight run.")
    add_bus_args(ap)
    return ap


def parse(argv: list[str] | None):
    """(WorldOptions, BusConfig) of a command line; NodeOptionsError / BusConfigError if bad."""
    ns = parser().parse_args(argv)
    return options_from_args(WorldOptions, ns), bus_config_from_args(ns)


async def amain(argv: list[str] | None) -> int:
    opts, bus_config = parse(argv)
    cfg = load_config(opts)  # before connecting: a bad file is the operator's mistake, said at once
    install_stop_signals(asyncio.get_running_loop(), asyncio.current_task())
    async with Bus(bus_config) as bus:
        await run_world(opts, bus, cfg)
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_node("world", lambda: amain(argv), (ForesightError, OSError))


if __name__ == "__main__":
    exit_now(main())

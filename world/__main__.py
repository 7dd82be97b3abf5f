"""`python -m world --run RUN --connect tcp/127.0.0.1:PORT [--config-json cfg.json] [--out DIR] [--options-json FILE]`.

The options are foresight.core.nodeopts.WorldOptions (`--help` lists them with their defaults). A bad
option or an unreadable config is one line on stderr and exit code 2.
"""

from __future__ import annotations

import asyncio

from foresight.bus import Bus, exit_now, install_stop_signals
from foresight.bus.config import parse_node_command
from foresight.bus.proc import run_node
from foresight.core.errors import ForesightError
from foresight.core.nodeopts import WorldOptions

from .node import load_config, run_world


def parse(argv: list[str] | None):
    """(WorldOptions, BusConfig) of a command line; NodeOptionsError / BusConfigError if bad."""
    return parse_node_command(WorldOptions, "python -m world", "The world of a Foresight run.", argv)


async def amain(argv: list[str] | None) -> int:
    """Load the config (before connecting), open the bus and run the world; 0 once it ends."""
    opts, bus_config = parse(argv)
    cfg = load_config(opts)  # before connecting: a bad file is the operator's mistake, said at once
    install_stop_signals(asyncio.get_running_loop(), asyncio.current_task())
    async with Bus(bus_config) as bus:
        await run_world(opts, bus, cfg)
    return 0


def main(argv: list[str] | None = None) -> int:
    """The world process: `amain` under `run_node` (a ForesightError or OSError is one line, exit 2)."""
    return run_node("world", lambda: amain(argv), (ForesightError, OSError))


if __name__ == "__main__":
    exit_now(main())

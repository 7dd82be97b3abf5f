"""`python -m agent --run RUN --connect tcp/127.0.0.1:PORT [--id K] [--stats-dir DIR] [--options-json FILE]`.

The options are foresight.core.nodeopts.AgentOptions (`--help` lists them with their defaults).
Exit codes: 0 the run ended, 2 could not join or connect (or a bad option), 3 the world went
away, 4 the world dropped this robot, 5 idle timeout, 130 stopped by a signal.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging

from foresight.bus import Bus, auth, exit_now, install_stop_signals
from foresight.bus.config import parse_node_command
from foresight.bus.proc import run_node
from foresight.core.errors import ForesightError
from foresight.core.nodeopts import AgentOptions

from .node import JoinError, WorldGone, ask_to_join, fault_windows, run_agent

_CODES = {"end": 0, "removed": 4, "idle timeout": 5}


def parse(argv: list[str] | None):
    """(AgentOptions, BusConfig) of a command line; NodeOptionsError / BusConfigError if bad."""
    opts, bus_config = parse_node_command(AgentOptions, "python -m agent", "One Foresight robot.", argv)
    fault_windows(opts)  # a bad fault spec is an operator's mistake too: say so before connecting
    return opts, bus_config


async def amain(argv: list[str] | None) -> int:
    """Join (as the joiner first when the credentials are a pool), run, and map the exit
    reason to the exit code of the module docstring."""
    opts, bus_config = parse(argv)
    install_stop_signals(asyncio.get_running_loop(), asyncio.current_task())
    log = logging.getLogger("agent")
    try:
        answer = None
        if bus_config.auth_file is not None and bus_config.auth_user is None:
            user = auth.login_user(bus_config.auth_file, opts.want_id)
            if user is None:  # a pool of robot credentials: the world names our id first
                async with Bus(dataclasses.replace(bus_config, auth_user=auth.JOINER)) as joiner:
                    answer = await ask_to_join(opts, joiner)
                user = auth.robot_user(answer.id)
            bus_config = dataclasses.replace(bus_config, auth_user=user)
        async with Bus(bus_config) as bus:
            return _CODES.get(await run_agent(opts, bus, answer=answer), 1)
    except JoinError as e:
        log.error("%s", e)
        return 2
    except WorldGone as e:
        log.error("%s", e)
        return 3


def main(argv: list[str] | None = None) -> int:
    """The agent process: `amain` under `run_node` (a ForesightError is one line, exit 2)."""
    return run_node("agent", lambda: amain(argv), (ForesightError,))


if __name__ == "__main__":
    exit_now(main())

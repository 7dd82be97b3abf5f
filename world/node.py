"""The world process, wired up: the session that owns its wire traffic (world/session.py)
and the loop of the run's clock beside it (world/lockstep.py or world/realtime.py), as a
ROS 2 demo node wires a node. One run, either clock:

    declare -> wait for the robots (startup) -> the loop's ticks or periods -> the end tick -> world.json
"""

from __future__ import annotations

import json
import logging
from typing import Any

from foresight.bus import BusLike
from foresight.bus.clock import Clock
from foresight.core.nodeopts import NodeOptionsError, WorldOptions
from foresight.core.params import Config, ConfigError, config_from_mapping

from .lockstep import LockstepWorld
from .realtime import RealtimeWorld
from .session import WorldSession

__all__ = ["load_config", "run_world"]

log = logging.getLogger("world")


def load_config(opts: WorldOptions) -> Config:
    """The run's parameters: --config-json, or the calibrated defaults."""
    path = opts.config_json
    if path is None:
        return Config()
    try:
        return config_from_mapping(json.loads(path.read_text()), str(path))
    except (OSError, ValueError) as e:  # ConfigError is a ValueError
        what = e if isinstance(e, ConfigError) else f"cannot read it: {e}"
        raise NodeOptionsError(f"config_json (--config-json) {path}: {what}") from None


async def run_world(opts: WorldOptions, bus: BusLike, cfg: Config | None = None, clock: Clock | None = None) -> dict[str, Any]:
    """Run the world of one run on `bus`; returns its summary (also world.json in opts.out)."""
    session = WorldSession(opts, bus, load_config(opts) if cfg is None else cfg, clock)
    loop = RealtimeWorld(session) if opts.clock == "realtime" else LockstepWorld(session)
    with session.record:
        session.declare()
        startup = await session.wait_for_robots()
        t_run = session.clock.now()
        await loop.run()
        run_seconds = session.clock.now() - t_run
        session.send_tick(session.sim.t, [], [], end=True)
        summary = session.summary(startup, run_seconds, loop.summary_extra())
    log.info("done: %d ticks, %d collisions, %.1f ticks/s", summary["ticks"], summary["collisions"],
             summary["ticks_per_second"] or 0.0)
    return summary

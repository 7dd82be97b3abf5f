"""Where the same-traffic barrier's echoes sit: the fleet's own tick-0 scene.

`fleet_layout(cfg)` places echo i where the lockstep world places robot i at tick 0 and
the obstacles where the world starts them, from the same seed streams (`foresight.core.seeds`) and
the same draws as `world.sim.WorldSim` (which foresight.bus may not import; a test checks the
two agree). The result is plain JSON (floats round-trip exactly), written once by
whoever launches the barrier and read by the coordinator and every echo, so that neither
imports numpy (orchestrator.fleet.traffic groups it by cell).
"""

from __future__ import annotations

from typing import Any

from foresight.core.geometry import make_arena
from foresight.core.obstacles import init_obstacles
from foresight.core.params import Config
from foresight.core.seeds import run_rngs
from foresight.core.spawn import initial_robots

__all__ = ["default_cell_size", "fleet_layout"]


def default_cell_size(cfg: Config) -> float:
    """The world's default (world/session.py, docs/protocol.md section 3)."""
    return cfg.robot.sensing_range * (1.0 + 1e-6)


def fleet_layout(cfg: Config, cell_size: float | None = None) -> dict[str, Any]:
    """{"cell_size", "robots": [[x, y], ...] by id, "obstacles": [[x, y], ...]} at tick 0 of
    run 0 of `cfg.run.seed`, for `cfg.run.robots` robots and `cfg.obstacles.count` obstacles."""
    arena = make_arena(cfg.arena)
    rng = run_rngs(cfg.run.seed, 0, ("obstacles", "robots"))
    obstacles = init_obstacles(rng["obstacles"], cfg.obstacles.count, arena)
    robots = initial_robots(rng["robots"], cfg.run.robots, arena, obstacles.pos, cfg.spawn)
    return {"cell_size": float(cell_size or default_cell_size(cfg)), "seed": cfg.run.seed,
            "robots": robots.tolist(), "obstacles": obstacles.pos.tolist()}


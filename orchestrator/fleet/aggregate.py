"""A launched run's summary.json, from the world's and the agents' records and what the
launcher heard on the bus (orchestrator/fleet/launch.py)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from foresight.core.params import Config
from foresight.core.stats import pct_ms
from foresight.rundir import RunDir

__all__ = ["aggregate", "head"]


def head(run: str, run_dir: Path, cfg: Config, o: Any, status: str) -> dict[str, Any]:
    """The summary's first fields: run, status, method, sizes, seed, clock and run directory."""
    return {"run": run, "status": status, "method": cfg.run.method, "robots": cfg.run.robots,
            "obstacles": cfg.obstacles.count, "steps": cfg.run.steps, "seed": cfg.run.seed, "mode": o.mode,
            "run_dir": str(run_dir)}


def aggregate(run: str, run_dir: Path, cfg: Config, o: Any, endpoint: Any,
               codes: dict[str, int | None], monitor: Any, wall: float) -> dict[str, Any]:
    """Write summary.json from world.json, the agents' counters and what the monitor heard;
    status "failed" when every robot was lost. Returns the summary."""
    rd = RunDir(run_dir)
    world = rd.read_world()
    agents = rd.read_agents()
    # robots still in the run at the end: the n started and those that joined, less the lost
    alive = cfg.run.robots + len(world["joined"]) - len(world["lost"])
    summary = {
        **head(run, run_dir, cfg, o, "complete" if alive > 0 else "failed"),
        **({} if alive > 0 else {"reason": "every robot was lost", "last_tick": world["ticks"]}),
        "collisions": world["collisions"], "mean_potential": world["mean_potential"],
        # what the orchestrator heard on the bus: messages, and distinct (tick, robot)
        "collisions_heard": monitor.mon.collision_messages, "collisions_heard_distinct": len(monitor.mon.collisions),
        "agents_lost": len(world["lost"]), "agents_replaced": len(world["joined"]),
        "lost": world["lost"], "ticks_per_second": world["ticks_per_second"], "ticks": world["ticks"],
        "startup_seconds": world["startup_seconds"], "wall_seconds": round(wall, 2),
        "router": endpoint, "auth": o.secured, "tls": o.tls, "exit_codes": codes,
        "malformed": {"world": world["malformed"], "agents": sum(a["malformed"] for a in agents),
                      "orchestrator": monitor.mon.malformed},
        "move_misses": world["move_misses"], "invalid_moves": world.get("invalid_moves", 0),
        "invalid_moves_by_robot": world.get("invalid_moves_by_robot", {}), "pose_timeouts": sum(a["pose_timeouts"] for a in agents),
        "fleet_up_seconds": round(monitor.fleet_up, 3) if monitor.fleet_up is not None else None,
        "tick_p50_ms": world.get("tick_p50_ms"), "tick_p99_ms": world.get("tick_p99_ms"),
        "max_tick_gap_seconds": world.get("max_tick_gap_seconds"),
        "deliveries_per_agent_tick": (round(sum(a["deliveries"] for a in agents) / ticks, 2)
                                      if (ticks := sum(a["ticks"] for a in agents)) else None),
        "spawn": o.spawn,
        **(_realtime_figures(agents, world) if o.mode == "realtime" else {}),
        "faults": monitor.faults.record if monitor.faults is not None else [],
        **({"live": {"url": getattr(o.live, "url", None), **monitor.view.report()}}
           if monitor.view is not None else {}),
        "events": rd.EVENTS, "provenance": rd.PROVENANCE,
    }
    rd.write_json(rd.SUMMARY, summary)
    return summary


def _realtime_figures(agents: list[dict[str, Any]], world: dict[str, Any]) -> dict[str, Any]:
    """The realtime clock's report: achieved control rate, age of the sensed data."""
    rates = [a["control_rate_hz"] for a in agents if a.get("control_rate_hz")]
    ages = [x for a in agents for x in a.get("data_age_sample", [])]
    return {"control_rate_hz": {"mean": round(sum(rates) / len(rates), 3) if rates else None,
                                "min": min(rates) if rates else None},
            "data_age_ms": {"p50": pct_ms(ages, 0.5), "p99": pct_ms(ages, 0.99)},
            "neighbours_expired": sum(a.get("expired", 0) for a in agents),
            "world_lateness_ms_p99": world.get("world_lateness_ms_p99")}

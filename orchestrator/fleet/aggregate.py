"""A launched run's summary.json, from the world's and the agents' records and what the
launcher heard on the bus (orchestrator/fleet/launch.py); for the realtime clock also
whether the fleet kept its rate (`overload`, the rule of docs/protocol.md section 12)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from foresight.core.params import Config
from foresight.core.stats import pct_ms
from foresight.rundir import RunDir

__all__ = ["KEEP", "aggregate", "head", "overload"]

KEEP = 0.9  # a rate below this share of the one asked for was not kept (a period's jitter stays above)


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
        **(_realtime_figures(agents, world, o.world.rate, o.world.expire) if o.mode == "realtime" else {}),
        "faults": monitor.faults.record if monitor.faults is not None else [],
        **({"live": {"url": getattr(o.live, "url", None), **monitor.view.report()}}
           if monitor.view is not None else {}),
        "events": rd.EVENTS, "provenance": rd.PROVENANCE,
    }
    rd.write_json(rd.SUMMARY, summary)
    return summary


def _realtime_figures(agents: list[dict[str, Any]], world: dict[str, Any], rate: float,
                      expire: float) -> dict[str, Any]:
    """The realtime clock's report: the robots' achieved control rates (mean / p50 / min),
    the age of the data they decided on, the world's own rate and lateness, and whether the
    fleet was overloaded (`overload`), with the figures that say so."""
    rates = sorted(a["control_rate_hz"] for a in agents if a.get("control_rate_hz"))
    ages = [x for a in agents for x in a.get("data_age_sample", [])]
    lateness = world.get("world_lateness_ms") or {}
    rate_p50 = rates[len(rates) // 2] if rates else None  # pct_ms's rule
    age_p99 = pct_ms(ages, 0.99)
    figures: dict[str, Any] = {
        "control_rate_hz": {"mean": round(sum(rates) / len(rates), 3) if rates else None,
                            "p50": rate_p50, "min": rates[0] if rates else None},
        "data_age_ms": {"p50": pct_ms(ages, 0.5), "p99": age_p99},
        "neighbours_expired": sum(a.get("expired", 0) for a in agents),
        "periods_skipped": sum(a.get("skipped", 0) for a in agents),
        "world_rate_hz": world.get("ticks_per_second"), "world_lateness_ms": lateness,
        "world_lateness_ms_p99": world.get("world_lateness_ms_p99"),
        "world_stalled_seconds": world.get("world_stalled_seconds"),
        "tokens_returned": world.get("tokens_returned", 0), "tokens_again": world.get("tokens_again", 0),
        "poses_taken_hz": world.get("poses_taken_hz")}
    checks = overload(rate, expire, world_rate_hz=figures["world_rate_hz"],
                      world_lateness_ms_p99=figures["world_lateness_ms_p99"],
                      control_rate_hz_p50=rate_p50, data_age_ms_p99=age_p99)
    return {**figures, "overloaded": any(c["over"] for c in checks.values()), "overload": checks}


def overload(rate: float, expire: float, *, world_rate_hz: float | None, world_lateness_ms_p99: float | None,
             control_rate_hz_p50: float | None, data_age_ms_p99: float | None) -> dict[str, dict[str, Any]]:
    """The overload rule of a realtime run at `rate` Hz whose robots forget what is older
    than `expire` s (docs/protocol.md section 12): each figure with its limit and whether it
    is past it ("over"). The fleet was overloaded if any is: the world kept less than KEEP of
    its rate, or 1 % of its periods started a whole period late, or the median robot kept
    less than KEEP of its rate, or 1 % of the data robots decided on was older than
    `expire`. A figure nobody measured (None) is past nothing."""
    def low(v: float | None, limit: float) -> dict[str, Any]:
        return {"value": v, "min": round(limit, 3), "over": v is not None and v < limit}

    def high(v: float | None, limit: float) -> dict[str, Any]:
        return {"value": v, "max": round(limit, 3), "over": v is not None and v > limit}

    return {"world_rate_hz": low(world_rate_hz, KEEP * rate),
            "world_lateness_ms_p99": high(world_lateness_ms_p99, 1e3 / rate),
            "control_rate_hz_p50": low(control_rate_hz_p50, KEEP * rate),
            "data_age_ms_p99": high(data_age_ms_p99, 1e3 * expire)}

"""`foresight bench fleet`: the lockstep fleet's speed against two tick barriers, same N.

For each N (default 10, 40, 80; `--robots 10 40 80 160`):

1. the **bare barrier**: a router, a coordinator (orchestrator/fleet/barrier.py) and N echo processes
   that answer each tick with one pose-sized message, no neighbour traffic, no controller:
   the floor for a lockstep tick of N processes on this machine, measured now;
2. the **same-traffic barrier**: the same, plus the fleet's neighbour traffic
   (orchestrator/fleet/traffic.py): the coordinator puts one cell-state-sized message per occupied cell
   of the fleet's own tick-0 scene (same seed, arena, cell size) before each tick, and each
   echo, placed at its robot's starting position, answers once it holds the states of the
   occupied cells of the 3x3 block around it: the cost of the fleet's messages and wake-ups
   without its controller or its protocol work;
3. the **fleet**: `orchestrator.fleet.launch.launch` with the predictive controller, m = 3 (or
   `--method`), the same N: ticks per second, tick latency p50 / p99 (the world's tick
   durations), cell-state deliveries per agent per tick, memory per agent (PSS from
   psutil's memory_full_info, and RSS), time until the fleet is up (launch -> first tick).

For all three, CPU per agent (or echo) per tick: the process's CPU time (Zenoh's threads
included) over the measured ticks, from the echoes' reports and the agents' own counters.

All three run in the same invocation, one after the other per N (`--repeat K` alternates
them K times and reports the median of each), and the report gives the fleet's rate as a
percentage of each barrier's. The machine is shared: the load average is recorded with
every row. Every phase has a timeout; every process is ended by PID.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import psutil

from foresight.core.nodeopts import WorldOptions
from foresight.core.params import Config
from foresight.core.provenance import provenance
from foresight.rundir import RunDir
from orchestrator.fleet.layout import fleet_layout

from .launch import LaunchOptions, launch
from .supervise import Fleet, LaunchError, read_line

__all__ = ["KINDS", "bench_fleet", "fleet_config", "footer", "memory_kib", "percent_of", "run_barrier", "run_fleet", "table"]

# the three runs per N, in the order they run and are reported
KINDS = {"barrier": "bare barrier", "traffic": "same-traffic barrier", "fleet": "fleet"}


def memory_kib(pid: int) -> dict[str, int] | None:
    """{"pss": kiB, "rss": kiB} of a live process (PSS: its share of shared pages), or None."""
    try:
        m = psutil.Process(pid).memory_full_info()
    except (psutil.Error, AttributeError):  # gone, not ours, or no PSS on this platform
        return None
    return {"pss": m.pss // 1024, "rss": m.rss // 1024}


def _mean_mem(pids: list[int]) -> dict[str, float] | None:
    mems = [m for m in map(memory_kib, pids) if m is not None]
    if not mems:
        return None
    return {k: round(statistics.mean(m[k] for m in mems) / 1024, 1) for k in ("pss", "rss")}


def fleet_config(n: int, steps: int, method: str = "pred", obstacles: int = 3, seed: int = 0) -> Config:
    """The configuration the bench's fleet runs (and the same-traffic barrier's scene is taken from)."""
    return Config().replace(run__runs=1, run__robots=n, obstacles__count=obstacles, run__steps=steps,
                            run__method=method, run__seed=seed)


def run_barrier(n: int, ticks: int, work: Path, timeout: float = 300.0, layout: dict[str, Any] | None = None,
                handoff: str = "ring") -> dict[str, Any]:
    """Router + coordinator + n echo processes; the coordinator's result. With a `layout`
    (orchestrator.fleet.layout.fleet_layout), the same-traffic barrier; without, the bare one."""
    run = f"barrier{n}" if layout is None else f"traffic{n}"
    t0 = time.monotonic()
    with Fleet(work / run) as fleet:
        extra = []
        if layout is not None:
            path = fleet.rd.write_json("layout.json", layout, indent=None)
            extra = ["--layout", str(path), "--handoff", handoff]
        endpoint = fleet.start_router()
        coord = fleet.start("coordinator", "orchestrator.fleet.barrier",
                            ["coordinator", "--run", run, "--connect", endpoint, "-n", str(n), "--ticks", str(ticks),
                             "--startup-timeout", str(timeout), *extra], capture_stdout=True)
        echoes = [fleet.start(f"echo-{i}", "orchestrator.fleet.barrier",
                              ["echo", "--run", run, "--connect", endpoint, "--id", str(i), *extra])
                  for i in range(n)]
        first = read_line(coord.direct, timeout)
        if '"running"' not in first:
            raise LaunchError(f"barrier N={n}: the coordinator did not start ticking: {first!r}")
        up = time.monotonic() - t0
        mem = _mean_mem([e.pid for e in echoes])
        line = read_line(coord.direct, timeout)
    try:
        res = json.loads(line)
    except ValueError:
        raise LaunchError(f"barrier N={n}: no result from the coordinator (got {line!r})") from None
    if "error" in res:
        raise LaunchError(f"barrier N={n}: {res['error']}")
    return {"ticks_per_second": res["ticks_per_second"], "tick_p50_ms": res["tick_p50_ms"],
            "tick_p99_ms": res["tick_p99_ms"], "up_seconds": round(up, 2), "memory_mib": mem,
            "deliveries_per_agent_tick": res["deliveries_per_agent_per_tick"], "cells": res["cells"],
            "late_ticks": res["late_ticks"], "missing_cell_states": res["missing_cell_states"],
            "cpu_ms_per_agent_tick": res["cpu_ms_per_echo_tick"]}


def _agent_cpu(run_dir: Path) -> dict[str, float | None]:
    """Mean CPU ms per agent per tick, from the agents' own counters (agents/agent-<id>.json):
    the whole process (Zenoh's threads included) and, of the loop thread's, the controller call
    (`step`) and the rest of the tick before it (reading the tick and the cell states)."""
    agents = RunDir(run_dir).read_agents()
    ticks = sum(a["ticks"] for a in agents)

    def per_tick(key: str) -> float | None:
        return round(1e3 * sum(a["cpu"].get(key, 0.0) for a in agents) / ticks, 3) if ticks else None
    return {"cpu_ms_per_agent_tick": per_tick("process"), "controller_ms_per_agent_tick": per_tick("step"),
            "before_controller_ms_per_agent_tick": per_tick("tick_before_step")}


def run_fleet(n: int, steps: int, method: str, obstacles: int, work: Path, spawn: str = "fork",
              cell_size: float | None = None, timeout: float = 600.0, seed: int = 0) -> dict[str, Any]:
    """Launch one lockstep fleet of n robots for `steps` ticks and return its row: rate,
    latency, memory, deliveries and CPU per agent per tick. LaunchError if it falls short of
    `steps` ticks or loses a robot."""
    cfg = fleet_config(n, steps, method, obstacles, seed)
    state: dict[str, Any] = {"pids": [], "mem": None, "spawner": None}

    def progress(info: dict[str, Any]) -> None:
        if info["event"] == "started":
            state["pids"] = [pid for name, pid in info["pids"].items() if name.startswith("agent-")]
            state["spawner"] = info["pids"].get("spawner")
        elif state["mem"] is None and info["tick"] >= steps // 2:
            state["mem"] = _mean_mem(state["pids"])
            if state["spawner"]:
                state["spawner_mem"] = memory_kib(state["spawner"])

    opts = LaunchOptions(out_root=work, run_id=f"fleet-{method}-n{n}-{int(time.time())}", timeout=timeout,
                         spawn=spawn, world=WorldOptions(cell_size=cell_size))
    s = launch(cfg, opts, progress)
    if s["ticks"] != steps or s["agents_lost"]:
        raise LaunchError(f"fleet N={n}: {s['ticks']} of {steps} ticks, {s['agents_lost']} agents lost")
    sp = state.get("spawner_mem")
    return {"ticks_per_second": s["ticks_per_second"], "tick_p50_ms": s["tick_p50_ms"], "tick_p99_ms": s["tick_p99_ms"],
            "up_seconds": s["fleet_up_seconds"], "memory_mib": state["mem"],
            "spawner_pss_mib": round(sp["pss"] / 1024, 1) if sp else None,
            "deliveries_per_agent_tick": s["deliveries_per_agent_tick"], "move_misses": s["move_misses"],
            "pose_timeouts": s["pose_timeouts"], **_agent_cpu(Path(s["run_dir"]))}


def _median_row(runs: list[dict[str, Any]]) -> dict[str, Any]:
    out = dict(runs[0])
    for k, v in runs[0].items():
        if isinstance(v, int | float) and not isinstance(v, bool):
            out[k] = round(statistics.median(r[k] for r in runs), 2)
    return out


def _fmt(v: Any, spec: str = "") -> str:
    return "–" if v is None else format(v, spec)


def table(rows: list[dict[str, Any]]) -> str:
    """One line per N and run (bare barrier, same-traffic barrier, fleet); the fleet's rate
    as a share of each barrier's on that barrier's line."""
    head = ("| N | run | ticks/s | fleet / this | tick p50 / p99 ms | deliveries / agent / tick | "
            "CPU ms / agent / tick | PSS / RSS per process MiB | up s | load avg (1 min) |")
    lines = [head, "|" + "|".join("---" for _ in range(head.count("|") - 1)) + "|"]
    for r in rows:
        for kind, label in KINDS.items():
            x = r.get(kind)
            if x is None:
                continue
            mem = x["memory_mib"] or {}
            pct = r.get(f"percent_of_{kind}")
            lines.append(
                f"| {r['robots']} | {label} | {_fmt(x['ticks_per_second'], '.1f')} | "
                f"{'–' if pct is None else format(pct, '.0f') + ' %'} | "
                f"{_fmt(x['tick_p50_ms'], '.1f')} / {_fmt(x['tick_p99_ms'], '.1f')} | "
                f"{_fmt(x['deliveries_per_agent_tick'], '.1f')} | {_fmt(x.get('cpu_ms_per_agent_tick'), '.2f')} | "
                f"{_fmt(mem.get('pss'))} / {_fmt(mem.get('rss'))} | "
                f"{_fmt(x['up_seconds'], '.1f')} | {r['load_average'][0]:.1f} |")
    return "\n".join(lines)


def percent_of(fleet: dict[str, Any], ref: dict[str, Any]) -> float | None:
    """The fleet's tick rate as a percentage of a barrier's (a row's percent_of_barrier and
    percent_of_traffic), to 0.1; None if either rate is missing or the barrier's is 0."""
    f, b = fleet["ticks_per_second"], ref["ticks_per_second"]
    return round(100.0 * f / b, 1) if f is not None and b else None


def bench_fleet(*, sizes: list[int] | None = None, method: str = "pred", obstacles: int = 3,
                steps: int | None = None, barrier_ticks: int | None = None, repeat: int = 1,
                spawn: str = "fork", cell_size: float | None = None, timeout: float = 600.0,
                keep: Path | None = None, out: Path | None = None,
                say: Callable[[str], None] = lambda line: None) -> dict[str, Any]:
    """Alternate the bare barrier, the same-traffic barrier and the fleet `repeat` times per N;
    say(line) reports each N as it is done. Returns the results (also written as JSON to `out`); `table(result["rows"])`
    formats them."""
    prov = provenance()  # taken before the work: the code that ran
    sizes = sizes or [10, 40, 80]
    rows = []
    t_start = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="bench-fleet-") as tmp:
        work = Path(keep) if keep else Path(tmp)
        for n in sizes:
            n_steps = steps or (300 if n <= 40 else 200 if n <= 80 else 100)
            ticks = barrier_ticks or (600 if n <= 40 else 400 if n <= 80 else 200)
            load0 = os.getloadavg()
            layout = fleet_layout(fleet_config(n, n_steps, method, obstacles), cell_size)
            runs: dict[str, list[dict[str, Any]]] = {kind: [] for kind in KINDS}
            for _ in range(repeat):
                runs["barrier"].append(run_barrier(n, ticks, work, timeout))
                runs["traffic"].append(run_barrier(n, ticks, work, timeout, layout=layout))
                runs["fleet"].append(run_fleet(n, n_steps, method, obstacles, work, spawn, cell_size, timeout))
            med = {kind: _median_row(rs) for kind, rs in runs.items()}
            b, tr, f = med["barrier"], med["traffic"], med["fleet"]
            rows.append({"robots": n, "steps": n_steps, "barrier_ticks": ticks, **med,
                         "percent_of_barrier": percent_of(f, b), "percent_of_traffic": percent_of(f, tr),
                         "load_average": [round(x, 2) for x in os.getloadavg()], "load_average_before": load0,
                         "repeats": runs})
            say(f"N={n}: bare barrier {b['ticks_per_second']} ticks/s, same-traffic barrier {tr['ticks_per_second']} "
                f"ticks/s ({tr['deliveries_per_agent_tick']} deliveries/echo/tick), fleet {f['ticks_per_second']} "
                f"ticks/s ({_fmt(rows[-1]['percent_of_barrier'], '.0f')} % of bare, "
                f"{_fmt(rows[-1]['percent_of_traffic'], '.0f')} % of same-traffic), load {os.getloadavg()[0]:.1f}")
    result = {"method": method, "obstacles": obstacles, "spawn": spawn, "cell_size": cell_size,
              "rows": rows, "seconds": round(time.monotonic() - t_start, 1),
              "machine": {"cpus": os.cpu_count(), "cpu_model": _cpu_model(), "platform": platform.platform(),
                          "load_average_1_5_15": os.getloadavg()},
              "date": time.strftime("%Y-%m-%d %H:%M:%S %Z")}
    if out:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps({**result, **prov}, indent=2, default=str))
    return result


def _cpu_model() -> str | None:
    """The CPU's model name (Linux: /proc/cpuinfo), or None."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None


def footer(result: dict[str, Any]) -> str:
    """The line under the table: setting, machine, load, date, duration."""
    m = result["machine"]
    return (f"{result['method']}, m = {result['obstacles']}; machine: {m['cpus']} cpus ({m.get('cpu_model')}), load average "
            f"(1, 5, 15 min) {tuple(round(x, 2) for x in m['load_average_1_5_15'])}; "
            f"{result['date']}; {result['seconds']} s")

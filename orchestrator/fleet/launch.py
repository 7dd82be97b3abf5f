"""Launch a distributed run: a router, the world and N agents as OS processes; wait; aggregate.

The children are started and ended by `orchestrator.fleet.Fleet`: every exit path of
`launch` — normal end, exception, Ctrl-C, SIGTERM — ends every child by PID (SIGTERM, then
SIGKILL after a grace period), and each child dies with its parent (PR_SET_PDEATHSIG).

The run directory runs/<run-id>/ (its files: core/rundir.py) gets config.json and
provenance.json first, then the world's and the agents' files, and summary.json last.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import secrets
import socket
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from core import wire
from core.bus import Bus, BusConfig, Inbox
from core.bus.spawn import SpawnerClient
from core.params import Config
from core.provenance import provenance
from core.rundir import RunDir

from .monitor import RunMonitor
from .supervise import (
    INTERRUPTS,
    Child,
    Fleet,
    LaunchError,
    LaunchOptionError,
    wait_exited,
    watch_exit,
)

__all__ = ["LIVE_NEEDS_LOCKSTEP", "LaunchError", "LaunchOptionError", "LaunchOptions", "check_router", "launch"]

LIVE_NEEDS_LOCKSTEP = ("the live view needs --mode lockstep: realtime robots time their obstacle records "
                       "by their own sample times, which the launcher cannot see")
_WORLD_EXITED = object()



@dataclass(frozen=True, kw_only=True)
class LaunchOptions:
    """Deadlines in seconds (see docs/protocol.md). router: an existing router endpoint to
    use instead of starting one. timeout: wall-clock limit for the whole run (None: the
    world's own deadlines bound it)."""

    mode: str = "lockstep"
    router: str | None = None
    out_root: Path = Path("runs")
    run_id: str | None = None
    move_deadline: float = 5.0
    pose_deadline: float = 2.0
    ready_deadline: float = 5.0
    startup_timeout: float = 120.0
    max_missed: int = 2
    lease_ms: int = 3000
    replace_lost: bool = False  # start a new agent (a new id) for every lost one
    refill_timeout: float = 60.0  # with replace_lost: how long the world waits for it to join
    agent_grace: float = 30.0  # after the world ends, agents get this long to exit
    timeout: float | None = None
    python: str = sys.executable
    # "fork": agents are forked from one warm zygote (python -m agent.spawner): start-up
    # and memory paid once. "exec": one `python -m agent` per robot (what compose runs).
    spawn: str = "fork"
    cell_size: float | None = None  # the world's cell size (None: its default, the sensing range)
    # the realtime clock (mode="realtime"): every node's period, and how long a robot's pose
    # stays valid for its neighbours / for the world
    rate: float = 10.0
    expire: float = 0.5
    silent_timeout: float = 2.0
    poses: str = "relay"  # realtime: "relay" (through the world's cell states) or "direct"
    faults: Any = None  # an orchestrator.fleet.faults.FaultPlan, or None
    # the live view (lockstep only): an observer(step, StepState), e.g. an
    # orchestrator.live.LiveServer, fed with every tick the launcher can show
    # (orchestrator/view/fleet_view.py); summary.json then reports its frames under "live"
    live: Any = None

    def check(self) -> None:
        """Raise LaunchError, naming the option, for any value that cannot work: before any
        process is started, so an operator's mistake costs nothing."""
        if self.mode not in ("lockstep", "realtime"):
            raise LaunchOptionError(f"mode must be lockstep or realtime, got {self.mode!r}")
        if self.spawn not in ("fork", "exec"):
            raise LaunchOptionError(f"spawn must be 'fork' or 'exec', got {self.spawn!r}")
        if self.poses not in ("relay", "direct"):
            raise LaunchOptionError(f"--poses must be relay or direct, got {self.poses!r}")
        positive = {"--move-deadline": self.move_deadline, "--pose-deadline": self.pose_deadline,
                    "ready deadline": self.ready_deadline, "start-up timeout": self.startup_timeout,
                    "--rate": self.rate, "expire": self.expire, "silent timeout": self.silent_timeout,
                    "agent grace": self.agent_grace, "lease (ms)": self.lease_ms}
        if self.cell_size is not None:
            positive["--cell-size"] = self.cell_size
        if self.timeout is not None:
            positive["timeout"] = self.timeout
        for name, v in positive.items():
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise LaunchOptionError(f"{name} must be a positive number, got {v!r}")
        if self.mode == "realtime" and self.rate > 1000:
            raise LaunchOptionError(f"--rate {self.rate:g} Hz: at most 1000 Hz (one period is at least 1 ms)")
        if self.max_missed < 1:
            raise LaunchOptionError(f"max missed must be at least 1, got {self.max_missed}")
        if self.live is not None and self.mode != "lockstep":
            raise LaunchOptionError(LIVE_NEEDS_LOCKSTEP)
        if self.router is not None:
            check_router(self.router)


def check_router(endpoint: str, timeout: float = 3.0) -> None:
    """LaunchError unless a TCP listener answers at `endpoint` (tcp/HOST:PORT): a router that
    is not there fails here, in a line, not deep inside the first session after a wait."""
    proto, _, addr = endpoint.partition("/")
    host, _, port = addr.rpartition(":")
    if proto not in ("tcp", "tls") or not host or not port.isdigit():
        raise LaunchOptionError(f"--router {endpoint!r}: give a router endpoint as tcp/HOST:PORT, e.g. tcp/127.0.0.1:7447")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as e:
        raise LaunchOptionError(f"--router {endpoint}: no router answers there ({e.strerror or e}); start one, "
                          "or leave out --router to have the launcher start its own") from None


def _world_args(run: str, endpoint: str, run_dir: Path, o: LaunchOptions) -> list[str]:
    return ["--run", run, "--connect", endpoint, "--lease-ms", str(o.lease_ms),
            "--config-json", str(run_dir / "config.json"), "--out", str(run_dir),
            "--move-deadline", str(o.move_deadline), "--pose-deadline", str(o.pose_deadline),
            "--ready-deadline", str(o.ready_deadline), "--startup-timeout", str(o.startup_timeout),
            "--max-missed", str(o.max_missed),
            "--refill-timeout", str(o.refill_timeout if o.replace_lost else 0.0),
            *(["--cell-size", repr(o.cell_size)] if o.cell_size else []),
            *(["--clock", "realtime", "--rate", repr(o.rate), "--expire", repr(o.expire),
               "--silent-timeout", repr(o.silent_timeout), "--poses", o.poses] if o.mode == "realtime" else [])]


def agent_args(run: str, endpoint: str, run_dir: Path, lease_ms: int, want_id: int | None = None,
               faults: str | None = None) -> list[str]:
    args = ["--run", run, "--connect", endpoint, "--lease-ms", str(lease_ms),
            "--stats-dir", str(run_dir / "agents")]
    if faults:
        args += ["--faults-json", faults]
    return args + (["--id", str(want_id)] if want_id is not None else [])


def _agent_faults(o: LaunchOptions, rid: int) -> str | None:
    """The message faults (drop / delay) robot rid applies to itself, as JSON (or None)."""
    return o.faults.agent_json(rid) if o.faults is not None else None


def launch(cfg: Config, opts: LaunchOptions | None = None,
           progress: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Run cfg (robots, obstacles, method, steps, seed from cfg.run / cfg.obstacles) as a
    fleet and return the summary (also written to <out_root>/<run-id>/summary.json).

    progress(info) is called once with {"event": "started", "pids": ...}, then on every tick
    the launcher sees with {"event": "tick", "tick", "steps", "collisions", "alive", ...},
    and once more at the end with "final": True (a display throttles; a test can act at an
    exact tick).
    Must be called from the main thread (children die with the thread that forked them).
    """
    o = opts or LaunchOptions()
    o.check()
    run = wire.check_run_id(o.run_id or f"{time.strftime('%Y%m%d-%H%M%S')}-{cfg.run.method}"
                                         f"-n{cfg.run.robots}-{secrets.token_hex(2)}")
    rd = RunDir(Path(o.out_root) / run).create()
    run_dir = rd.path
    rd.write_json(rd.CONFIG, cfg.to_dict())
    rd.write_json(rd.PROVENANCE, provenance(run=run, mode=o.mode))
    view = None
    if o.live is not None:  # before the fleet: it has its start-up costs
        from orchestrator.view.fleet_view import FleetView

        view = FleetView(cfg, o.live, run)
    t0 = time.monotonic()
    with INTERRUPTS.installed(), Fleet(run_dir, o.python, o.lease_ms) as fleet:
        endpoint = o.router or fleet.start_router()
        world = fleet.start("world", "world", _world_args(run, endpoint, run_dir, o))
        # agent-i asks for robot id i: the fault plan's robot ids name these processes
        jobs = [(f"agent-{i}", agent_args(run, endpoint, run_dir, o.lease_ms, i, _agent_faults(o, i)))
                for i in range(cfg.run.robots)]
        spawner = None
        if o.spawn == "fork":
            spawner = fleet.start_spawner()
            fleet.fork_agents(spawner, jobs)
        else:
            for name, args in jobs:
                fleet.start(name, "agent", args)
        if progress:
            progress({"event": "started", "run": run, "router": endpoint,
                      "pids": {c.name: c.pid for c in fleet.children}})
        monitor = _Supervisor(fleet, world, run, run_dir, endpoint, cfg, o, progress, spawner, t0, view)
        asyncio.run(monitor.supervise())
        fleet.end_all()
        if spawner is not None:
            spawner.join(10.0)
        codes = {c.name: c.popen.returncode for c in fleet.children if c.name != "spawner"}
    if codes["world"] != 0:
        raise LaunchError(f"the world exited with {codes['world']}; see {world.log}")
    return _aggregate(run, run_dir, cfg, o, endpoint, codes, monitor, time.monotonic() - t0)


class _Supervisor:
    """Watches the run it launched until the world exits: a RunMonitor fed from the bus,
    plus what only a launcher does: fault plans on ticks, replacements for lost robots, the
    live view (o.live: every cell state, orchestrator/view/fleet_view.py) and progress."""

    def __init__(self, fleet: Fleet, world: Child, run: str, run_dir: Path, endpoint: str,
                 cfg: Config, o: LaunchOptions, progress, spawner: SpawnerClient | None = None,
                 t0: float | None = None, view: Any = None) -> None:
        self.fleet, self.world, self.run, self.run_dir = fleet, world, run, run_dir
        self.endpoint, self.cfg, self.o, self.progress = endpoint, cfg, o, progress
        self.spawner = spawner
        self.t0 = time.monotonic() if t0 is None else t0
        self.faults = o.faults.runner(self._pids) if o.faults is not None else None
        self.mon = RunMonitor(run, on_tick=self._on_tick, on_event=self._on_event)
        self.replacements = 0
        self.view = view  # an orchestrator.view.fleet_view.FleetView, or None

    @property
    def fleet_up(self) -> float | None:
        """Seconds from the launch to the first tick seen."""
        return self.mon.first_tick_time - self.t0 if self.mon.first_tick_time is not None else None

    async def supervise(self) -> None:
        inbox = Inbox()
        mon = self.mon
        stop = watch_exit(self.world.popen, lambda: inbox.offer(_WORLD_EXITED))
        try:
            async with Bus(BusConfig(mode="client", connect=(self.endpoint,), lease_ms=self.o.lease_ms)) as bus:
                bus.subscribe(wire.tick_key(self.run), inbox)
                bus.subscribe(wire.event_sub(self.run), inbox)
                bus.watch_liveliness(wire.alive_sub(self.run, "*"), inbox)
                bus.declare_token(wire.alive_key(self.run, "orchestrator", 0))
                if self.view is not None:
                    self.view.attach(bus)
                async with asyncio.timeout(self.o.timeout):
                    while (item := await inbox.get()) is not _WORLD_EXITED:
                        mon.handle(item)
                        if self.view is not None and not len(inbox):  # caught up: show the newest tick
                            self.view.flush()
                # the process may be seen gone before its last messages (events, the end
                # tick) have come through the router: take them, briefly
                with contextlib.suppress(TimeoutError):
                    async with asyncio.timeout(3.0 if self.world.popen.returncode == 0 else 0.5):
                        while not mon.ended:
                            mon.handle(await inbox.get())
                for item in inbox.drain():
                    mon.handle(item)
                if self.view is not None:
                    self.view.finish()
                agents = [c for c in self.fleet.children if c.name.startswith("agent")]
                # they leave on the world's end tick; the stragglers are ended by the Fleet
                await asyncio.gather(*(wait_exited(a.popen, self.o.agent_grace) for a in agents))
        except TimeoutError:
            raise LaunchError(f"the run did not finish within {self.o.timeout} s") from None
        finally:
            stop()
        self._report(final=True)

    def _on_tick(self, msg: dict[str, Any]) -> None:
        if msg["end"]:
            return
        if self.faults is not None:
            self.faults.on_tick(msg["t"], (self.mon.last_tick_time or 0.0) - (self.mon.first_tick_time or 0.0))
        if self.view is not None:
            self.view.on_tick(msg)
        self._report()

    def _on_event(self, kind: str, rec: dict[str, Any]) -> None:
        if kind == "collision" and self.view is not None:
            self.view.on_collision(rec)
        elif kind == "lost" and self.o.replace_lost and rec["reason"] != "never joined":
            self.replacements += 1
            job = (f"agent-r{self.replacements}", agent_args(self.run, self.endpoint, self.run_dir, self.o.lease_ms))
            if self.spawner is not None:
                self.fleet.fork_agents(self.spawner, [job])
            else:
                self.fleet.start(job[0], "agent", job[1])

    def _pids(self) -> dict[str, Child]:
        return {c.name: c for c in self.fleet.children}

    def _report(self, final: bool = False) -> None:
        if self.progress is None:
            return
        mon = self.mon
        rate = mon.ticks_per_second() or 0.0
        self.progress({"event": "tick", "tick": mon.tick or 0, "steps": self.cfg.run.steps,
                       "collisions": len(mon.collisions), "alive": len(mon.robots_alive), "lost": len(mon.lost),
                       "ticks_per_second": round(rate, 1), "final": final})


def _aggregate(run: str, run_dir: Path, cfg: Config, o: LaunchOptions, endpoint: str,
               codes: dict[str, int], monitor: _Supervisor, wall: float) -> dict[str, Any]:
    rd = RunDir(run_dir)
    world = rd.read_json(rd.WORLD)
    agents = rd.read_agents()
    summary = {
        "run": run, "method": cfg.run.method, "robots": cfg.run.robots, "obstacles": cfg.obstacles.count,
        "steps": cfg.run.steps, "seed": cfg.run.seed, "mode": o.mode,
        "collisions": world["collisions"], "mean_potential": world["mean_potential"],
        # what the orchestrator heard on the bus: messages, and distinct (tick, robot)
        "collisions_heard": monitor.mon.collision_messages, "collisions_heard_distinct": len(monitor.mon.collisions),
        "agents_lost": len(world["lost"]), "agents_replaced": len(world["joined"]),
        "lost": world["lost"], "ticks_per_second": world["ticks_per_second"], "ticks": world["ticks"],
        "startup_seconds": world["startup_seconds"], "wall_seconds": round(wall, 2),
        "router": endpoint, "exit_codes": codes,
        "malformed": {"world": world["malformed"], "agents": sum(a["malformed"] for a in agents),
                      "orchestrator": monitor.mon.malformed},
        "move_misses": world["move_misses"], "pose_timeouts": sum(a["pose_timeouts"] for a in agents),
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
        "events": "events.jsonl", "provenance": "provenance.json", "run_dir": str(run_dir),
    }
    rd.write_json(rd.SUMMARY, summary)
    return summary


def _realtime_figures(agents: list[dict[str, Any]], world: dict[str, Any]) -> dict[str, Any]:
    """The realtime clock's report: achieved control rate, age of the sensed data."""
    rates = [a["control_rate_hz"] for a in agents if a.get("control_rate_hz")]
    ages = sorted(x for a in agents for x in a.get("data_age_sample", []))

    def pct(q: float) -> float | None:
        return round(1e3 * ages[min(len(ages) - 1, int(q * len(ages)))], 3) if ages else None

    return {"control_rate_hz": {"mean": round(sum(rates) / len(rates), 3) if rates else None,
                                "min": min(rates) if rates else None},
            "data_age_ms": {"p50": pct(0.5), "p99": pct(0.99)},
            "neighbours_expired": sum(a.get("expired", 0) for a in agents),
            "world_lateness_ms_p99": world.get("world_lateness_ms_p99")}

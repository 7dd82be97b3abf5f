"""Launch a distributed run: a router, the world and N agents as OS processes; wait; aggregate.

The children are started and ended by `orchestrator.fleet.Fleet`: every exit path of
`launch` — normal end, exception, Ctrl-C, SIGTERM — ends every child by PID (SIGTERM, then
SIGKILL after a grace period), and each child dies with its parent (PR_SET_PDEATHSIG).

The run directory runs/<run-id>/ gets config.json, provenance.json, events.jsonl,
trajectory.npz and world.json (from the world), agents/agent-<id>.json, logs/*.log and
summary.json.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import json
import secrets
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from core import wire
from core.bus import Bus, BusConfig, Inbox, Sample
from core.bus.spawn import SpawnerClient
from core.params import METHODS, Config, ConfigError, apply_overrides, load_config, parse_set_items

from .fleet import (
    INTERRUPTS,
    Child,
    Fleet,
    LaunchError,
    wait_exited,
    watch_exit,
)
from .provenance import provenance

__all__ = ["LaunchError", "LaunchOptions", "build_parser", "cmd_launch", "launch"]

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
    faults: Any = None  # an orchestrator.faults.FaultPlan, or None
    # the live view (lockstep only): an observer(step, StepState), e.g. an
    # orchestrator.live.LiveServer, fed with every tick the launcher can show
    # (orchestrator/live_fleet.py); summary.json then reports its frames under "live"
    live: Any = None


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

    progress(info) is called once with {"event": "started", "pids": ...} and then about
    twice a second with {"event": "tick", "tick", "steps", "collisions", "alive", ...}.
    Must be called from the main thread (children die with the thread that forked them).
    """
    o = opts or LaunchOptions()
    if o.mode not in ("lockstep", "realtime"):
        raise LaunchError(f"mode must be lockstep or realtime, got {o.mode!r}")
    if o.spawn not in ("fork", "exec"):
        raise LaunchError(f"spawn must be 'fork' or 'exec', got {o.spawn!r}")
    if o.live is not None and o.mode != "lockstep":
        raise LaunchError(LIVE_NEEDS_LOCKSTEP)
    run = wire.check_run_id(o.run_id or f"{time.strftime('%Y%m%d-%H%M%S')}-{cfg.run.method}"
                                         f"-n{cfg.run.robots}-{secrets.token_hex(2)}")
    run_dir = Path(o.out_root) / run
    run_dir.mkdir(parents=True, exist_ok=False)
    (run_dir / "config.json").write_text(json.dumps(cfg.to_dict(), indent=1))
    (run_dir / "provenance.json").write_text(json.dumps(provenance(run=run, mode=o.mode), indent=1))
    view = None
    if o.live is not None:  # before the fleet: it has its start-up costs
        from .live_fleet import FleetView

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
        monitor = _Monitor(fleet, world, run, run_dir, endpoint, cfg, o, progress, spawner, t0, view)
        asyncio.run(monitor.supervise())
        fleet.end_all()
        if spawner is not None:
            spawner.join(10.0)
        codes = {c.name: c.popen.returncode for c in fleet.children if c.name != "spawner"}
    if codes["world"] != 0:
        raise LaunchError(f"the world exited with {codes['world']}; see {world.log}")
    return _aggregate(run, run_dir, cfg, o, endpoint, codes, monitor, time.monotonic() - t0)


class _Monitor:
    """Watches the run over Zenoh (ticks, events, liveliness) until the world exits; with a
    live observer (o.live) also every cell state, for the view (orchestrator/live_fleet.py)."""

    def __init__(self, fleet: Fleet, world: Child, run: str, run_dir: Path, endpoint: str,
                 cfg: Config, o: LaunchOptions, progress, spawner: SpawnerClient | None = None,
                 t0: float | None = None, view: Any = None) -> None:
        self.fleet, self.world, self.run, self.run_dir = fleet, world, run, run_dir
        self.endpoint, self.cfg, self.o, self.progress = endpoint, cfg, o, progress
        self.spawner = spawner
        self.t0 = time.monotonic() if t0 is None else t0
        self.fleet_up: float | None = None  # seconds from the launch to the first tick seen
        self.faults = o.faults.runner(self._pids) if o.faults is not None else None
        self.tick = 0
        self.collisions = 0
        self.collision_keys: set[tuple[int, int]] = set()  # (tick, robot): a duplicate shows up
        self.ended = False  # the world's end tick was seen
        self.alive: set[str] = set()
        self.lost: list[dict[str, Any]] = []
        self.replacements = 0
        self.malformed = 0
        self._last_report = 0.0
        self._first_tick: float | None = None
        self._last_tick = 0.0
        self.view = view  # an orchestrator.live_fleet.FleetView, or None

    async def supervise(self) -> None:
        inbox = Inbox()
        stop = watch_exit(self.world.popen, lambda: inbox.offer(_WORLD_EXITED))
        try:
            async with Bus(BusConfig(mode="client", connect=(self.endpoint,), lease_ms=self.o.lease_ms)) as bus:
                bus.subscribe(wire.tick_key(self.run), inbox)
                bus.subscribe(wire.event_sub(self.run), inbox)
                bus.watch_liveliness(wire.alive_sub(self.run, "robot"), inbox)
                bus.declare_token(wire.alive_key(self.run, "orchestrator", 0))
                if self.view is not None:
                    self.view.attach(bus)
                async with asyncio.timeout(self.o.timeout):
                    while (item := await inbox.get()) is not _WORLD_EXITED:
                        self._handle(item)
                        if self.view is not None and not len(inbox):  # caught up: show the newest tick
                            self.view.flush()
                # the process may be seen gone before its last messages (events, the end
                # tick) have come through the router: take them, briefly
                with contextlib.suppress(TimeoutError):
                    async with asyncio.timeout(3.0 if self.world.popen.returncode == 0 else 0.5):
                        while not self.ended:
                            self._handle(await inbox.get())
                for item in inbox.drain():
                    self._handle(item)
                if self.view is not None:
                    self.view.finish()
                agents = [c for c in self.fleet.children if c.name.startswith("agent")]
                # they leave on the world's end tick; the stragglers are ended by the Fleet
                await asyncio.gather(*(wait_exited(a.popen, self.o.agent_grace) for a in agents))
        except TimeoutError:
            raise LaunchError(f"the run did not finish within {self.o.timeout} s") from None
        finally:
            stop()
        self._report(force=True)

    def _handle(self, item: Sample) -> None:
        try:
            key = wire.parse_key(self.run, item.key)
            if key.kind == "alive":
                (self.alive.add if item.kind == "put" else self.alive.discard)(key.args[1])
            elif key.kind == "tick":
                msg = wire.decode("tick", item.payload)
                self.tick = msg["t"]
                self.ended = self.ended or msg["end"]
                self._last_tick = time.monotonic()
                if self._first_tick is None:
                    self._first_tick = self._last_tick
                    self.fleet_up = self._first_tick - self.t0
                if self.faults is not None and not msg["end"]:
                    self.faults.on_tick(msg["t"], self._last_tick - self._first_tick)
                if self.view is not None:
                    self.view.on_tick(msg)
                self._report()
            elif key.kind == "event":
                kind = key.args[0]
                msg = wire.decode(kind, item.payload)
                if kind == "collision":
                    self.collisions += 1
                    self.collision_keys.add((msg["tick"], msg["robot"]))
                    if self.view is not None:
                        self.view.on_collision(msg)
                elif kind == "lost":
                    self.lost.append(msg)
                    if self.o.replace_lost and msg["reason"] != "never joined":
                        self.replacements += 1
                        job = (f"agent-r{self.replacements}",
                               agent_args(self.run, self.endpoint, self.run_dir, self.o.lease_ms))
                        if self.spawner is not None:
                            self.fleet.fork_agents(self.spawner, [job])
                        else:
                            self.fleet.start(job[0], "agent", job[1])
        except wire.WireError:
            self.malformed += 1

    def _pids(self) -> dict[str, Child]:
        return {c.name: c for c in self.fleet.children}

    def _report(self, force: bool = False) -> None:
        now = time.monotonic()
        if self.progress is None or (not force and now - self._last_report < 0.5):
            return
        self._last_report = now
        span = self._last_tick - (self._first_tick or 0.0)
        rate = self.tick / span if self._first_tick is not None and span > 0 else 0.0
        self.progress({"event": "tick", "tick": self.tick, "steps": self.cfg.run.steps,
                       "collisions": self.collisions, "alive": len(self.alive), "lost": len(self.lost),
                       "ticks_per_second": round(rate, 1)})


def _aggregate(run: str, run_dir: Path, cfg: Config, o: LaunchOptions, endpoint: str,
               codes: dict[str, int], monitor: _Monitor, wall: float) -> dict[str, Any]:
    world = json.loads((run_dir / "world.json").read_text())
    agents = [json.loads(p.read_text()) for p in sorted((run_dir / "agents").glob("agent-*.json"))]
    summary = {
        "run": run, "method": cfg.run.method, "robots": cfg.run.robots, "obstacles": cfg.obstacles.count,
        "steps": cfg.run.steps, "seed": cfg.run.seed, "mode": o.mode,
        "collisions": world["collisions"], "mean_potential": world["mean_potential"],
        # what the orchestrator heard on the bus: messages, and distinct (tick, robot)
        "collisions_heard": monitor.collisions, "collisions_heard_distinct": len(monitor.collision_keys),
        "agents_lost": len(world["lost"]), "agents_replaced": len(world["joined"]),
        "lost": world["lost"], "ticks_per_second": world["ticks_per_second"], "ticks": world["ticks"],
        "startup_seconds": world["startup_seconds"], "wall_seconds": round(wall, 2),
        "router": endpoint, "exit_codes": codes,
        "malformed": {"world": world["malformed"], "agents": sum(a["malformed"] for a in agents),
                      "orchestrator": monitor.malformed},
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
        "events": "events.jsonl", "provenance": "provenance.json",
    }
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=1))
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


# -- command line -----------------------------------------------------------------------
def build_parser(p: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    p = p or argparse.ArgumentParser(prog="python -m orchestrator.launch", description=__doc__.split("\n")[0])
    p.add_argument("--robots", "-n", type=int)
    p.add_argument("--obstacles", "-m", type=int)
    p.add_argument("--method", choices=METHODS)
    p.add_argument("--steps", "-T", type=int)
    p.add_argument("--mode", choices=["lockstep", "realtime"], default="lockstep")
    p.add_argument("--rate", type=float, default=10.0, help="realtime: every node's period, Hz")
    p.add_argument("--poses", choices=["relay", "direct"], default="relay",
                   help="realtime: robots read each other from the world's cell states (relay, the "
                        "default: fewer deliveries) or from each other's pose messages (direct: fresher)")
    p.add_argument("--seed", type=int)
    p.add_argument("--router", metavar="tcp/HOST:PORT", help="use this router instead of starting one")
    p.add_argument("--out", type=Path, default=Path("runs"), help="parent of the run directory")
    p.add_argument("--config", type=Path)
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE")
    p.add_argument("--run-id")
    p.add_argument("--move-deadline", type=float, default=5.0)
    p.add_argument("--pose-deadline", type=float, default=2.0)
    p.add_argument("--replace-lost", action="store_true", help="start a new agent for every lost one")
    p.add_argument("--faults", type=Path, metavar="PLAN.toml",
                   help="a fault plan: kill / stop / cont / drop / delay at chosen ticks (orchestrator/faults.py)")
    p.add_argument("--spawn", choices=["fork", "exec"], default="fork",
                   help="fork agents from one warm zygote (default) or exec one python per agent")
    p.add_argument("--cell-size", type=float, help="the world's cell size (default: the sensing range)")
    p.add_argument("--json", action="store_true", help="progress and summary as JSON lines")
    p.add_argument("--no-progress", action="store_true")
    return p


def cmd_launch(args: argparse.Namespace, live: Callable[[Config], Any] | None = None) -> int:
    """The `foresight launch` command: parse, run, print. Returns the exit code.

    live(cfg): with --live, starts the live view for the resolved config and returns its
    observer (the caller owns and closes it); called before anything is started.
    """
    try:
        cfg = apply_overrides(load_config(getattr(args, "config", None)), parse_set_items(getattr(args, "set", None)),
                              "--set")
        over = {"run__runs": 1}
        for key, val in (("run__method", args.method), ("run__robots", args.robots),
                         ("obstacles__count", args.obstacles), ("run__steps", args.steps), ("run__seed", args.seed)):
            if val is not None:
                over[key] = val
        cfg = cfg.replace(**over)
    except ConfigError as e:
        print(f"foresight launch: config error: {e}", file=sys.stderr)
        return 2
    plan = None
    if getattr(args, "faults", None) is not None:
        from .faults import FaultPlanError, load_plan

        try:
            plan = load_plan(args.faults).resolve(cfg.run.robots, args.mode)
        except FaultPlanError as e:
            print(f"foresight launch: {e}", file=sys.stderr)
            return 2
    opts = LaunchOptions(mode=args.mode, router=args.router, out_root=args.out,
                         run_id=getattr(args, "run_id", None),
                         move_deadline=getattr(args, "move_deadline", 5.0),
                         pose_deadline=getattr(args, "pose_deadline", 2.0),
                         replace_lost=getattr(args, "replace_lost", False),
                         spawn=getattr(args, "spawn", "fork"), cell_size=getattr(args, "cell_size", None),
                         rate=getattr(args, "rate", 10.0), poses=getattr(args, "poses", "relay"),
                         faults=plan)
    if live is not None:
        if opts.mode != "lockstep":
            print(f"foresight launch: {LIVE_NEEDS_LOCKSTEP}", file=sys.stderr)
            return 2
        opts = dataclasses.replace(opts, live=live(cfg))
    as_json = getattr(args, "json", False)
    tty = sys.stderr.isatty()
    last_line = [-1e9]

    def show(info: dict[str, Any]) -> None:
        if as_json:
            print(json.dumps(info), flush=True)
        elif info["event"] == "started":
            print(f"run {info['run']} via {info['router']}: {len(info['pids'])} processes", file=sys.stderr)
        else:
            line = (f"tick {info['tick']}/{info['steps']}  collisions {info['collisions']}  "
                    f"alive {info['alive']}  lost {info['lost']}  {info['ticks_per_second']} ticks/s")
            if tty:  # one line, redrawn
                print(f"\r{line}", end="", file=sys.stderr, flush=True)
            elif time.monotonic() - last_line[0] >= 10.0:  # a log: a line every 10 s
                last_line[0] = time.monotonic()
                print(line, file=sys.stderr, flush=True)

    quiet = getattr(args, "no_progress", False) and not as_json
    try:
        summary = launch(cfg, opts, None if quiet else show)
    except LaunchError as e:
        print(f"\nforesight launch: {e}", file=sys.stderr)
        return 1
    except (KeyboardInterrupt, asyncio.CancelledError):
        print("\nforesight launch: interrupted; every child has been ended", file=sys.stderr)
        return 130
    if as_json:
        print(json.dumps({"event": "summary", **summary}), flush=True)
    else:
        if tty and not quiet:
            print(file=sys.stderr)  # end the redrawn progress line
        print(f"{summary['method']} n={summary['robots']} m={summary['obstacles']} T={summary['steps']}: "
              f"{summary['collisions']} collisions, {summary['agents_lost']} lost, "
              f"{summary['agents_replaced']} replaced, {summary['ticks_per_second']} ticks/s -> "
              f"{Path(args.out) / summary['run']}")
    return 0


if __name__ == "__main__":
    sys.exit(cmd_launch(build_parser().parse_args()))

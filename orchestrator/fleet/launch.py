"""Launch a distributed run: a router, the world and N agents as OS processes; wait; aggregate.

The children are started and ended by `orchestrator.fleet.supervise.Fleet`: every exit path of
`launch` — normal end, exception, Ctrl-C, SIGTERM — ends every child by PID (SIGTERM, then
SIGKILL after a grace period), and each child dies with its parent (PR_SET_PDEATHSIG).

The run directory runs/<run-id>/ (its files: foresight/rundir.py) gets config.json and
provenance.json first, then summary.json with status "running", options/<node>.json (what
each node is started with), the world's and the agents' files, and summary.json again last:
"complete", or "failed" with the reason (the world failed, the timeout, an interrupt, every
robot lost) and the last tick seen. "running" left behind means the launcher was killed.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import math
import socket
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from foresight import wire
from foresight.bus import Bus, BusConfig, Inbox, auth
from foresight.bus.spawn import SpawnerClient
from foresight.core.nodeopts import AgentOptions, WorldOptions
from foresight.core.params import BATCH_ONLY_METHODS, Config, ConfigError
from foresight.core.provenance import provenance
from foresight.rundir import RunDir

from .access import Access
from .aggregate import KEEP, aggregate, head
from .hosts import Placement, node_args, start_agent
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
log = logging.getLogger("launch")



@dataclass(frozen=True, kw_only=True)
class LaunchOptions:
    """How `launch` runs a fleet (the run itself is its Config): where, how, how long.

    router: an existing router endpoint to use instead of starting one. timeout:
    wall-clock limit for the whole run (None: the world's own deadlines bound it).

    world / agent: the nodes' own options (foresight.core.nodeopts: deadlines, the clock, timeouts,
    each validated where it is made); the launcher fills in what is the run's (run id,
    config, output places, robot ids, fault windows) and hands each node its options as a
    JSON file (runs/<run-id>/options/<node>.json, --options-json)."""

    world: WorldOptions = field(default_factory=WorldOptions)
    agent: AgentOptions = field(default_factory=AgentOptions)
    router: str | None = None
    out_root: Path = Path("runs")
    run_id: str | None = None
    lease_ms: int = BusConfig.lease_ms
    replace_lost: bool = False  # start a new agent (a new id) for every lost one
    # with replace_lost: how long the world waits for it to join (the world's refill_timeout)
    refill_timeout: float = 60.0
    agent_grace: float = 30.0  # after the world ends, agents get this long to exit
    # the world's liveliness token gone this long (s) while its process lives (stopped, hung,
    # or cut off from us): the run is ended, "failed" with the reason and the last tick seen.
    # Longer than a router restart takes (Zenoh clients retry their router every 1-4 s).
    world_grace: float = 15.0
    timeout: float | None = None
    python: str = sys.executable
    # "fork": agents are forked from one warm zygote (python -m agent.spawner): start-up
    # and memory paid once. "exec": one `python -m agent` per robot (what compose runs).
    spawn: str = "fork"
    faults: Any = None  # an orchestrator.fleet.faults.FaultPlan, or None
    # the live view (lockstep only): an observer(step, StepState), e.g. an
    # orchestrator.view.live.LiveServer, fed with every tick the launcher can show
    # (orchestrator/view/fleet_view.py); summary.json then reports its frames under "live"
    live: Any = None
    # Zenoh's user/password auth and access control at the router, per role (foresight/bus/auth.py).
    # None: on, unless `router` is someone else's (it cannot hold this run's credentials).
    auth: bool | None = None
    # TLS (mutual) on every link, with a CA and certificates made for the run (foresight/bus/tls.py)
    tls: bool = False
    # several hosts (orchestrator/fleet/hosts.py): a router on each, the world on the first,
    # the agents spread over the others; the launcher runs on the first. () : one router, here.
    hosts: tuple[Any, ...] = ()

    @property
    def secured(self) -> bool:
        """Auth and access control on?"""
        return self.router is None if self.auth is None else self.auth

    @property
    def mode(self) -> str:
        """The run's clock: lockstep or realtime (the world's)."""
        return self.world.clock

    def check(self) -> None:
        """Raise LaunchError, naming the option, for any value that cannot work: before any
        process is started, so an operator's mistake costs nothing. (The nodes' options
        were checked when they were made.)"""
        if self.spawn not in ("fork", "exec"):
            raise LaunchOptionError(f"spawn must be 'fork' or 'exec', got {self.spawn!r}")
        positive = {"agent grace": self.agent_grace, "world grace": self.world_grace, "lease (ms)": self.lease_ms,
                    "refill timeout": self.refill_timeout}
        if self.timeout is not None:
            positive["timeout"] = self.timeout
        for name, v in positive.items():
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise LaunchOptionError(f"{name} must be a positive number, got {v!r}")
        if self.live is not None and self.mode != "lockstep":
            raise LaunchOptionError(LIVE_NEEDS_LOCKSTEP)
        if self.router is not None and (self.auth or self.tls):
            raise LaunchOptionError("--router: a router the launcher does not start holds none of this run's "
                                    "credentials or certificates; leave out --router, or --tls and --auth")
        if self.hosts and (self.router is not None or self.tls):
            raise LaunchOptionError("hosts: the launcher starts a router on every host (no --router), and its "
                                    "certificates name one host only (no --tls with several hosts yet)")
        if self.router is not None:
            check_router(self.router)

    def world_options(self, run: str, run_dir: Path) -> WorldOptions:
        """The world's options for this run: its files under run_dir, refill only with
        replace_lost, and cell states on for the live view."""
        return dataclasses.replace(self.world, run=run, config_json=run_dir / "config.json", out=run_dir,
                                   refill_timeout=self.refill_timeout if self.replace_lost else 0.0,
                                   # the live view reads the cells' own states (robots read views)
                                   cell_states="on" if self.live is not None else self.world.cell_states)

    def agent_options(self, run: str, run_dir: Path, want_id: int | None = None) -> AgentOptions:
        """Robot want_id's options (None: any id), with its fault windows."""
        faults = self.faults.agent_json(want_id) if self.faults is not None and want_id is not None else None
        return dataclasses.replace(self.agent, run=run, want_id=want_id, stats_dir=run_dir / "agents",
                                   faults=faults)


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


def launch(cfg: Config, opts: LaunchOptions | None = None,
           progress: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Run cfg (robots, obstacles, method, steps, seed from cfg.run / cfg.obstacles) as a
    fleet and return the summary (also written to <out_root>/<run-id>/summary.json).

    progress(info) is called once with {"event": "started", "pids": ...}, then on every tick
    the launcher sees with {"event": "tick", "tick", "steps", "collisions", "alive", ...}
    (realtime: also "rate", "world_rate_hz" over the world's last seconds and "overloaded"),
    and once more at the end with "final": True (a display throttles; a test can act at an
    exact tick).
    Must be called from the main thread (children die with the thread that forked them).
    """
    o = opts or LaunchOptions()
    o.check()
    if cfg.run.method in BATCH_ONLY_METHODS or cfg.delay.steps:
        raise ConfigError(f"run.method {cfg.run.method!r} / delay.steps {cfg.delay.steps}: the batch simulator "
                          "only (the fleet's delay is real)")
    run = wire.check_run_id(o.run_id or RunDir.new_id(cfg.run.method, cfg.run.robots))
    rd = RunDir(Path(o.out_root) / run).create()
    run_dir = rd.path
    rd.write_json(rd.CONFIG, cfg.to_dict())
    rd.write_json(rd.PROVENANCE, provenance(run=run, mode=o.mode))
    # replaced at the end (complete or failed); left "running" only by a launcher that was
    # killed outright (SIGKILL): the run did not finish
    rd.write_json(rd.SUMMARY, head(run, run_dir, cfg, o, "running"))
    monitor: _Supervisor | None = None
    view = None
    if o.live is not None:  # before the fleet: it has its start-up costs
        from orchestrator.view.fleet_view import FleetView

        view = FleetView(cfg, o.live, run)
    t0 = time.monotonic()
    failed = _FailedSummary(rd, head(run, run_dir, cfg, o, "failed"), lambda: monitor)
    access = Access.for_run(o, run, run_dir, cfg.run.robots)
    place = Placement()
    with failed, INTERRUPTS.installed(), Fleet(run_dir, o.python, o.lease_ms) as fleet, contextlib.closing(place):
        if o.hosts:
            place.start(fleet, tuple(o.hosts), access)
        else:
            place.single(o.router or fleet.start_router(scheme=access.scheme, extra=access.router_args()))
        world = fleet.start("world", "world", node_args(access, place.endpoint(place.world), run_dir, "world",
                                                        auth.WORLD, o.world_options(run, run_dir)), host=place.world)
        # agent-i asks for robot id i, and logs in as robot-i: the fault plan's robot ids
        # name these processes, and the router lets each publish robot i's keys only
        spawners: dict[str | None, SpawnerClient] = {}
        for i in range(cfg.run.robots):
            start_agent(fleet, place, access, spawners, o, f"agent-{i}", i, o.agent_options(run, run_dir, i))
        if progress:
            progress({"event": "started", "run": run, "router": place.local,
                      "pids": {c.name: c.pid for c in fleet.children}})
        monitor = _Supervisor(fleet, world, run, run_dir, place, cfg, o, progress, spawners, t0, view, access)
        asyncio.run(monitor.supervise())
        fleet.end_all()
        for spawner in spawners.values():
            spawner.join(10.0)
        codes = {c.name: c.popen.returncode for c in fleet.children if not c.name.startswith("spawner")}
    if codes["world"] != 0:
        with failed:
            raise LaunchError(f"the world exited with {codes['world']}; see {world.log}")
    return aggregate(run, run_dir, cfg, o, place.describe(), codes, monitor, time.monotonic() - t0)


@dataclass
class _FailedSummary:
    """`with` it: whatever escapes (a failed world, the timeout, an interrupt) first replaces
    summary.json with status "failed", the reason and the last tick the launcher saw."""

    rd: RunDir
    head: dict[str, Any]
    monitor: Callable[[], Any]

    def __enter__(self) -> None:
        return None

    def __exit__(self, typ, e, tb) -> None:
        if e is not None:
            mon = self.monitor()
            self.rd.write_json(self.rd.SUMMARY, {**self.head, "reason": str(e) or typ.__name__,
                                                 "last_tick": mon.mon.tick if mon is not None else None})


class _Supervisor:
    """Watches the run it launched until the world exits: a RunMonitor fed from the bus,
    plus what only a launcher does: fault plans on ticks, replacements for lost robots, the
    live view (o.live: every cell state, orchestrator/view/fleet_view.py) and progress."""

    def __init__(self, fleet: Fleet, world: Child, run: str, run_dir: Path, place: Placement,
                 cfg: Config, o: LaunchOptions, progress, spawners: dict[str | None, SpawnerClient] | None = None,
                 t0: float | None = None, view: Any = None, access: Access | None = None) -> None:
        self.fleet, self.world, self.run, self.run_dir = fleet, world, run, run_dir
        self.place, self.cfg, self.o, self.progress = place, cfg, o, progress
        self.spawners = spawners if spawners is not None else {}
        self.t0 = time.monotonic() if t0 is None else t0
        self.faults = o.faults.runner(self._pids) if o.faults is not None else None
        self.mon = RunMonitor(run, on_tick=self._on_tick, on_event=self._on_event, on_liveliness=self._on_liveliness)
        self.world_gone = False  # its token went: we may have missed what it said meanwhile
        self.catch_up_due = False  # its token is back: read its event log for what was missed
        self.replacements = 0
        self.view = view  # an orchestrator.view.fleet_view.FleetView, or None
        self.access = access or Access(o)

    @property
    def fleet_up(self) -> float | None:
        """Seconds from the launch to the first tick seen."""
        return self.mon.first_tick_time - self.t0 if self.mon.first_tick_time is not None else None

    async def supervise(self) -> None:
        inbox = Inbox()
        mon = self.mon
        stop = watch_exit(self.world.popen, lambda: inbox.offer(_WORLD_EXITED))
        try:
            async with Bus(self.access.bus_config(self.place.local, auth.ORCHESTRATOR)) as bus:
                bus.subscribe(wire.tick_key(self.run), inbox)
                bus.subscribe(wire.event_sub(self.run), inbox)
                bus.watch_liveliness(wire.alive_sub(self.run, "*"), inbox)
                bus.declare_token(wire.alive_key(self.run, "orchestrator", 0))
                if self.view is not None:
                    self.view.attach(bus)
                async with asyncio.timeout(self.o.timeout):
                    while (item := await self._next(inbox)) is not _WORLD_EXITED:
                        mon.handle(item)
                        if self.catch_up_due:  # subscribed all along: what comes meanwhile waits
                            self.catch_up_due = False
                            await mon.catch_up(bus)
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

    async def _next(self, inbox: Inbox) -> Any:
        """The next item; LaunchError once the world's token has been gone for world_grace."""
        while True:
            gone = self.mon.world_gone_at
            if gone is None:
                return await inbox.get()
            left = gone + self.o.world_grace - time.monotonic()
            if left <= 0:
                raise LaunchError(f"the world's liveliness token was gone for {self.o.world_grace:g} s while its "
                                  f"process lived (stopped, hung, or cut off from the router); ended at tick "
                                  f"{self.mon.tick}")
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(left):
                    return await inbox.get()

    def _on_tick(self, msg: wire.TickMsg) -> None:
        if msg["end"]:
            return
        if self.faults is not None:
            self.faults.on_tick(msg["t"], (self.mon.last_tick_time or 0.0) - (self.mon.first_tick_time or 0.0))
        if self.view is not None:
            self.view.on_tick(msg)
        self._report()

    def _on_event(self, kind: str, rec: dict[str, Any]) -> None:
        if kind in ("lost", "joined"):  # as it happens: the world may not tick for a while after a loss
            self._report(event=kind)
        if kind == "collision" and self.view is not None:
            self.view.on_collision(rec)
        elif kind == "lost" and self.o.replace_lost and rec["reason"] != "never joined":
            # a replacement gets the next spare id, named by the launcher (its credential is
            # that robot's): robots n, n+1, ...
            rid = self.cfg.run.robots + self.replacements
            if not self.access.has_robot(rid):
                log.warning("no spare robot credential left for a replacement (robot %d)", rid)
                return
            self.replacements += 1
            name = f"agent-r{self.replacements}"
            opts = dataclasses.replace(self.o.agent_options(self.run, self.run_dir, rid), faults=None)
            start_agent(self.fleet, self.place, self.access, self.spawners, self.o, name, rid, opts,
                         like=rec["robot"])

    def _on_liveliness(self, role: str, ident: str, alive: bool) -> None:
        if role != "world":
            return
        if not alive:
            self.world_gone = True
        elif self.world_gone:
            # it is back (a router restarted, a link came back): the losses it published
            # meanwhile reached nobody; its event log has them (RunMonitor.catch_up, as
            # attach reads it), each new one told to _on_event once (replaced, with
            # --replace-lost)
            self.world_gone = False
            self.catch_up_due = True

    def _pids(self) -> dict[str, Child]:
        return {c.name: c for c in self.fleet.children}

    def _report(self, final: bool = False, event: str = "tick") -> None:
        if self.progress is None:
            return
        mon = self.mon
        rate = mon.ticks_per_second() or 0.0
        info = {"event": event, "tick": mon.tick or 0, "steps": self.cfg.run.steps,
                "collisions": len(mon.collisions), "alive": len(mon.robots_alive), "lost": len(mon.lost),
                "ticks_per_second": round(rate, 1), "final": final}
        if self.o.mode == "realtime" and (recent := mon.world_rate()) is not None:
            # the world's own rate over its last seconds: below KEEP of the asked, overloaded
            # (the rule's world part; the robots' figures come with the summary)
            info.update(rate=self.o.world.rate, world_rate_hz=round(recent, 2),
                        overloaded=recent < KEEP * self.o.world.rate)
        self.progress(info)

"""The distributed fleet on the command line: launch, attach, bench fleet."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import json
import sys
import time
from contextlib import ExitStack
from pathlib import Path
from typing import Any

from foresight.core.nodeopts import AttachOptions, WorldOptions, add_option_args, given_options
from foresight.core.params import FLEET_METHODS, config_from_mapping

from .common import add_config_args, add_live_args, load_args_config, say, serve_live

__all__ = ["add_commands", "attach_main", "attach_parser", "parse_attach"]


# -- launch ------------------------------------------------------------------------------
_WORLD_FLAGS = ("clock", "rate", "poses", "move_deadline", "pose_deadline", "cell_size", "silent_timeout",
                "alive_grace")


def add_launch_args(p: argparse.ArgumentParser) -> None:
    """`foresight launch`'s flags: the run's sizes and config, the world's options, router,
    auth, TLS, faults, spawning, progress, recording and the live view."""
    p.add_argument("--robots", "-n", type=int)
    p.add_argument("--obstacles", "-m", type=int)
    p.add_argument("--method", choices=FLEET_METHODS)
    p.add_argument("--steps", "-T", type=int)
    # the world's options a person sets here: their flags, helps and defaults are foresight.core.nodeopts'
    add_option_args(p, WorldOptions, only=_WORLD_FLAGS, flags={"clock": "--mode"})
    p.add_argument("--seed", type=int)
    p.add_argument("--router", metavar="tcp/HOST:PORT", help="use this router instead of starting one")
    p.add_argument("--out", type=Path, default=Path("runs"), help="parent of the run directory")
    add_config_args(p)
    p.add_argument("--run-id")
    p.add_argument("--replace-lost", action="store_true", help="start a new agent for every lost one")
    p.add_argument("--faults", type=Path, metavar="PLAN.toml",
                   help="a fault plan: kill / stop / cont / drop / delay at chosen ticks (orchestrator/fleet/faults.py)")
    p.add_argument("--spawn", choices=["fork", "exec"], default="fork",
                   help="fork agents from one warm zygote (default) or exec one python per agent")
    p.add_argument("--no-auth", dest="auth", action="store_false", default=None,
                   help="no credentials, no access control at the router (default: on, one role per node; "
                        "off with --router)")
    p.add_argument("--tls", action="store_true",
                   help="mutual TLS on every link, with a CA and certificates made for the run")
    p.add_argument("--json", action="store_true", help="progress and summary as JSON lines")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--record", type=Path, metavar="FILE.mcap",
                   help="after the run, write its Foxglove recording (replayed exactly from the run directory)")
    p.add_argument("--sensing-disks", action="store_true",
                   help="with --record / --live: also show each sensing disk")
    add_live_args(p)


class _Progress:
    """Launch progress: JSON lines, a redrawn line on a terminal, or a line every 10 s in a log."""

    def __init__(self, as_json: bool) -> None:
        self.as_json, self.tty, self.last_line = as_json, sys.stderr.isatty(), -1e9
        self.last_tick = -1e9
        self.drawn = False
        self.overloaded = False

    def __call__(self, info: dict[str, Any]) -> None:
        now = time.monotonic()
        if info["event"] == "tick" and not info.get("final") and now - self.last_tick < 0.5:
            return  # the monitor reports every tick; a person needs two lines a second at most
        self.last_tick = now
        if self.as_json:
            print(json.dumps(info), flush=True)
        elif info["event"] == "started":
            say(f"run {info['run']} via {info['router']}: {len(info['pids'])} processes")
        else:
            line = (f"tick {info['tick']}/{info['steps']}  collisions {info['collisions']}  "
                    f"alive {info['alive']}  lost {info['lost']}  {info['ticks_per_second']} ticks/s")
            if info.get("overloaded"):  # realtime: the world's recent rate (orchestrator/fleet/launch.py)
                line += f"  OVERLOADED: world at {info['world_rate_hz']} of {info['rate']:g} periods/s"
            changed, self.overloaded = bool(info.get("overloaded")) != self.overloaded, bool(info.get("overloaded"))
            if self.tty:
                print(f"\r{line}\033[K", end="", file=sys.stderr, flush=True)
                self.drawn = True
            elif now - self.last_line >= 10.0 or changed:
                self.last_line = now
                say(line)

    def end(self) -> None:
        if self.drawn:
            print(file=sys.stderr)  # end the redrawn progress line


def cmd_launch(args: argparse.Namespace) -> int:
    """`foresight launch`: a fleet of router, world and agents to the end of the run; prints
    the summary (--json: JSON lines). 0 if the run completed, 1 if not, 130 interrupted."""
    from orchestrator.fleet.launch import LIVE_NEEDS_LOCKSTEP, LaunchOptions, launch

    cfg = load_args_config(args)
    over: dict[str, Any] = {"run__runs": 1}
    for key, val in (("run__method", args.method), ("run__robots", args.robots),
                     ("obstacles__count", args.obstacles), ("run__steps", args.steps), ("run__seed", args.seed)):
        if val is not None:
            over[key] = val
    cfg = cfg.replace(**over)
    world = WorldOptions(**given_options(WorldOptions, args))  # NodeOptionsError names a bad one
    plan = None
    if args.faults is not None:
        from orchestrator.fleet.faults import load_plan

        plan = load_plan(args.faults).resolve(cfg.run.robots, world.clock)
    if args.live and world.clock != "lockstep":
        raise _usage(LIVE_NEEDS_LOCKSTEP)
    opts = LaunchOptions(world=world, router=args.router, out_root=args.out, run_id=args.run_id,
                         replace_lost=args.replace_lost, spawn=args.spawn, faults=plan, auth=args.auth, tls=args.tls)
    opts.check()  # every option a person can get wrong, before anything starts
    show = None if args.no_progress and not args.json else _Progress(args.json)
    with ExitStack() as stack:
        if args.live:  # the fleet's clock rules: no pacing (the view drops frames it cannot show in time)
            opts = dataclasses.replace(opts, live=serve_live(stack, cfg, args.port, args.wait, speed=None,
                                                             sensing_disks=args.sensing_disks))
        try:
            summary = launch(cfg, opts, show)
        except (KeyboardInterrupt, asyncio.CancelledError):
            say("\nforesight launch: interrupted; every child has been ended")
            return 130
        finally:
            if show is not None:
                show.end()
    run_dir = Path(summary["run_dir"])
    if args.json:
        print(json.dumps({"event": "summary", **summary}), flush=True)
    else:
        print(f"{summary['method']} n={summary['robots']} m={summary['obstacles']} T={summary['steps']}: "
              f"{summary['collisions']} collisions, {summary['agents_lost']} lost, "
              f"{summary['agents_replaced']} replaced, {summary['ticks_per_second']} ticks/s -> {run_dir}")
        if summary.get("overloaded"):  # realtime: the rule's figures past their limits (summary.json "overload")
            say("overloaded: " + ", ".join(f"{k} {c['value']} (limit {c.get('min', c.get('max'))})"
                                           for k, c in summary["overload"].items() if c["over"]))
    if args.record:  # replayed from the run directory the launcher named (foresight.rundir.new_run_id)
        from orchestrator.view.replay import record_run

        path = record_run(run_dir, args.record, sensing_disks=args.sensing_disks)
        say(f"recording: {path} ({path.stat().st_size / 1e6:.2f} MB), replayed from {run_dir}")
    return 0 if summary.get("status", "complete") == "complete" else 1


def _usage(msg: str) -> Exception:
    from orchestrator.fleet.supervise import LaunchOptionError

    return LaunchOptionError(msg)


# -- bench fleet -------------------------------------------------------------------------
def cmd_bench_fleet(args: argparse.Namespace) -> int:
    """`foresight bench fleet`: the fleet against a bare and a same-traffic barrier, per
    size; prints the table."""
    from orchestrator.fleet.bench import bench_fleet, footer, table

    res = bench_fleet(sizes=args.robots, method=args.method, obstacles=args.obstacles, steps=args.steps,
                      barrier_ticks=args.barrier_ticks, repeat=args.repeat, spawn=args.spawn,
                      cell_size=args.cell_size, timeout=args.timeout, keep=args.keep, out=args.out, say=print)
    print()
    print(table(res["rows"]))
    print(f"\n{footer(res)}")
    return 0


def add_bench_fleet_args(p: argparse.ArgumentParser) -> None:
    """`foresight bench fleet`'s flags."""
    p.add_argument("--robots", "-n", type=int, nargs="+", help="fleet sizes (default: 10 40 80)")
    p.add_argument("--method", default="pred", choices=list(FLEET_METHODS))
    p.add_argument("--obstacles", "-m", type=int, default=3)
    p.add_argument("--steps", type=int, help="fleet ticks per size (default: 300 / 200 / 100 by size)")
    p.add_argument("--barrier-ticks", type=int, help="ticks of each barrier per size (default: 600 / 400 / 200)")
    p.add_argument("--repeat", type=int, default=1, help="alternate the two barriers and the fleet this many times (median)")
    p.add_argument("--spawn", choices=["fork", "exec"], default="fork")
    p.add_argument("--cell-size", type=float,
                   help="the world's cell size, also the same-traffic barrier's (default: the sensing range)")
    p.add_argument("--timeout", type=float, default=600.0, help="per phase, seconds")
    p.add_argument("--keep", type=Path, help="keep the run directories here (default: a temporary directory)")
    p.add_argument("--out", type=Path, help="write the results as JSON here")


# -- attach ------------------------------------------------------------------------------
def attach_parser() -> argparse.ArgumentParser:
    """`foresight attach`'s parser: attach's own options and the bus flags."""
    from foresight.bus import add_bus_args

    ap = argparse.ArgumentParser(prog="foresight attach",
                                 description="Attach to a running Foresight fleet and record the run.")
    # attach's options: their flags, helps and defaults are foresight.core.nodeopts.AttachOptions'
    add_option_args(ap, AttachOptions, required=("run",))
    add_bus_args(ap)
    return ap


def parse_attach(argv: list[str]) -> tuple[AttachOptions, Any]:
    """(AttachOptions, BusConfig) of `foresight attach`'s command line; a bad flag exits 2
    (argparse), a bad value raises NodeOptionsError / BusConfigError (ValueErrors)."""
    from foresight.bus import bus_config_from_args

    args = attach_parser().parse_args(argv)
    # its credentials too (--auth-file: a path, never the password)
    return AttachOptions(**given_options(AttachOptions, args)), bus_config_from_args(args)


def attach_main(argv: list[str]) -> int:
    """`foresight attach ...` (also `python -m orchestrator attach ...`, compose's command).
    Exit codes: see orchestrator.fleet.attach.EXIT_CODES; 2 for bad arguments."""
    from foresight.bus import BusError, install_stop_signals, run_node
    from orchestrator.fleet.attach import EXIT_CODES, attach_async

    try:
        opts, bus_config = parse_attach(argv)
        if opts.ready_file is not None:
            with contextlib.suppress(FileNotFoundError):
                opts.ready_file.unlink()  # a stale one from an earlier start would lie to the healthcheck
        cfg = (config_from_mapping(json.loads(opts.config_json.read_text()), str(opts.config_json))
               if opts.config_json else None)
    except (OSError, ValueError) as e:  # NodeOptionsError, BusConfigError and ConfigError are ValueErrors
        print(f"foresight attach: {e}", file=sys.stderr)
        return 2

    async def amain() -> int:
        install_stop_signals(asyncio.get_running_loop(), asyncio.current_task())

        def ready() -> None:
            if opts.ready_file is not None:
                opts.ready_file.parent.mkdir(parents=True, exist_ok=True)
                opts.ready_file.write_text(f"{opts.run}\n")
            print(f"ATTACHED {opts.run} {' '.join(bus_config.connect)}", flush=True)

        summary = await attach_async(bus_config, opts, config=cfg, on_ready=ready)
        return EXIT_CODES.get(summary["status"], 1)

    return run_node("attach", amain, (BusError,))


# -- secrets -----------------------------------------------------------------------------
def cmd_secrets(args: argparse.Namespace) -> int:
    """`foresight secrets`: write a compose fleet's credential files; prints their paths only."""
    from foresight.bus.auth import compose_secrets

    try:
        files = compose_secrets(args.out, args.robots, args.uid)
    except PermissionError as e:  # chown to another uid needs root
        raise _usage(f"--uid {args.uid}: cannot give the files to that user ({e.strerror})") from None
    for name, path in files.items():
        print(f"{name}: {path}")  # paths only: the passwords stay in the files
    return 0


def add_commands(sub: Any, bench: Any) -> None:
    """Register launch (on `sub`) and bench fleet (on `bench`); attach is dispatched by main."""
    p = sub.add_parser("launch", help="run a distributed fleet over Zenoh: router + world + N agent processes")
    add_launch_args(p)
    p.set_defaults(func=cmd_launch)
    p = sub.add_parser("secrets", help="fresh credentials for a compose fleet (compose.yaml's secrets: files)")
    p.add_argument("--robots", "-n", type=int, required=True,
                   help="robot credentials in the agents' pool: at least the fleet's size (and its later joiners)")
    p.add_argument("--out", type=Path, default=Path("secrets"), help="directory of the files (mode 0700; files 0600)")
    p.add_argument("--uid", type=int, help="make the files this user's: the image's is 10001 (needs root)")
    p.set_defaults(func=cmd_secrets)
    p = bench.add_parser("fleet", help="lockstep fleet ticks/s, latency, memory, start-up, against a bare and a same-traffic barrier")
    add_bench_fleet_args(p)
    p.set_defaults(func=cmd_bench_fleet)

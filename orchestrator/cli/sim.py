"""The paper's science on the command line: sim, experiment, calibrate, bench sim, bench scale."""

from __future__ import annotations

import argparse
import json
import os
from contextlib import ExitStack
from pathlib import Path
from typing import Any

from foresight.core.errors import ForesightError
from foresight.core.params import METHODS, ConfigError

from .common import add_config_args, add_live_args, load_args_config, progress_bar, say, serve_live

__all__ = ["add_commands"]


def _add_view_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--record", type=Path, metavar="FILE.mcap", help="write a Foxglove recording (MCAP)")
    add_live_args(p)
    p.add_argument("--speed", type=float, default=1.0,
                   help="live pacing, x real time with one step = 0.1 s (0: as fast as it runs)")
    p.add_argument("--view-run", type=int, default=0, help="which run index to record / serve")
    p.add_argument("--view-every", type=int, default=1,
                   help="record / serve the scene every this many steps (events and V always)")
    p.add_argument("--sensing-disks", action="store_true", help="also show each robot's sensing disk")


def _observers(args: argparse.Namespace, cfg: Any, stack: ExitStack) -> Any:
    if not (args.record or args.live):
        return None
    if not 0 <= args.view_run < cfg.run.runs:
        raise ConfigError(f"--view-run {args.view_run}: the run has runs 0..{cfg.run.runs - 1}")
    obs, view = [], dict(run=args.view_run, every=args.view_every, sensing_disks=args.sensing_disks)
    if args.record:
        from orchestrator.view.record import McapRecorder

        obs.append(stack.enter_context(McapRecorder(args.record, cfg, **view)))
    if args.live:
        obs.append(serve_live(stack, cfg, args.port, args.wait, speed=args.speed or None, **view))
    if len(obs) == 1:
        return obs[0]

    def both(step: int, state: Any) -> None:
        for o in obs:
            o(step, state)

    return both


def cmd_sim(args: argparse.Namespace) -> int:
    """`foresight sim`: one configuration in the batch simulator (optionally recorded or
    served live); prints its summary (--json: one JSON line)."""
    from orchestrator.sim.batch import simulate

    cfg = load_args_config(args)
    if args.density:
        cfg = at_constant_density(cfg, args.obstacles)
    over: dict[str, Any] = {"run__method": args.method or cfg.run.method}
    for key, val in (("run__robots", args.robots), ("obstacles__count", args.obstacles),
                     ("run__steps", args.steps), ("run__runs", args.runs), ("run__seed", args.seed)):
        if val is not None:
            over[key] = val
    cfg = cfg.replace(**over)
    update, close = progress_bar(f"sim {cfg.run.method}", not args.no_progress)
    done = 0
    total = cfg.run.runs * cfg.run.steps

    def tick(k: int) -> None:
        nonlocal done
        done += k * cfg.run.runs
        if done % max(1, total // 200) < cfg.run.runs or done == total:
            update(done, total)

    try:
        with ExitStack() as stack:
            res = simulate(cfg, progress=tick, observer=_observers(args, cfg, stack))
    finally:
        close()
    summary = {
        "method": cfg.run.method, "robots": cfg.run.robots, "obstacles": cfg.obstacles.count,
        "arena_radius": cfg.arena.radius, "steps": cfg.run.steps, "runs": cfg.run.runs, "seed": cfg.run.seed,
        "collisions_per_run": res.collisions.tolist(),
        "collisions_mean": float(res.collisions.mean()),
        "potential_V_mean": float(res.potential["V"].mean()),  # NaN with run.full_potential = false
        "potential_V_final": float(res.potential["V"][:, -1].mean()),
        "potential_V_sensed_mean": float(res.potential["V_sensed"].mean()),
        "seconds": round(res.seconds, 2),
        "ms_per_run_step": round(1e3 * res.seconds / (cfg.run.runs * cfg.run.steps), 4),
    }
    if args.record:
        summary["recording"] = str(args.record)
        summary["recording_mb"] = round(args.record.stat().st_size / 1e6, 2)
    if args.json:
        print(json.dumps(summary))
        return 0
    print(f"method {summary['method']}  n={summary['robots']} m={summary['obstacles']} "
          f"T={summary['steps']} runs={summary['runs']} seed={summary['seed']}"
          + (f"  (constant density: arena radius {cfg.arena.radius:g})" if cfg.density.robots else ""))
    print(f"collisions per run: {summary['collisions_per_run']}  (mean {summary['collisions_mean']:.2f})")
    if cfg.run.full_potential:
        print(f"potential V: time mean {summary['potential_V_mean']:.1f}, final {summary['potential_V_final']:.1f}")
    print(f"sensed potential V_sensed: time mean {summary['potential_V_sensed_mean']:.1f}")
    print(f"{summary['seconds']} s, {summary['ms_per_run_step']} ms per run-step")
    if args.record:
        print(f"recording: {summary['recording']} ({summary['recording_mb']} MB); "
              f"draw it with: foresight render {summary['recording']} --out run.mp4")
    return 0


def at_constant_density(cfg: Any, obstacles: int | None) -> Any:
    """`--density`: the configured setup ([density] if set, else arena.radius and
    obstacles.count at run.robots) becomes the density that -n scales from."""
    if obstacles is not None:
        raise ConfigError("--density derives the obstacle count from the number of robots: drop -m "
                          "(or set density.obstacles, the count at density.robots robots)")
    if cfg.density.robots:
        return cfg
    return cfg.replace(density__robots=cfg.run.robots, density__radius=cfg.arena.radius,
                       density__obstacles=cfg.obstacles.count)


def _workers(args: argparse.Namespace) -> int:
    workers = args.workers or min(2, os.cpu_count() or 1)
    if workers < 1:
        raise ForesightError(f"--workers {workers}: give at least 1")
    return workers


def cmd_experiment(args: argparse.Namespace) -> int:
    """Every experiment through the one protocol (run_experiment, then its result's write);
    beyond: each of its parts in turn, each under its own directory."""
    from orchestrator.sim.beyond import PARTS
    from orchestrator.sim.experiments import EXPERIMENTS, run_experiment

    out = args.out or Path("results") / (f"{args.name}-quick" if args.quick else args.name)
    if args.name == "beyond":
        names = args.parts.split(",") if args.parts else ["speed", "fig5", "delay", "ablation"]
        unknown = [p for p in names if p not in PARTS]
        if unknown:
            raise ConfigError(f"--parts: unknown {unknown}; known: {sorted(PARTS)}")
        todo = [(PARTS[p], out / p) for p in names]
    else:
        todo = [(EXPERIMENTS[args.name], out)]
    workers = _workers(args)
    cfg = load_args_config(args)
    size = dict(runs=args.runs, steps=args.steps, quick=args.quick)
    for exp, dest in todo:
        plan = exp.plan(cfg, **size)
        heading = f"{exp.name}: " if args.name == "beyond" else ""
        say(f"{heading}{plan.description}, seed {args.seed}, {workers} worker(s) -> {dest}")
        update, close = progress_bar(exp.name, not args.no_progress)
        try:
            res = run_experiment(exp, cfg, seed=args.seed, workers=workers, progress=update, **size)
        finally:
            close()
        files = res.write(dest)
        print(res.table())
        print(f"wall time {res.seconds:.1f} s; wrote " + ", ".join(str(p) for p in files.values()))
    return 0


def cmd_bench_scale(args: argparse.Namespace) -> int:
    """`foresight bench scale`: cost against n at constant density, as a markdown table
    (--world: the world process alone per tick)."""
    from orchestrator.sim.scale import bench_scale, bench_world, markdown

    if args.world:
        bench_world(robots=args.robots, ticks=args.ticks, full_potential=args.full_potential, timeout=args.timeout,
                    out=args.out)
        return 0
    rows = bench_scale(sizes=args.sizes, methods=args.methods, steps=args.steps, runs=args.runs, seed=args.seed,
                       timeout=args.timeout, full_potential=args.full_potential, out=args.out, say=say)
    print(markdown(rows), end="")
    print(f"load average (1, 5, 15 min) at the end: {os.getloadavg()}")
    return 0


def _add_bench_scale_args(p: argparse.ArgumentParser) -> None:
    from orchestrator.sim.scale import BENCH_METHODS, DEFAULT_SIZES

    p.add_argument("--sizes", type=int, nargs="+", default=list(DEFAULT_SIZES), help="swarm sizes n")
    p.add_argument("--methods", nargs="+", choices=list(BENCH_METHODS), default=["naive", "pred", "voro"],
                   help="the cell-list methods (safe and bound run on the all-pairs step: docs/beyond.md)")
    p.add_argument("--steps", "-T", type=int, default=200)
    p.add_argument("--runs", "-R", type=int, default=2)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--timeout", type=float, default=3600.0, help="seconds per (method, n) child")
    p.add_argument("--full-potential", action="store_true",
                   help="also sample the full-range potential V (every pair of robots: quadratic in n)")
    p.add_argument("--world", action="store_true",
                   help="instead: the world process's own cost per tick for N robots (python -m world.bench)")
    p.add_argument("--robots", type=int, nargs="+", default=[100, 250, 500, 1000], help="N for --world")
    p.add_argument("--ticks", type=int, default=200, help="ticks per N for --world")
    p.add_argument("--out", type=Path, help="write the rows and the machine as JSON here")


def cmd_calibrate(args: argparse.Namespace) -> int:
    """`foresight calibrate`: one stage of the fit of the open parameters; prints its table."""
    from orchestrator.sim.calibrate import calibrate

    update, close = progress_bar(f"calibrate stage {args.stage}", not args.no_progress)
    try:
        table, best = calibrate(args.stage, args.runs, args.steps, args.seed, _workers(args), args.out,
                                progress=update)
    finally:
        close()
    print(table)
    say(best)
    return 0


def cmd_bench_sim(args: argparse.Namespace) -> int:
    """`foresight bench sim`: ms per run-step per method (--full: the whole Fig. 5 protocol)."""
    from orchestrator.sim.bench import bench_sim

    bench_sim(runs=args.runs, steps=args.steps, full=args.full, workers=_workers(args), out=args.out,
              say=print)
    return 0


def add_commands(sub: Any, bench: Any) -> None:
    """Register sim, experiment, calibrate (on `sub`) and bench sim, bench scale (on `bench`)."""
    p = sub.add_parser("sim", help="run one configuration in the batch simulator and print its summary")
    p.add_argument("--method", choices=METHODS)
    p.add_argument("--robots", "-n", type=int)
    p.add_argument("--obstacles", "-m", type=int)
    p.add_argument("--steps", "-T", type=int)
    p.add_argument("--runs", "-R", type=int)
    p.add_argument("--seed", type=int)
    p.add_argument("--json", action="store_true", help="print the summary as one JSON line")
    p.add_argument("--density", action="store_true",
                   help="constant density: the arena radius and the obstacle count follow -n, at the density of "
                        "the configured setup (the paper's: 80 robots, radius 18, 3 obstacles); [density] in "
                        "--config / --set says the same")
    p.add_argument("--no-progress", action="store_true")
    _add_view_args(p)
    add_config_args(p)
    p.set_defaults(func=cmd_sim)

    p = sub.add_parser("experiment", help="reproduce one of the paper's experiments (Figs. 5-8); scale: "
                                          "collisions against n at constant density; beyond: docs/beyond.md")
    p.add_argument("name", choices=["fig5", "fig6", "fig7", "fig8", "sensitivity", "scale", "beyond"])
    p.add_argument("--parts", help="beyond only: comma-separated parts (speed, fig5, delay, ablation; "
                                   "default: all)")
    p.add_argument("--runs", "-R", type=int, help="runs per variant (default: the paper's; scale: at the largest n)")
    p.add_argument("--steps", "-T", type=int, help="steps per run (default: the paper's)")
    p.add_argument("--seed", type=int, default=2012)
    p.add_argument("--workers", "-j", type=int, help="worker processes (default: 2)")
    p.add_argument("--out", type=Path, help="output directory (default: results/<name>)")
    p.add_argument("--quick", action="store_true", help="a small size for a quick look")
    p.add_argument("--no-progress", action="store_true")
    add_config_args(p)
    p.set_defaults(func=cmd_experiment)

    p = sub.add_parser("calibrate", help="fit the paper's open parameters on the two baselines only")
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--steps", type=int, default=5000)
    p.add_argument("--seed", type=int, default=777, help="kept apart from the experiments' seed")
    p.add_argument("--workers", "-j", type=int, default=2)
    p.add_argument("--stage", type=int, choices=[1, 2, 3], default=3,
                   help="1: coarse step x radius grid; 2: the Voro=58 contour x boundary density; "
                        "3: the boundary density at the best point")
    p.add_argument("--out", type=Path, default=Path("results/calibration"))
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_calibrate)

    p = bench.add_parser("sim", help="ms per run-step per method; --full times the whole Fig. 5 protocol")
    p.add_argument("--steps", type=int, default=300, help="steps per timed batch")
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--full", action="store_true", help="also time the full Fig. 5 protocol (minutes)")
    p.add_argument("--workers", "-j", type=int, default=2)
    p.add_argument("--out", type=Path, help="write the results as JSON here")
    p.set_defaults(func=cmd_bench_sim)

    p = bench.add_parser("scale", help="µs per robot-step and peak memory against n at constant density; "
                                       "--world: the world process alone per tick")
    _add_bench_scale_args(p)
    p.set_defaults(func=cmd_bench_scale)

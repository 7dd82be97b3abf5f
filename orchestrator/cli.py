"""The `foresight` command line. Parsing and printing live here; the work lives elsewhere."""

from __future__ import annotations

import argparse
import json
import os
import sys
from contextlib import ExitStack
from pathlib import Path
from typing import Any

from core.params import METHODS, ConfigError, load_config, parse_set_items

__all__ = ["main"]


def _progress_bar(desc: str, enabled: bool):
    """A tqdm bar fed with (done, total); silent when disabled or not installed."""
    if not enabled:
        return lambda done, total: None, lambda: None
    from tqdm import tqdm

    bar = None

    def update(done: int, total: int) -> None:
        nonlocal bar
        if bar is None:
            bar = tqdm(total=total, desc=desc, unit="run-step", unit_scale=True, file=sys.stderr,
                       mininterval=0.5, smoothing=0.1)
        bar.update(done - bar.n)

    def close() -> None:
        if bar is not None:
            bar.close()

    return update, close


def _load(args) -> Any:
    from core.params import apply_overrides

    cfg = load_config(args.config)
    return apply_overrides(cfg, parse_set_items(args.set), source="--set")


def _add_config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", type=Path, help="TOML file with overrides of the calibrated defaults")
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                   help="override one parameter, e.g. --set robot.collision_radius=0.4 (repeatable)")


def _add_live_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--live", action="store_true",
                   help="serve the run over the Foxglove WebSocket protocol on ws://127.0.0.1:PORT")
    p.add_argument("--port", type=int, default=8765, help="live server port (0: any free port)")
    p.add_argument("--wait", type=float, default=0.0, metavar="SECONDS",
                   help="with --live: wait up to this long for a viewer to subscribe before the run starts")


def _add_view_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--record", type=Path, metavar="FILE.mcap", help="write a Foxglove recording (MCAP)")
    _add_live_args(p)
    p.add_argument("--speed", type=float, default=1.0,
                   help="live pacing, x real time with one step = 0.1 s (0: as fast as it runs)")
    p.add_argument("--view-run", type=int, default=0, help="which run index to record / serve")
    p.add_argument("--view-every", type=int, default=1,
                   help="record / serve the scene every this many steps (events and V always)")
    p.add_argument("--sensing-disks", action="store_true", help="also show each robot's sensing disk")


def _observers(args, cfg, stack):
    if not (args.record or args.live):
        return None
    if not 0 <= args.view_run < cfg.run.runs:
        raise ConfigError(f"--view-run {args.view_run}: the run has runs 0..{cfg.run.runs - 1}")
    obs, view = [], dict(run=args.view_run, every=args.view_every, sensing_disks=args.sensing_disks)
    if args.record:
        from .record import McapRecorder

        obs.append(stack.enter_context(McapRecorder(args.record, cfg, **view)))
    if args.live:
        obs.append(_serve_live(stack, cfg, args.port, args.wait, speed=args.speed or None, **view))
    if len(obs) == 1:
        return obs[0]

    def both(step, state):
        for o in obs:
            o(step, state)

    return both


def _serve_live(stack: ExitStack, cfg, port: int, wait: float, **view):
    """Start a LiveServer (closed with `stack`), say where on stderr, wait up to `wait` s for a viewer."""
    from .live import LiveServer

    live = stack.enter_context(LiveServer(cfg, port=port, **view))
    print(f"live view on {live.url} (Foxglove: Open connection > Foxglove WebSocket)", file=sys.stderr, flush=True)
    if wait and not live.wait_for_client(wait):
        print(f"no viewer after {wait:g} s; running anyway", file=sys.stderr, flush=True)
    return live


def cmd_sim(args) -> int:
    from .batch import simulate

    cfg = _load(args)
    over = {"run__method": args.method or cfg.run.method}
    for key, val in (("run__robots", args.robots), ("obstacles__count", args.obstacles),
                     ("run__steps", args.steps), ("run__runs", args.runs), ("run__seed", args.seed)):
        if val is not None:
            over[key] = val
    cfg = cfg.replace(**over)
    update, close = _progress_bar(f"sim {cfg.run.method}", not args.no_progress)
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
        "steps": cfg.run.steps, "runs": cfg.run.runs, "seed": cfg.run.seed,
        "collisions_per_run": res.collisions.tolist(),
        "collisions_mean": float(res.collisions.mean()),
        "potential_V_mean": float(res.potential["V"].mean()),
        "potential_V_final": float(res.potential["V"][:, -1].mean()),
        "seconds": round(res.seconds, 2),
        "ms_per_run_step": round(1e3 * res.seconds / (cfg.run.runs * cfg.run.steps), 4),
    }
    if args.record:
        summary["recording"] = str(args.record)
        summary["recording_mb"] = round(args.record.stat().st_size / 1e6, 2)
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"method {summary['method']}  n={summary['robots']} m={summary['obstacles']} "
              f"T={summary['steps']} runs={summary['runs']} seed={summary['seed']}")
        print(f"collisions per run: {summary['collisions_per_run']}  (mean {summary['collisions_mean']:.2f})")
        print(f"potential V: time mean {summary['potential_V_mean']:.1f}, final {summary['potential_V_final']:.1f}")
        print(f"{summary['seconds']} s, {summary['ms_per_run_step']} ms per run-step")
        if args.record:
            print(f"recording: {summary['recording']} ({summary['recording_mb']} MB); "
                  f"draw it with: foresight render {summary['recording']} --out run.mp4")
    return 0


def cmd_experiment(args) -> int:
    from .experiments import EXPERIMENTS, run_variants
    from .provenance import provenance
    from .report import markdown_table, summarize, write_report

    if args.name == "sensitivity":
        return _cmd_sensitivity(args)
    exp = EXPERIMENTS[args.name]
    runs = args.runs or (exp.quick_runs if args.quick else exp.runs)
    steps = args.steps or (exp.quick_steps if args.quick else exp.steps)
    workers = args.workers or min(2, os.cpu_count() or 1)
    cfg = _load(args)
    out = args.out or Path("results") / (f"{exp.name}-quick" if args.quick else exp.name)
    print(f"{exp.title}: {len(exp.variants)} variants x R={runs} x T={steps}, seed {args.seed}, "
          f"{workers} worker(s) -> {out}", file=sys.stderr)
    prov = provenance(workers=workers)  # before the work: records the code that ran
    update, close = _progress_bar(exp.name, not args.no_progress)
    try:
        res = run_variants(exp.variants, cfg, runs, steps, args.seed, workers, progress=update)
    finally:
        close()
    res.experiment = exp
    files = write_report(res, out, exp.name, prov)
    print(markdown_table(summarize(res)))
    print(f"wall time {res.seconds:.1f} s; wrote " + ", ".join(str(p) for p in files.values()))
    return 0


def _cmd_sensitivity(args) -> int:
    from .sensitivity import run_sensitivity

    runs, steps = args.runs or (2 if args.quick else 10), args.steps or (100 if args.quick else 5000)
    workers = args.workers or min(2, os.cpu_count() or 1)
    out = args.out or Path("results") / "sensitivity"
    update, close = _progress_bar("sensitivity", not args.no_progress)
    try:
        print(run_sensitivity(_load(args), runs, steps, args.seed, workers, out, progress=update))
    finally:
        close()
    return 0


def cmd_render(args) -> int:
    from .render import render, snapshot

    try:
        if args.source.is_dir() and not any(args.source.glob("*.mcap")):
            from .replay import record_run  # a fleet run directory: replay it into a recording first

            record_run(args.source, args.source / "recording.mcap")
        if args.out.suffix.lower() == ".png":
            step = snapshot(args.source, args.out, step=args.stop, dpi=args.dpi)
            print(f"wrote {args.out}: step {step}")
            return 0
        update, close = _progress_bar("render", not args.no_progress)
        try:
            st = render(args.source, args.out, fps=args.fps, every=args.every, dpi=args.dpi,
                        start=args.start, stop=args.stop, progress=update)
        finally:
            close()
    except (FileNotFoundError, ValueError) as e:
        print(f"foresight render: {e}", file=sys.stderr)
        return 2
    print(f"wrote {args.out}: {st.frames} frames, {st.width}x{st.height}, {st.seconds:.1f} s ({st.fps:.0f} frames/s)")
    return 0


def cmd_bench(args) -> int:
    if args.what == "fleet":
        from .bench_fleet import bench_fleet

        return bench_fleet(args)
    from .bench import bench_sim

    return bench_sim(args)


def cmd_calibrate(args) -> int:
    from .calibrate import calibrate

    return calibrate(args)


def cmd_launch(args) -> int:
    from .launch import cmd_launch as run_launch

    if args.record and not args.run_id:  # the recording is replayed from the run directory
        import secrets
        import time

        args.run_id = f"{time.strftime('%Y%m%d-%H%M%S')}-{args.method or 'run'}-{secrets.token_hex(2)}"
    with ExitStack() as stack:
        # the fleet's clock rules: no pacing (the view drops frames it cannot show in time)
        live = (lambda cfg: _serve_live(stack, cfg, args.port, args.wait, speed=None,
                                        sensing_disks=args.sensing_disks)) if args.live else None
        code = run_launch(args, live=live)
    if code == 0 and args.record:
        from .replay import record_run

        path = record_run(Path(args.out) / args.run_id, args.record, sensing_disks=args.sensing_disks)
        print(f"recording: {path} ({path.stat().st_size / 1e6:.2f} MB), replayed from {Path(args.out) / args.run_id}",
              file=sys.stderr)
    return code


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="foresight",
        description="Robot swarms that avoid moving obstacles by predicting their traces (Lim & Jung): "
                    "batch reproduction of the paper and a distributed runtime over Zenoh.")
    sub = ap.add_subparsers(dest="cmd", required=True)

    p = sub.add_parser("sim", help="run one configuration in the batch simulator and print its summary")
    p.add_argument("--method", choices=METHODS)
    p.add_argument("--robots", "-n", type=int)
    p.add_argument("--obstacles", "-m", type=int)
    p.add_argument("--steps", "-T", type=int)
    p.add_argument("--runs", "-R", type=int)
    p.add_argument("--seed", type=int)
    p.add_argument("--json", action="store_true", help="print the summary as one JSON line")
    p.add_argument("--no-progress", action="store_true")
    _add_view_args(p)
    _add_config_args(p)
    p.set_defaults(func=cmd_sim)

    p = sub.add_parser("render", help="draw a recording as an animation (.mp4, .gif) or one frame (.png)")
    p.add_argument("source", type=Path,
                   help="FILE.mcap written by --record, or a run directory (of foresight launch, or holding a .mcap)")
    p.add_argument("--out", "-o", type=Path, required=True, help="run.mp4, run.gif or frame.png")
    p.add_argument("--fps", type=float, default=30)
    p.add_argument("--every", type=int, default=1, help="one frame per this many recorded frames")
    p.add_argument("--dpi", type=int, default=100, help="pixels = 6.4 x dpi (100: 640 x 640)")
    p.add_argument("--start", type=int, default=0, help="first step")
    p.add_argument("--stop", type=int, help="last step (for .png: the step shown; default the last)")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("experiment", help="reproduce one of the paper's experiments (Figs. 5-8)")
    p.add_argument("name", choices=["fig5", "fig6", "fig7", "fig8", "sensitivity"])
    p.add_argument("--runs", "-R", type=int, help="runs per variant (default: the paper's)")
    p.add_argument("--steps", "-T", type=int, help="steps per run (default: the paper's)")
    p.add_argument("--seed", type=int, default=2012)
    p.add_argument("--workers", "-j", type=int, help="worker processes (default: 2)")
    p.add_argument("--out", type=Path, help="output directory (default: results/<name>)")
    p.add_argument("--quick", action="store_true", help="a small size for a quick look")
    p.add_argument("--no-progress", action="store_true")
    _add_config_args(p)
    p.set_defaults(func=cmd_experiment)

    p = sub.add_parser("bench", help="performance benchmarks (sim: batch simulator; fleet: Zenoh fleet)")
    bench = p.add_subparsers(dest="what", required=True)
    p = bench.add_parser("sim", help="ms per run-step per method; --full times the whole Fig. 5 protocol")
    p.add_argument("--steps", type=int, default=300, help="steps per timed batch")
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--full", action="store_true", help="also time the full Fig. 5 protocol (minutes)")
    p.add_argument("--workers", "-j", type=int, default=2)
    p.add_argument("--out", type=Path, help="write the results as JSON here")
    p.set_defaults(func=cmd_bench)
    p = bench.add_parser("fleet", help="lockstep fleet ticks/s, latency, memory, start-up, against a bare barrier")
    from .bench_fleet import add_arguments as fleet_arguments

    fleet_arguments(p)
    p.set_defaults(func=cmd_bench)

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

    from .launch import build_parser as launch_parser

    p = sub.add_parser("launch", help="run a distributed fleet over Zenoh: router + world + N agent processes")
    launch_parser(p)
    p.add_argument("--record", type=Path, metavar="FILE.mcap",
                   help="after the run, write its Foxglove recording (replayed exactly from the run directory)")
    p.add_argument("--sensing-disks", action="store_true",
                   help="with --record / --live: also show each sensing disk")
    _add_live_args(p)
    p.set_defaults(func=cmd_launch)

    # `foresight agent|world ...` is exec'd as `python -m agent|world ...` by main(), not
    # imported: the orchestrator never imports the nodes (an import-linter contract).
    sub.add_parser("agent", help="one robot process (same as python -m agent)", add_help=False)
    sub.add_parser("world", help="the world process (same as python -m world)", add_help=False)
    sub.add_parser("attach", help="watch a fleet started elsewhere (e.g. compose) and write its run "
                                  "directory (same as python -m orchestrator.attach)", add_help=False)
    sub.add_parser("orchestrator", help="`foresight orchestrator launch|attach ...`: the same as "
                                        "`foresight launch|attach ...`", add_help=False)
    return ap


_ORCHESTRATOR_USAGE = "usage: foresight orchestrator {launch,attach} ..."


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "orchestrator":  # the orchestrator's two ways in, by their role's name
        if len(argv) < 2 or argv[1] not in ("launch", "attach"):
            print(f"{_ORCHESTRATOR_USAGE}\nforesight orchestrator: say launch (start a fleet here) "
                  "or attach (watch one started elsewhere)", file=sys.stderr)
            return 0 if argv[1:2] in (["-h"], ["--help"]) else 2
        argv = argv[1:]
    if argv and argv[0] in ("agent", "world"):  # hand the whole line to the node, --help included
        os.execv(sys.executable, [sys.executable, "-m", argv[0], *argv[1:]])
    if argv and argv[0] == "attach":
        os.execv(sys.executable, [sys.executable, "-m", "orchestrator.attach", *argv[1:]])
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as e:
        print(f"foresight: config error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("foresight: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

"""The `foresight` command line: the only place that parses arguments or prints results.

Each room has its commands in a module here (sim.py: the paper's science; fleet.py: the
distributed runtime; view.py: recordings); the work itself lives in orchestrator.sim,
orchestrator.fleet and orchestrator.view. Any error of Foresight's own (foresight.core.errors) ends
the command with one line on stderr and exit code 2 (a launch that could not finish: 1).
"""

from __future__ import annotations

import argparse
import os
import sys

from foresight.core.errors import ForesightError

from . import fleet, sim, view

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The `foresight` parser: every room's commands, and the node and attach entries that
    `main` hands on before parsing."""
    ap = argparse.ArgumentParser(
        prog="foresight",
        description="Robot swarms that avoid moving obstacles by predicting their traces (Lim & Jung): "
                    "batch reproduction of the paper and a distributed runtime over Zenoh.")
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("bench", help="performance benchmarks (sim: batch simulator; fleet: Zenoh fleet)")
    bench = p.add_subparsers(dest="what", required=True)
    sim.add_commands(sub, bench)
    fleet.add_commands(sub, bench)
    view.add_commands(sub)
    # `foresight agent|world ...` is exec'd as `python -m agent|world ...` by main(), not
    # imported: the orchestrator never imports the nodes (an import-linter contract).
    sub.add_parser("agent", help="one robot process (same as python -m agent)", add_help=False)
    sub.add_parser("world", help="the world process (same as python -m world)", add_help=False)
    sub.add_parser("attach", help="watch a fleet started elsewhere (e.g. compose) and write its run "
                                  "directory", add_help=False)
    sub.add_parser("orchestrator", help="`foresight orchestrator launch|attach ...`: the same as "
                                        "`foresight launch|attach ...`", add_help=False)
    return ap


_ORCHESTRATOR_USAGE = "usage: foresight orchestrator {launch,attach} ..."


def main(argv: list[str] | None = None) -> int:
    """Run one `foresight` command; its exit code (a ForesightError: one line on stderr, 2, or 1
    for a launch that could not finish; Ctrl-C: 130). `agent` and `world` exec the node instead."""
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
        return fleet.attach_main(argv[1:])
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except ForesightError as e:
        from orchestrator.fleet.supervise import LaunchError, LaunchOptionError

        print(f"foresight {args.cmd}: {e}", file=sys.stderr)
        return 1 if isinstance(e, LaunchError) and not isinstance(e, LaunchOptionError) else 2
    except KeyboardInterrupt:
        print("foresight: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

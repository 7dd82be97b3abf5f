"""A Zenoh router in a Python process: `python -m core.bus.router --listen tcp/127.0.0.1:PORT`.

Prints one line "READY <endpoint> <zid>" on stdout once it listens, then serves until
SIGTERM/SIGINT (or its parent dies). Multicast scouting is off; peers connect explicitly.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading

import zenoh

from .config import BusConfig
from .proc import die_with_parent, exit_now

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m core.bus.router", description=__doc__.split("\n")[0])
    ap.add_argument("--listen", action="append", required=True, metavar="ENDPOINT")
    ap.add_argument("--lease-ms", type=int, default=3000)
    args = ap.parse_args(argv)
    die_with_parent()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s router %(levelname)s %(message)s")
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    cfg = BusConfig(mode="router", listen=tuple(args.listen), lease_ms=args.lease_ms)
    try:
        session = zenoh.open(cfg.zenoh_config())
    except zenoh.ZError as e:
        print(f"router: cannot listen on {args.listen}: {e}", file=sys.stderr)
        return 2
    try:
        print(f"READY {args.listen[0]} {session.zid()}", flush=True)
        while not stop.wait(0.5):  # the wait is interrupted by the signal handler's set()
            pass
    finally:
        session.close()
    logging.info("router stopped")
    return 0


if __name__ == "__main__":
    exit_now(main())

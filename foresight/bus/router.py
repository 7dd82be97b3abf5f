"""A Zenoh router in a Python process: `python -m foresight.bus.router --listen tcp/127.0.0.1:PORT`.

Prints one line "READY <endpoint> <zid>" on stdout once it listens, then serves until
SIGTERM/SIGINT (or its parent dies). Its session's close is given STOP_GRACE s (ORPHAN_GRACE
once its parent is gone: foresight/bus/proc.py), then the process ends anyway: a close can
hang under churn. Multicast scouting is off; peers connect explicitly.

`--users FILE --acl-run RUN`: only the users of FILE (user:password lines, foresight/bus/auth.py)
may connect, and each may do only what its role may in run RUN (Zenoh's access control,
default deny). `--tls-ca/--tls-cert/--tls-key`: its tls/ endpoints need a client
certificate of the same CA (mutual TLS).

Several hosts, a router each (docs/deploy.md): `--connect ENDPOINT` links this router to
another (Zenoh retries a lost link for ever); `--id` fixes its Zenoh id, and with --users,
`--accept-zid` / `--connect-zid` name the run's routers that may connect to it (logging in
with `--auth-file`'s `router` credential) and those it connects to (foresight/bus/auth.py).
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading

import zenoh

from . import auth
from .config import BusConfig, BusConfigError
from .proc import STOP_GRACE, arm_deadline, die_with_parent, exit_now

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    """Run the router until SIGTERM/SIGINT; 0, or 2 with one line on stderr for a bad config."""
    ap = argparse.ArgumentParser(prog="python -m foresight.bus.router", description=__doc__.split("\n")[0])
    ap.add_argument("--listen", action="append", required=True, metavar="ENDPOINT")
    ap.add_argument("--lease-ms", type=int, default=3000)
    ap.add_argument("--users", metavar="FILE", help="the user dictionary (user:password lines): auth on")
    ap.add_argument("--acl-run", metavar="RUN", help="with --users: the run whose roles the access control enforces")
    ap.add_argument("--tls-ca", metavar="FILE")
    ap.add_argument("--tls-cert", metavar="FILE")
    ap.add_argument("--tls-key", metavar="FILE")
    ap.add_argument("--connect", action="append", default=[], metavar="ENDPOINT", help="another router of the run")
    ap.add_argument("--auth-file", metavar="FILE", help="log in to the routers of --connect with this credential")
    ap.add_argument("--id", metavar="HEX", help="this router's Zenoh id")
    ap.add_argument("--accept-zid", action="append", default=[], metavar="HEX",
                    help="with --users: a router of the run that may connect here (as user router)")
    ap.add_argument("--connect-zid", action="append", default=[], metavar="HEX",
                    help="with --users: the id of a router of --connect")
    args = ap.parse_args(argv)
    die_with_parent()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s router %(levelname)s %(message)s")
    stop = threading.Event()

    def on_stop(*_: object) -> None:
        arm_deadline(STOP_GRACE)  # session.close() below is a native call: no handler runs in it
        stop.set()

    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, on_stop)
    try:
        cfg = BusConfig(mode="router", listen=tuple(args.listen), connect=tuple(args.connect), lease_ms=args.lease_ms,
                        users_file=args.users, acl_run=args.acl_run, tls_ca=args.tls_ca, tls_cert=args.tls_cert,
                        tls_key=args.tls_key, auth_file=args.auth_file, auth_user=auth.ROUTER if args.auth_file else None,
                        zid=args.id, accept_zids=tuple(args.accept_zid), connect_zids=tuple(args.connect_zid))
        session = zenoh.open(cfg.zenoh_config())
    except BusConfigError as e:
        print(f"router: {e}", file=sys.stderr)
        return 2
    except zenoh.ZError as e:
        print(f"router: cannot listen on {args.listen}: {e}", file=sys.stderr)
        return 2
    try:
        acl = f" acl {args.acl_run} ({len(auth.read_credentials(args.users))} users)" if args.users else ""
        print(f"READY {args.listen[0]} {session.zid()}{acl}", flush=True)
        # Past the READY line nobody reads our stdout (a pipe that would fill up and block
        # us): it becomes our log, stderr, and Zenoh's own warnings (lost links, refused
        # logins) go there too (RUST_LOG sets more).
        os.dup2(2, 1)
        zenoh.init_log_from_env_or("warn")
        while not stop.wait(0.5):  # the wait is interrupted by the signal handler's set()
            pass
    finally:
        session.close()  # type: ignore[no-untyped-call]  # untyped in zenoh's stub
    logging.info("router stopped")
    return 0


if __name__ == "__main__":
    exit_now(main())

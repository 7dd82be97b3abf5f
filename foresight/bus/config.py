"""Zenoh session configuration: mode, explicit endpoints, multicast scouting always off.

`BusConfig.items()` is the pure description (tested without zenoh); `zenoh_config()` turns
it into a `zenoh.Config`. Every node of a run uses explicit endpoints on a known router
(or peers), never multicast: the default config would multicast to 224.0.0.224:7446.
"""

from __future__ import annotations

import argparse
import json
import re
from dataclasses import dataclass
from typing import Any, Literal, TypeVar

import zenoh

from foresight.core.errors import ForesightError
from foresight.core.nodeopts import NodeOptions, node_parser, options_from_args

from . import auth

__all__ = ["BusConfig", "BusConfigError", "add_bus_args", "bus_config_from_args", "parse_node_command", "tls_items"]

Mode = Literal["client", "peer", "router"]
T = TypeVar("T", bound=NodeOptions)
# a network endpoint, or a Unix socket (a node beside its router on one machine: docs/deploy.md)
_ENDPOINT = re.compile(r"(tcp|udp|quic|tls)/[^\s/:]+:\d{1,5}|unixsock-stream//[^\s#?]{1,100}")
_ZID = re.compile(r"[1-9a-f][0-9a-f]{0,31}")  # Zenoh refuses a leading 0


class BusConfigError(ForesightError, ValueError):
    """A session configuration that cannot work (bad endpoint, id, credential file)."""
    pass


@dataclass(frozen=True, kw_only=True)
class BusConfig:
    """mode: client (talks to the router(s) in `connect`), peer or router.

    listen / connect: endpoints like "tcp/127.0.0.1:7447" (port 0 = any, for listen).
    lease_ms: transport lease; a hung (SIGSTOPped) node is declared gone after about this
    long. Near 1 s risks false disconnects on a starved CPU; 2-3 s is safe here.
    connect_timeout_ms: how long opening a client waits for its router before failing.
    """

    mode: Mode = "client"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    lease_ms: int = 3000
    connect_timeout_ms: int = 10000
    # who we are (foresight/bus/auth.py): a file of user:password lines and which user of it
    # (None: its only one). The password is read from the file when the session opens.
    auth_file: str | None = None
    auth_user: str | None = None
    # a router's user dictionary and the run its access control is for (both or neither)
    users_file: str | None = None
    acl_run: str | None = None
    # TLS (foresight/bus/tls.py): the run's CA, and this node's certificate and private key
    tls_ca: str | None = None
    tls_cert: str | None = None
    tls_key: str | None = None
    # several routers (one per host): this router's Zenoh id, and the ids of the run's routers
    # that connect to it and that it connects to (the ACL's `router` role, foresight/bus/auth.py)
    zid: str | None = None
    accept_zids: tuple[str, ...] = ()
    connect_zids: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.mode not in ("client", "peer", "router"):
            raise BusConfigError(f"mode must be client, peer or router, got {self.mode!r}")
        for ep in (*self.connect, *self.listen):
            if not _ENDPOINT.fullmatch(ep):
                raise BusConfigError(f"endpoint must look like tcp/HOST:PORT, got {ep!r}")
        if self.mode == "client" and not self.connect:
            raise BusConfigError("a client needs at least one connect endpoint (no scouting)")
        if self.mode == "router" and not self.listen:
            raise BusConfigError("a router needs a listen endpoint")
        if self.lease_ms < 500:
            raise BusConfigError("lease_ms below 500 ms causes false disconnects")
        if (self.users_file is None) != (self.acl_run is None):
            raise BusConfigError("a router's --users needs --acl-run RUN (and the reverse): no auth without its ACL")
        if self.users_file is not None and self.mode != "router":
            raise BusConfigError("--users (a user dictionary) is a router's")
        for z in (*([self.zid] if self.zid is not None else []), *self.accept_zids, *self.connect_zids):
            if not _ZID.fullmatch(z):
                raise BusConfigError(f"a Zenoh id is 1-32 lower-case hex digits, the first not 0; got {z!r}")
        tls = (self.tls_ca, self.tls_cert, self.tls_key)
        if any(tls) and not all(tls):
            raise BusConfigError("TLS needs all three of --tls-ca, --tls-cert and --tls-key")
        if any(ep.startswith("tls/") for ep in (*self.connect, *self.listen)) and not all(tls):
            raise BusConfigError("a tls/ endpoint needs --tls-ca, --tls-cert and --tls-key")

    def items(self) -> dict[str, Any]:
        """Config path -> value, as inserted into the zenoh config (JSON5 values)."""
        out: dict[str, Any] = {
            "mode": self.mode,
            "scouting/multicast/enabled": False,
            "transport/link/tx/lease": self.lease_ms,
        }
        if self.connect:
            out["connect/endpoints"] = list(self.connect)
            if self.mode != "router":  # a router's: Zenoh's default, wait for its peers and retry for ever
                out["connect/timeout_ms"] = self.connect_timeout_ms
        if self.listen:
            out["listen/endpoints"] = list(self.listen)
        if self.zid is not None:
            out["id"] = self.zid
        try:
            if self.auth_file is not None:
                out.update(auth.client_items(auth.pick(self.auth_file, self.auth_user)))
            if self.users_file is not None and self.acl_run is not None:
                out.update(auth.router_items(self.acl_run, self.users_file, tls=self.tls_ca is not None,
                                             accept_zids=self.accept_zids, connect_zids=self.connect_zids))
        except auth.AuthError as e:
            raise BusConfigError(str(e)) from None
        if self.tls_ca is not None and self.tls_cert is not None and self.tls_key is not None:
            out.update(tls_items(self.mode, self.tls_ca, self.tls_cert, self.tls_key))
        return out

    def describe(self) -> str:
        """For a log line or an error: mode, endpoints and user, never a password."""
        who = f" as {self.auth_user or 'the user of ' + str(self.auth_file)}" if self.auth_file else ""
        return f"{self.mode} {', '.join(self.connect or self.listen)}{who}"

    def zenoh_config(self) -> zenoh.Config:
        """`items()` as a zenoh.Config (raises BusConfigError as items() does)."""
        cfg = zenoh.Config()
        for path, value in self.items().items():
            cfg.insert_json5(path, json.dumps(value))
        return cfg

    def to_args(self) -> list[str]:
        """Command-line flags that rebuild this config in a child (see `add_bus_args`)."""
        args = ["--mode", self.mode, "--lease-ms", str(self.lease_ms)]
        for ep in self.connect:
            args += ["--connect", ep]
        for ep in self.listen:
            args += ["--listen", ep]
        for flag, value in (("--auth-file", self.auth_file), ("--auth-user", self.auth_user),
                            ("--users", self.users_file), ("--acl-run", self.acl_run), ("--tls-ca", self.tls_ca),
                            ("--tls-cert", self.tls_cert), ("--tls-key", self.tls_key)):
            if value is not None:
                args += [flag, value]  # file paths and a user name: never a secret itself
        return args


def tls_items(mode: str, ca: str, cert: str, key: str) -> dict[str, Any]:
    """TLS on every tls/ link, mutual: the router proves itself to the nodes and each node to
    the router with a certificate of the run's CA (foresight/bus/tls.py makes them)."""
    side = "listen" if mode == "router" else "connect"
    return {"transport/link/tls/root_ca_certificate": ca,
            f"transport/link/tls/{side}_certificate": cert,
            f"transport/link/tls/{side}_private_key": key,
            "transport/link/tls/enable_mtls": True}


def add_bus_args(parser: argparse.ArgumentParser) -> None:
    """The flags every node takes: --mode, --connect (repeatable), --listen, --lease-ms."""
    parser.add_argument("--mode", choices=["client", "peer", "router"], default=BusConfig.mode)
    parser.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                        help="e.g. tcp/127.0.0.1:7447 (repeatable)")
    parser.add_argument("--listen", action="append", default=[], metavar="ENDPOINT")
    parser.add_argument("--lease-ms", type=int, default=BusConfig.lease_ms)
    parser.add_argument("--auth-file", metavar="FILE",
                        help="log in with the user:password in FILE (mode 0600; never the password itself on a command line)")
    parser.add_argument("--auth-user", metavar="USER", help="which user of --auth-file (default: its only one)")
    parser.add_argument("--tls-ca", metavar="FILE", help="the run's CA certificate (tls/ endpoints)")
    parser.add_argument("--tls-cert", metavar="FILE", help="this node's certificate, signed by --tls-ca")
    parser.add_argument("--tls-key", metavar="FILE", help="this node's private key")


def parse_node_command(options_cls: type[T], prog: str, description: str,
                       argv: list[str] | None) -> tuple[T, BusConfig]:
    """A node's command line: (its options, a foresight.core.nodeopts dataclass; its BusConfig).
    A bad option raises NodeOptionsError or BusConfigError; a bad flag exits 2 in one line."""
    ap = node_parser(options_cls, prog, description)
    add_bus_args(ap)
    ns = ap.parse_args(argv)
    return options_from_args(options_cls, ns), bus_config_from_args(ns)


def bus_config_from_args(args: argparse.Namespace) -> BusConfig:
    """The BusConfig of the flags `add_bus_args` defines."""
    return BusConfig(mode=args.mode, connect=tuple(args.connect), listen=tuple(args.listen),
                     lease_ms=args.lease_ms, auth_file=args.auth_file, auth_user=args.auth_user,
                     tls_ca=args.tls_ca, tls_cert=args.tls_cert, tls_key=args.tls_key)

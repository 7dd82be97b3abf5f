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

from core.errors import ForesightError
from core.nodeopts import NodeOptions, node_parser, options_from_args

__all__ = ["BusConfig", "BusConfigError", "add_bus_args", "bus_config_from_args", "parse_node_command"]

Mode = Literal["client", "peer", "router"]
T = TypeVar("T", bound=NodeOptions)
_ENDPOINT = re.compile(r"(tcp|udp|quic|tls)/[^\s/:]+:\d{1,5}")


class BusConfigError(ForesightError, ValueError):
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

    def items(self) -> dict[str, Any]:
        """Config path -> value, as inserted into the zenoh config (JSON5 values)."""
        out: dict[str, Any] = {
            "mode": self.mode,
            "scouting/multicast/enabled": False,
            "transport/link/tx/lease": self.lease_ms,
        }
        if self.connect:
            out["connect/endpoints"] = list(self.connect)
            out["connect/timeout_ms"] = self.connect_timeout_ms
        if self.listen:
            out["listen/endpoints"] = list(self.listen)
        return out

    def zenoh_config(self) -> zenoh.Config:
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
        return args


def add_bus_args(parser: argparse.ArgumentParser) -> None:
    """The flags every node takes: --mode, --connect (repeatable), --listen, --lease-ms."""
    parser.add_argument("--mode", choices=["client", "peer", "router"], default=BusConfig.mode)
    parser.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                        help="e.g. tcp/127.0.0.1:7447 (repeatable)")
    parser.add_argument("--listen", action="append", default=[], metavar="ENDPOINT")
    parser.add_argument("--lease-ms", type=int, default=BusConfig.lease_ms)


def parse_node_command(options_cls: type[T], prog: str, description: str,
                       argv: list[str] | None) -> tuple[T, BusConfig]:
    """A node's command line: (its options, a core.nodeopts dataclass; its BusConfig).
    A bad option raises NodeOptionsError or BusConfigError; a bad flag exits 2 in one line."""
    ap = node_parser(options_cls, prog, description)
    add_bus_args(ap)
    ns = ap.parse_args(argv)
    return options_from_args(options_cls, ns), bus_config_from_args(ns)


def bus_config_from_args(args: argparse.Namespace) -> BusConfig:
    return BusConfig(mode=args.mode, connect=tuple(args.connect), listen=tuple(args.listen),
                     lease_ms=args.lease_ms)

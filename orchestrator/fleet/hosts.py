"""Several hosts: where a launch runs each node, and the router each host gets.

A `Host` is one machine of the fleet, or an emulated one: with `netns`, its processes are
started under `ip netns exec NETNS` (a network namespace: tests/integration/test_hosts.py).
With `LaunchOptions.hosts` the launcher starts one router per host, listening on the host's
address; every other host's router connects to the first one's (a star, the world's host in
the middle: cutting one agent host's link leaves the others connected). The world runs on
the first host, agent i on host 1 + i mod (k - 1) (the first host too when k = 1), a
replacement on the host of the robot it replaces; every node is a client of its own host's
router. The launcher itself runs beside the world, on the first host, and reaches that
host's router over a Unix socket (a file: no network address of its own is needed).

With auth on, the routers log in to each other as the `router` role, and each router's ACL
knows the others by the Zenoh ids made here for the run (foresight/bus/auth.py). Without hosts,
`Placement().single(endpoint)` is the one-router launch of before: every `host` below is then None.
"""

from __future__ import annotations

import contextlib
import re
import secrets
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from foresight.bus import auth
from foresight.bus.spawn import SpawnerClient
from foresight.core.nodeopts import options_to_data
from foresight.rundir import RunDir

from .supervise import Fleet, LaunchError, LaunchOptionError, read_line

__all__ = ["Host", "Placement", "node_args", "start_agent"]

_NAME = re.compile(r"[a-z0-9][a-z0-9-]{0,31}")


@dataclass(frozen=True, kw_only=True)
class Host:
    """name: what logs and node names call it. address: where its router listens, reachable
    from the other hosts. netns: run its processes in this network namespace. port: its
    router's port (each host has its own port space)."""

    name: str
    address: str
    netns: str | None = None
    port: int = 7447

    def __post_init__(self) -> None:
        if not _NAME.fullmatch(self.name):
            raise LaunchOptionError(f"host name {self.name!r}: 1-32 of a-z, 0-9 and -")
        if not self.address or any(c in self.address for c in " /"):
            raise LaunchOptionError(f"host {self.name}: address {self.address!r} is no host address")
        if not 0 < self.port < 65536:
            raise LaunchOptionError(f"host {self.name}: port {self.port} out of range")
        if self.netns is not None and not _NAME.fullmatch(self.netns):
            raise LaunchOptionError(f"host {self.name}: netns {self.netns!r}: 1-32 of a-z, 0-9 and -")

    def command(self, argv: list[str]) -> list[str]:
        """The command line that runs argv on this host (`ip netns exec` execs argv: same pid)."""
        return ["ip", "netns", "exec", self.netns, *argv] if self.netns else list(argv)

    def endpoint(self, scheme: str = "tcp") -> str:
        """Its router's endpoint, e.g. tcp/10.0.0.2:7447."""
        return f"{scheme}/{self.address}:{self.port}"


@dataclass
class Placement:
    """Which host runs what, and the router endpoint a node on that host connects to."""

    hosts: tuple[Host, ...] = ()
    endpoints: dict[str | None, str] = field(default_factory=dict)  # host name (None: single) -> its router
    local: str = ""  # the launcher's own endpoint
    robots: dict[int, Host | None] = field(default_factory=dict)  # robot id -> its host
    socket: Path | None = None

    def single(self, endpoint: str) -> Placement:
        """One router (ours or someone else's) for every node, here."""
        self.endpoints, self.local = {None: endpoint}, endpoint
        return self

    @property
    def world(self) -> Host | None:
        """The world's host: the first (None: a single host)."""
        return self.hosts[0] if self.hosts else None

    def agent(self, rid: int, like: int | None = None) -> Host | None:
        """Robot rid's host (like: a lost robot it replaces, on whose host it runs)."""
        if rid not in self.robots:
            k = len(self.hosts)
            self.robots[rid] = (self.robots.get(like) if like is not None
                                else None if k == 0 else self.hosts[0] if k == 1 else self.hosts[1 + rid % (k - 1)])
        return self.robots[rid]

    def endpoint(self, host: Host | None) -> str:
        """The router endpoint of `host` (None: the single one)."""
        return self.endpoints[host.name if host is not None else None]

    def describe(self) -> str | dict[str, str]:
        """For the summary: the router endpoint, or host -> its router's."""
        return self.local if not self.hosts else {h.name: self.endpoints[h.name] for h in self.hosts}

    # -- starting the routers --------------------------------------------------------
    def start(self, fleet: Fleet, hosts: tuple[Host, ...], access: Any, timeout: float = 60.0) -> Placement:
        """A router on every host, the first one first (the others connect to it); each
        named router-<host>. Returns once every one has printed READY."""
        if len({h.name for h in hosts}) != len(hosts):
            raise LaunchOptionError("host names must differ")
        zids = {h.name: f"{secrets.randbits(63) | 1 << 63:x}" for h in hosts}  # 16 hex digits, no leading 0
        hub = hosts[0]
        sock = Path(tempfile.mkdtemp(prefix="fs-")) / "router.sock"  # short: a Unix socket path is <= 107 bytes
        self.hosts, self.socket, self.local = hosts, sock, f"unixsock-stream/{sock}"
        self.endpoints = {h.name: h.endpoint(access.scheme) for h in hosts}
        for h in hosts:
            args = ["--listen", h.endpoint(access.scheme), "--id", zids[h.name], "--lease-ms", str(fleet.lease_ms),
                    *access.router_args()]
            if h is hub:
                args += ["--listen", self.local]
            else:
                args += ["--connect", hub.endpoint(access.scheme)]
            if access.secrets is not None:
                if h is hub:
                    args += [x for o in hosts if o is not hub for x in ("--accept-zid", zids[o.name])]
                else:
                    args += ["--connect-zid", zids[hub.name], "--auth-file", str(access.secrets.file(auth.ROUTER))]
            child = fleet.start(f"router-{h.name}", "foresight.bus.router", args, capture_stdout=True, host=h)
            line = read_line(child.direct, timeout)
            if not line.startswith("READY"):
                raise LaunchError(f"the router of host {h.name} did not start; see {child.log}")
        return self

    def close(self) -> None:
        """Remove the Unix socket's directory (the router is gone by then)."""
        if self.socket is not None:
            with contextlib.suppress(OSError):
                self.socket.unlink(missing_ok=True)
                self.socket.parent.rmdir()


# -- starting nodes ------------------------------------------------------------------
def node_args(access: Any, endpoint: str, run_dir: Path, name: str, user: str, opts: Any) -> list[str]:
    """The command line of node `name` (logging in as `user`): its bus flags and its
    options, as data in a file. Secrets travel as file paths only."""
    rd = RunDir(run_dir)
    return [*access.bus_config(endpoint, user).to_args(), "--options-json",
            str(rd.write_json(rd.options_file(name), options_to_data(opts)))]


def start_agent(fleet: Fleet, place: Placement, access: Any, spawners: dict[str | None, SpawnerClient],
                o: Any, name: str, rid: int, opts: Any, like: int | None = None) -> None:
    """Agent `name` as robot rid, on its host (like: the lost robot it replaces, on whose
    host it starts), forked from that host's zygote (started on first use) or exec'd."""
    host = place.agent(rid, like)
    args = node_args(access, place.endpoint(host), fleet.run_dir, name, auth.robot_user(rid), opts)
    if o.spawn == "exec":
        fleet.start(name, "agent", args, host=host)
        return
    key = host.name if host is not None else None
    if key not in spawners:
        spawners[key] = fleet.start_spawner(host=host, name="spawner" if host is None else f"spawner-{host.name}")
    fleet.fork_agents(spawners[key], [(name, args)])

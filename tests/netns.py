"""Emulated hosts for tests: network namespaces joined by a bridge, made and removed by the test.

`EmulatedHosts(k)` makes k namespaces (the hosts) and one more holding a bridge (the
switch); host i gets a veth pair, its end `eth0` at 10.77.N.i/24 inside the host, the other
end `p<i>` on the bridge. Addresses exist inside the namespaces only, and the root namespace
gets a blackhole route for the /24, so no test packet ever leaves the machine. `cut(i)` takes
host i's port on the switch down (a cable pulled), `mend(i)` brings it back. `remove()`
deletes every namespace (their interfaces go with them) and the route; the fixture calls it
whatever happened. Needs root and `ip netns`: `skip_unless_possible()` says why not.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

__all__ = ["EmulatedHosts", "skip_unless_possible"]


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30, check=check)


def skip_unless_possible() -> None:
    if os.geteuid() != 0:
        pytest.skip("emulated hosts need root (ip netns add)")
    if shutil.which("ip") is None:
        pytest.skip("emulated hosts need iproute2's `ip`")
    probe = f"fsprobe{os.getpid()}"
    out = _ip("netns", "add", probe, check=False)
    if out.returncode != 0:
        pytest.skip(f"`ip netns add` does not work here: {out.stderr.strip()}")
    _ip("netns", "del", probe, check=False)


class EmulatedHosts:
    def __init__(self, k: int = 3) -> None:
        tag = f"fs{os.getpid()}"
        self.net = f"10.77.{os.getpid() % 250}"
        self.subnet = f"{self.net}.0/24"
        self.switch = f"{tag}-br"
        self.names = [f"{tag}-h{i}" for i in range(1, k + 1)]
        self.made: list[str] = []
        self.routed = False

    def address(self, i: int) -> str:
        """Host i's address (1-based)."""
        return f"{self.net}.{i}"

    def create(self) -> EmulatedHosts:
        _ip("netns", "add", self.switch)
        self.made.append(self.switch)
        _ip("route", "replace", "blackhole", self.subnet)
        self.routed = True
        sw = ("-n", self.switch)
        _ip(*sw, "link", "set", "lo", "up")
        _ip(*sw, "link", "add", "br0", "type", "bridge")
        _ip(*sw, "link", "set", "br0", "up")
        for i, ns in enumerate(self.names, 1):
            _ip("netns", "add", ns)
            self.made.append(ns)
            _ip("-n", ns, "link", "set", "lo", "up")
            _ip("link", "add", "eth0", "netns", ns, "type", "veth", "peer", "name", f"p{i}", "netns", self.switch)
            _ip("-n", ns, "addr", "add", f"{self.address(i)}/24", "dev", "eth0")
            _ip("-n", ns, "link", "set", "eth0", "up")
            _ip(*sw, "link", "set", f"p{i}", "master", "br0")
            _ip(*sw, "link", "set", f"p{i}", "up")
        return self

    def cut(self, i: int) -> None:
        _ip("-n", self.switch, "link", "set", f"p{i}", "down")

    def mend(self, i: int) -> None:
        _ip("-n", self.switch, "link", "set", f"p{i}", "up")

    def inode(self, i: int) -> int:
        """The network namespace of host i, as /proc/<pid>/ns/net names it (its inode)."""
        return os.stat(f"/run/netns/{self.names[i - 1]}").st_ino

    @staticmethod
    def netns_of(pid: int) -> int:
        return os.stat(f"/proc/{pid}/ns/net").st_ino

    def remove(self) -> list[str]:
        """Delete everything made; returns what could not be deleted."""
        left = []
        for ns in reversed(self.made):
            if _ip("netns", "del", ns, check=False).returncode != 0 and Path(f"/run/netns/{ns}").exists():
                left.append(ns)
        self.made = []
        if self.routed:
            _ip("route", "del", "blackhole", self.subnet, check=False)
            self.routed = False
        return left

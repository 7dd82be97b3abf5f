"""No orphans: whatever a node is doing when its launcher dies, it is gone soon after (real
processes, the launcher SIGKILLed at an exact moment of start-up, found by events).

Before: a node inside a long native call (Zenoh's open, waiting on a router that never
answers) could not run its Python SIGTERM handler, so its death signal did nothing until the
call gave up (10 s), and the spawner gave its agents 5 s more; a child whose parent died
before it asked for the death signal relied on a check that must come after the request."""

import os
import selectors
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from foresight.bus.proc import ORPHAN_GRACE, PARENT_ENV
from tests.procs import lines, wait_gone

pytestmark = pytest.mark.timeout(180)

# s after the launcher's death: the orphans' grace and a margin for a loaded machine (before:
# 5 s for agents, 10 s for a world inside zenoh.open)
_GONE_WITHIN = ORPHAN_GRACE + 3.0  # the 5 s of the issue


def _run_pids(launcher: int) -> dict[int, str]:
    """pid -> command line of every process whose environment names `launcher` as its
    Foresight parent: its router, world, spawner, and the agents the spawner forked (a fork
    keeps the environment block of the exec)."""
    want = f"{PARENT_ENV}={launcher}".encode()
    out = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                if want in Path(f"/proc/{entry}/environ").read_bytes().split(b"\0"):
                    out[int(entry)] = Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                pass
    return out


def _owner(inode: str, pids) -> int | None:
    """Which of `pids` holds the socket `inode`."""
    for pid in pids:
        try:
            fds = os.listdir(f"/proc/{pid}/fd")
        except OSError:
            continue
        for fd in fds:
            try:
                if os.readlink(f"/proc/{pid}/fd/{fd}") == f"socket:[{inode}]":
                    return pid
            except OSError:
                pass
    return None


def _inode_of_port(port: int, remote: int) -> str | None:
    """The socket inode of the TCP connection from local `port` to local `remote` (/proc/net/tcp)."""
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        f = line.split()
        if int(f[1].split(":")[1], 16) == port and int(f[2].split(":")[1], 16) == remote:
            return f[9]
    return None


class _SilentRouter:
    """A TCP listener that takes every connection and never answers: a Zenoh client opening
    a session to it waits inside zenoh.open (a native call) for its handshake."""

    def __init__(self) -> None:
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.conns: list[socket.socket] = []

    def wait_connected(self, launcher: int, want, timeout: float) -> dict[int, str]:
        """Accept connections until the processes of the launcher's run that hold one (pid ->
        command line) satisfy want(them); returns them (also when the time is up)."""
        connected: dict[int, str] = {}
        deadline = time.monotonic() + timeout
        with selectors.DefaultSelector() as sel:
            sel.register(self.sock, selectors.EVENT_READ)
            while not want(connected) and (left := deadline - time.monotonic()) > 0:
                if not sel.select(left):
                    break
                conn, (_, peer_port) = self.sock.accept()
                self.conns.append(conn)
                inode = _inode_of_port(peer_port, self.port)
                run = _run_pids(launcher)
                if inode is not None and (pid := _owner(inode, run)) is not None:
                    connected[pid] = run[pid]
        return connected

    def close(self) -> None:
        for c in self.conns:
            c.close()
        self.sock.close()


def _kill(pids) -> None:
    for pid in pids:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def _is_world(cmd: str) -> bool:
    return " -m world " in cmd


_WAIT_FOR = {
    # the launcher dies while the world is inside zenoh.open (the spawner warming up, or not started)
    "world": lambda connected: any(_is_world(c) for c in connected.values()),
    # ... while every agent is (forked by the spawner, which must then end them itself)
    "agents": lambda connected: sum(" -m agent.spawner" in c for c in connected.values()) == _ROBOTS,
}
_ROBOTS = 3


@pytest.mark.parametrize("inside", sorted(_WAIT_FOR))
def test_nodes_inside_zenoh_open_are_gone_soon_after_the_launcher_is_killed(tmp_path, inside):
    router = _SilentRouter()
    p = subprocess.Popen([sys.executable, "-m", "orchestrator", "launch", "--router", f"tcp/127.0.0.1:{router.port}",
                          "--robots", str(_ROBOTS), "--obstacles", "1", "--steps", "100", "--method", "naive",
                          "--json", "--out", str(tmp_path)],
                         cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    pids: dict[int, str] = {}
    try:
        connected = router.wait_connected(p.pid, _WAIT_FOR[inside], 90)
        assert _WAIT_FOR[inside](connected), connected
        pids = _run_pids(p.pid)
        p.kill()
        p.wait(10)
        t0 = time.monotonic()
        left = wait_gone(list(pids), _GONE_WITHIN)
        assert left == [], f"{[pids[pid] for pid in left]} still alive {time.monotonic() - t0:.1f} s after the launcher"
    finally:
        _kill([p.pid, *pids])
        p.wait(10)
        router.close()


_CHILD = """
import signal, sys
sys.stdin.readline()  # EOF once our parent is dead (the test kills it meanwhile)
from foresight.bus.proc import die_with_parent
die_with_parent()  # must exit: the death signal it asks for would never come now
signal.pause()
"""

_PARENT = """
import os, subprocess, sys
env = dict(os.environ, {env}=str(os.getpid()))
child = subprocess.Popen([sys.executable, "-c", sys.argv[1]], env=env, stdin=subprocess.PIPE,
                         stdout=subprocess.DEVNULL, start_new_session=True)
print(child.pid, flush=True)
sys.stdin.readline()
"""


def test_a_child_whose_parent_died_before_it_asked_for_the_death_signal_exits_at_once(tmp_path):
    # the parent dies while the child is still starting (importing, in a real node); its
    # request then never fires (the parent it would watch is gone): the check after it must
    parent = subprocess.Popen([sys.executable, "-c", _PARENT.format(env=PARENT_ENV), _CHILD], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True)
    child = None
    try:
        child = int(next(lines(parent.stdout, 30)))
        parent.kill()
        parent.wait(10)
        # the child's stdin is the dead parent's pipe: its end closes with the parent, so the
        # child reads EOF and goes on to die_with_parent (an import of foresight.bus: seconds)
        assert wait_gone([child], 60) == []
    finally:
        if child is not None:
            _kill([child])
        parent.wait(10)
        parent.stdout.close()
        parent.stdin.close()

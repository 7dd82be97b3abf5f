"""Waiting for processes to be gone, by PID, and for their output, without sleeping: pidfd + select."""

from __future__ import annotations

import contextlib
import os
import select
import selectors
import signal
import subprocess
import time
from collections.abc import Sequence
from pathlib import Path


def _is_zombie(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True  # no such process
    return stat.rsplit(")", 1)[1].split()[0] in ("Z", "X")


def wait_gone(pids, timeout: float = 30.0) -> list[int]:
    """Wait until every pid has exited (a zombie counts as exited). Returns those still alive."""
    fds = {}
    for pid in pids:
        try:
            fds[os.pidfd_open(pid)] = pid
        except ProcessLookupError:
            pass  # already gone (and reaped)
    deadline = time.monotonic() + timeout
    try:
        while fds:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            ready, _, _ = select.select(list(fds), [], [], remaining)
            for fd in ready:
                os.close(fd)
                del fds[fd]
        return sorted(pid for pid in fds.values() if not _is_zombie(pid))
    finally:
        for fd in fds:
            with contextlib.suppress(OSError):
                os.close(fd)


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return not _is_zombie(pid)


def kill_and_restart(pid: int, log: Path, prefix: Sequence[str] = (), timeout: float = 60.0
                     ) -> tuple[subprocess.Popen, str]:
    """SIGKILL `pid` (and see it gone), then start its very command line again (under `prefix`,
    e.g. `ip netns exec NS`: the same host), stderr to `log`. Returns the new process, the
    test's own (end it with `end`), and its first line of output (a router's READY), or ""."""
    argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[:-1]
    os.kill(pid, signal.SIGKILL)
    assert wait_gone([pid], 10) == []
    with open(log, "wb") as err:
        p = subprocess.Popen([*prefix, *map(os.fsdecode, argv)], text=True, stdout=subprocess.PIPE, stderr=err,
                             stdin=subprocess.DEVNULL, start_new_session=True)
    return p, next(lines(p.stdout, timeout), "")


def end(p: subprocess.Popen | None, timeout: float = 15.0) -> None:
    """End a test's own process (from `kill_and_restart`) by PID, waited for, and close its pipe."""
    if p is not None:
        p.terminate()
        p.wait(timeout)
        p.stdout.close()


def lines(stream, timeout: float):
    """The lines of a child's text pipe until EOF or the deadline (event-driven reads, no sleeping)."""
    deadline = time.monotonic() + timeout
    with selectors.DefaultSelector() as sel:
        sel.register(stream, selectors.EVENT_READ)
        while (remaining := deadline - time.monotonic()) > 0:
            if not sel.select(remaining):
                return
            line = stream.readline()
            if not line:
                return
            yield line

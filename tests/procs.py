"""Waiting for processes to be gone, by PID, and for their output, without sleeping: pidfd + select."""

from __future__ import annotations

import contextlib
import os
import select
import selectors
import time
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

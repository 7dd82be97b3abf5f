"""`python -m agent.spawner`: start agents by forking one warm process (a zygote).

An agent spends about 1 s of CPU before it can join: importing numpy, numba and zenoh and
loading the compiled kernels from numba's cache. A fleet of 80 on 2 cores pays that 80
times (~40 s of wall clock) and holds 80 private copies of the same ~100 MiB. The spawner
pays it once, then forks each agent: the child shares the parent's pages copy-on-write
and goes straight to `agent.__main__.main(argv)`, its own process with its own Zenoh
session. No Zenoh session is ever open in the spawner (a fork after a session is open
hangs the child's session) and it never runs an event loop.

Protocol: JSON lines. In (stdin): ``{"spawn": NAME, "argv": [...], "log": PATH}``; end of
input ends every child and the spawner. Out (stdout): ``{"ready": PID}`` once warm, then
``{"spawned": NAME, "pid": PID}`` per child and ``{"exited": NAME, "pid": PID, "code": RC}``
when it ends (RC < 0: killed by signal -RC). SIGTERM / SIGINT: every child gets SIGTERM
(and SIGCONT, in case it is stopped), SIGKILL after a grace period (5 s; ORPHAN_GRACE once
the launcher is dead: nobody else is left to end them); all exits are reported, then the
spawner exits. Children ask the kernel for SIGTERM when the spawner dies (and have its
watchdog, foresight.bus.proc.die_with_parent), armed first thing after the fork: SIGTERM
and SIGINT are blocked across the fork, so one sent meanwhile waits for the child's own
default handlers instead of reaching the spawner's.
"""

from __future__ import annotations

import contextlib
import gc
import json
import os
import selectors
import signal
import sys
import time
import traceback

from foresight.bus.proc import ORPHAN_GRACE, PARENT_ENV, die_with_parent, exit_now

__all__ = ["main"]

_GRACE = 5.0
_STOPS = {signal.SIGTERM, signal.SIGINT}


def _warm() -> None:
    """Import everything an agent imports and load every controller's kernels."""
    import agent.__main__  # noqa: F401  (numpy, numba, zenoh, the agent)
    from foresight.core.params import FLEET_METHODS, Config

    from .robot import warm_up

    for method in FLEET_METHODS:
        warm_up(Config().replace(run__method=method))
    gc.collect()
    gc.freeze()  # the children's collector never touches (and so never copies) these pages


def _child(argv: list[str], log: str, parent: int) -> None:
    """In the forked child (SIGTERM and SIGINT blocked): become a normal agent process, never return."""
    code = 1
    try:
        for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGCHLD, signal.SIGPIPE):
            signal.signal(sig, signal.SIG_DFL)
        signal.set_wakeup_fd(-1)
        os.setsid()  # its own process group, like subprocess' start_new_session
        fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        os.closerange(3, 1 << 16)  # the spawner's pipes, pidfds and selector
        # no import, no wait since the fork: if the spawner died meanwhile, the check after
        # the death signal is armed sees it (and exits); later, the signal and the watchdog come
        os.environ[PARENT_ENV] = str(parent)
        die_with_parent()
        signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOPS)  # one sent since the fork ends us now
        from agent.__main__ import main as agent_main

        code = agent_main(argv)
    except SystemExit as e:  # argparse
        code = e.code if isinstance(e.code, int) else 2
    except BaseException:
        traceback.print_exc()
        code = 1
    finally:
        exit_now(code if isinstance(code, int) else 1)


class _Spawner:
    def __init__(self) -> None:
        self.sel = selectors.DefaultSelector()
        self.children: dict[int, tuple[str, int]] = {}  # pidfd -> (name, pid)
        self.deaf = False  # nobody reads our stdout any more
        self.parent = os.getppid()  # the launcher

    def orphaned(self) -> bool:
        """The launcher is gone (we have been handed to another parent)."""
        return os.getppid() != self.parent

    def say(self, **msg) -> None:
        if self.deaf:
            return
        try:
            sys.stdout.write(json.dumps(msg) + "\n")
            sys.stdout.flush()
        except OSError:  # the launcher is gone (a broken pipe): still end every child
            self.deaf = True

    def spawn(self, name: str, argv: list[str], log: str) -> None:
        sys.stdout.flush()
        sys.stderr.flush()
        me = os.getpid()
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, _STOPS)  # see the module docstring
        try:
            pid = os.fork()
            if pid == 0:
                _child(argv, log, me)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
        fd = os.pidfd_open(pid)
        self.children[fd] = (name, pid)
        self.sel.register(fd, selectors.EVENT_READ, "child")
        self.say(spawned=name, pid=pid)

    def reap(self, fd: int) -> None:
        name, pid = self.children.pop(fd)
        self.sel.unregister(fd)
        os.close(fd)
        _, status = os.waitpid(pid, 0)
        self.say(exited=name, pid=pid, code=os.waitstatus_to_exitcode(status))

    def end_all(self) -> None:
        """SIGTERM (and SIGCONT) every child; SIGKILL those left after _GRACE s, or after
        ORPHAN_GRACE s once the launcher is seen gone (nobody else is left to end them)."""
        with contextlib.suppress(KeyError, ValueError):
            self.sel.unregister(sys.stdin.fileno())  # no more jobs (and an EOF stays readable)
        for _, pid in self.children.values():
            for sig in (signal.SIGTERM, signal.SIGCONT):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, sig)
        t0 = time.monotonic()
        # the launcher's death closes our stdin before it hands us to a new parent: the
        # death signal that comes then wakes us up to shorten the grace
        while self.children and (left := t0 + (ORPHAN_GRACE if self.orphaned() else _GRACE) - time.monotonic()) > 0:
            for key, _ in self.sel.select(left):
                if key.data == "child":
                    self.reap(key.fd)
                elif key.data == "signal":
                    with contextlib.suppress(BlockingIOError):
                        os.read(key.fd, 1 << 12)
        for _, pid in self.children.values():
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        for fd in list(self.children):
            self.reap(fd)

    def serve(self) -> int:
        rd, wr = os.pipe()
        os.set_blocking(rd, False)
        os.set_blocking(wr, False)
        signal.set_wakeup_fd(wr)
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: None)  # the wakeup fd carries it to the selector
        self.sel.register(rd, selectors.EVENT_READ, "signal")
        self.sel.register(sys.stdin.fileno(), selectors.EVENT_READ, "stdin")
        buf = b""
        while True:
            for key, _ in self.sel.select():
                if key.data == "child":
                    self.reap(key.fd)
                elif key.data == "signal":
                    self.end_all()
                    return 0
                else:
                    chunk = os.read(key.fd, 1 << 16)
                    if not chunk:  # our parent closed the pipe: the fleet is over
                        self.end_all()
                        return 0
                    buf += chunk
                    *lines, buf = buf.split(b"\n")
                    for line in lines:
                        if line.strip():
                            self.command(line)

    def command(self, line: bytes) -> None:
        try:
            cmd = json.loads(line)
            self.spawn(str(cmd["spawn"]), [str(a) for a in cmd["argv"]], str(cmd["log"]))
        except (ValueError, KeyError, TypeError, OSError) as e:
            self.say(error=f"{type(e).__name__}: {e}", line=line.decode(errors="replace")[:200])


def main() -> int:
    """The zygote: warm up, say ready, then fork agents on request until stdin ends."""
    # no watchdog thread (a fork copies only the thread that forks): end_all is ours, and
    # this process never blocks where its loop cannot see the death signal
    die_with_parent(grace=0)
    _warm()
    sp = _Spawner()
    sp.say(ready=os.getpid())
    return sp.serve()


if __name__ == "__main__":
    exit_now(main())

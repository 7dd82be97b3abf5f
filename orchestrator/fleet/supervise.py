"""Process supervision for a launch: start children (router, world, zygote, agents) so that
every one is recorded by PID, and end them all, whatever way the launcher stops.

Children are started with `subprocess` (fork + exec in C: nothing of ours runs in the child
before exec, so no Zenoh session is ever forked) from the main thread (the death signal
comes when the *thread* that forked a child exits: `Fleet.start` refuses any other), each in
its own process group; each child asks the kernel to be killed when its parent dies
(PR_SET_PDEATHSIG) and is gone within ORPHAN_GRACE s of it (foresight.bus.proc).
`Fleet.end_all` ends every child by PID: SIGTERM, then SIGKILL after a grace period.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import selectors
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from foresight.bus.proc import PARENT_ENV
from foresight.bus.spawn import ForkedProcess, SpawnerClient, SpawnerError
from foresight.core.errors import ForesightError
from foresight.rundir import RunDir

__all__ = ["INTERRUPTS", "Child", "Fleet", "LaunchError", "LaunchOptionError", "Process", "free_port", "read_line", "wait_exited",
           "watch_exit"]

class LaunchError(ForesightError, RuntimeError):
    """A launch that cannot start or could not finish (the command exits 1)."""


class LaunchOptionError(LaunchError, ValueError):
    """An option that cannot work, found before anything starts (the command exits 2)."""


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on `host` now (it may be taken again before the caller uses it)."""
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


class Process(Protocol):
    """What the launcher needs of a child, whether Popen (started here) or ForkedProcess
    (forked by the spawner): its pid, its exit code once known, and a way to wait."""

    pid: int
    returncode: int | None

    def poll(self) -> int | None:
        """Its exit code once known, else None."""
        ...

    def wait(self, timeout: float | None = None) -> int | None:
        """Its exit code once it ends; raises subprocess.TimeoutExpired after `timeout` s."""
        ...


@dataclass
class Child:
    """A started child process: its name, its Popen (or ForkedProcess) and its log file."""

    name: str
    popen: subprocess.Popen[bytes] | ForkedProcess
    log: Path

    @property
    def pid(self) -> int:
        """Its process id."""
        return self.popen.pid

    @property
    def direct(self) -> subprocess.Popen[bytes]:
        """The Popen of a child this launcher started itself (not one the spawner forked)."""
        if not isinstance(self.popen, subprocess.Popen):
            raise TypeError(f"{self.name} was forked by the spawner: it has no pipes of its own")
        return self.popen

    @property
    def alive(self) -> bool:
        """Still running (and, if forked, not reported gone)."""
        return self.popen.poll() is None and not getattr(self.popen, "gone", False)


# Every node: one BLAS / OpenMP thread (a robot's arrays are tiny; 80 idle thread pools
# on 2 cores only cost memory and wake-ups).
_NODE_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


class Fleet:
    """Owns child processes; `with Fleet(dir) as f:` ends them all on exit (by PID)."""

    def __init__(self, run_dir: Path, python: str = sys.executable, lease_ms: int = 3000) -> None:
        self.rd = RunDir(run_dir)  # absolute paths: children may start elsewhere
        self.run_dir = self.rd.path
        self.python = python
        self.lease_ms = lease_ms
        self.children: list[Child] = []
        self.rd.logs.mkdir(parents=True, exist_ok=True)

    def __enter__(self) -> Fleet:
        return self

    def __exit__(self, *exc: object) -> None:
        self.end_all()

    def start(self, name: str, module: str, args: list[str], capture_stdout: bool = False,
              pipe_stdin: bool = False, host: Any = None) -> Child:
        """`python -m module args` as child `name`; on `host` (an orchestrator.fleet.hosts.Host:
        its `command(argv)` says how, e.g. under `ip netns exec`), or here. From the main
        thread only (LaunchError otherwise): a child's death signal fires when the thread
        that forked it exits."""
        if threading.current_thread() is not threading.main_thread():
            raise LaunchError(f"cannot start {name} from thread {threading.current_thread().name}: children are "
                              "started from the main thread (they die with the thread that forks them)")
        log = self.log_path(name)
        env = dict(os.environ)
        env[PARENT_ENV] = str(os.getpid())
        env.setdefault("PYTHONUNBUFFERED", "1")
        for k, v in _NODE_ENV.items():
            env.setdefault(k, v)
        with INTERRUPTS.deferred(), self.rd.open_log(name) as fh:  # started => recorded
            argv = [self.python, "-m", module, *args]
            p = subprocess.Popen(host.command(argv) if host is not None else argv,
                                 stdin=subprocess.PIPE if pipe_stdin else subprocess.DEVNULL,
                                 stdout=subprocess.PIPE if capture_stdout else fh, stderr=fh,
                                 env=env, start_new_session=True)
            child = Child(name, p, log)
            self.children.append(child)
        return child

    def log_path(self, name: str) -> Path:
        """logs/<name>.log of the run directory."""
        return self.rd.log_file(name)

    def start_spawner(self, timeout: float = 120.0, host: Any = None, name: str = "spawner") -> SpawnerClient:
        """The agents' zygote (agent/spawner.py), ready to fork agents (on `host`: see `start`)."""
        child = self.start(name, "agent.spawner", [], capture_stdout=True, pipe_stdin=True, host=host)
        try:
            return SpawnerClient(child.direct, timeout)
        except SpawnerError as e:
            raise LaunchError(f"{e}; see {child.log}") from None

    def fork_agents(self, spawner: SpawnerClient, jobs: list[tuple[str, list[str]]]) -> list[Child]:
        """Fork agents (name, argv) from the spawner; recorded like any child."""
        with INTERRUPTS.deferred():  # forked => recorded
            try:
                procs = spawner.spawn([(n, a, str(self.log_path(n))) for n, a in jobs])
            except SpawnerError as e:
                raise LaunchError(str(e)) from None
            out = [Child(n, procs[n], self.log_path(n)) for n, _ in jobs]
            self.children.extend(out)
        return out

    def start_router(self, host: str = "127.0.0.1", timeout: float = 30.0, attempts: int = 3,
                     scheme: str = "tcp", extra: list[str] | None = None) -> str:
        """A Python router on a free port; returns its endpoint once it prints READY.
        scheme: tcp or tls; extra: more router flags (its users and ACL, its certificate)."""
        for _ in range(attempts):
            endpoint = f"{scheme}/{host}:{free_port(host)}"
            child = self.start("router", "foresight.bus.router",
                               ["--listen", endpoint, "--lease-ms", str(self.lease_ms), *(extra or [])],
                               capture_stdout=True)
            line = read_line(child.direct, timeout)
            if line.startswith("READY"):
                return endpoint
            self.end(child)  # the port was taken in between, or it failed: try another
        raise LaunchError(f"the router did not start; see {self.log_path('router')}")

    def end(self, child: Child, grace: float = 5.0) -> None:
        """End one child: SIGTERM (and SIGCONT), SIGKILL if it still runs after `grace` s."""
        self._end([child], grace)

    def end_all(self, grace: float = 5.0) -> None:
        """End every child as `end` does; a second Ctrl-C does not cut it short."""
        self._end(self.children, grace)

    @staticmethod
    def _end(children: list[Child], grace: float) -> None:
        with INTERRUPTS.deferred():  # a second Ctrl-C must not cut the clean-up short
            Fleet._end_now(children, grace)

    @staticmethod
    def _end_now(children: list[Child], grace: float) -> None:
        live = [c for c in children if c.alive]
        for c in live:
            with contextlib.suppress(ProcessLookupError):
                c.popen.send_signal(signal.SIGTERM)
                c.popen.send_signal(signal.SIGCONT)  # a stopped child must wake up to die
        deadline = time.monotonic() + grace
        for c in live:
            try:
                c.popen.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    c.popen.kill()
                c.popen.wait()
        for c in children:
            if c.popen.stdout is not None:
                c.popen.stdout.close()


class _Interrupts:
    """SIGTERM and SIGINT raise KeyboardInterrupt in the main thread, so every `finally`
    runs; inside `deferred()` (starting or ending children) they are noted and raised when
    the block ends, so no child is started without being recorded, and no clean-up is cut
    short. (Blocking the signals would not do: Zenoh's threads would take them.)"""

    def __init__(self) -> None:
        self.depth = 0
        self.pending: int | None = None

    def _handler(self, signum: int, frame: object) -> None:
        if self.depth:
            self.pending = signum
            return
        raise KeyboardInterrupt(signal.Signals(signum).name)

    @contextlib.contextmanager
    def installed(self):
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        saved = {sig: signal.signal(sig, self._handler) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield
        finally:
            for sig, h in saved.items():
                signal.signal(sig, h)

    @contextlib.contextmanager
    def deferred(self):
        self.depth += 1
        try:
            yield
        finally:
            self.depth -= 1
            if not self.depth and self.pending is not None:
                sig, self.pending = self.pending, None
                raise KeyboardInterrupt(signal.Signals(sig).name)


INTERRUPTS = _Interrupts()


def read_line(p: subprocess.Popen[bytes], timeout: float) -> str:
    """First stdout line of p within timeout ('' on timeout or exit)."""
    if p.stdout is None:
        raise ValueError("read_line: the child was started without a stdout pipe")
    with selectors.DefaultSelector() as sel:
        sel.register(p.stdout, selectors.EVENT_READ)
        if not sel.select(timeout):
            return ""
    return p.stdout.readline().decode(errors="replace").strip()


def watch_exit(p: Process, on_exit: Callable[[], None]) -> Callable[[], None]:
    """Call on_exit() once, on the loop, when p exits (pidfd: no thread, no polling).
    Returns a function that stops watching (idempotent)."""
    loop = asyncio.get_running_loop()
    try:
        fd = os.pidfd_open(p.pid)
    except (AttributeError, OSError):  # no pidfd (old kernel): a thread waits instead
        fut = loop.run_in_executor(None, p.wait)
        fut.add_done_callback(lambda _: on_exit())
        return lambda: None
    watching = True

    def stop() -> None:
        nonlocal watching
        if watching:
            watching = False
            loop.remove_reader(fd)
            os.close(fd)

    def fire() -> None:  # the pidfd stays readable: unregister first, so this runs once
        stop()
        on_exit()

    loop.add_reader(fd, fire)
    return stop


async def wait_exited(p: Process, timeout: float) -> bool:
    """On the loop: True once `p` has exited, False after `timeout` s (`watch_exit`: no polling)."""
    if p.poll() is not None:
        return True
    done = asyncio.Event()
    stop = watch_exit(p, done.set)
    try:
        async with asyncio.timeout(timeout):
            await done.wait()
        return True
    except TimeoutError:
        return False
    finally:
        stop()

"""Process hygiene for every node: die with the parent, stop cleanly on SIGTERM/SIGINT.

Linux's PR_SET_PDEATHSIG delivers a signal to us when the *thread* that forked us exits,
so a launcher must start children from a thread that outlives them (its main thread).

A node whose parent has died (an orphan) is gone within ORPHAN_GRACE seconds, whatever it is
doing: the death signal (SIGTERM) starts its clean-up, and a watchdog thread, blocked on a
pidfd of the parent, ends it when the grace is over. A Python signal handler runs only
between bytecodes of the main thread, so a node blocked in a long native call (Zenoh's open
or close: both release the GIL) would never even arm its alarm: the watchdog does not need
the main thread. Nobody is left to end an orphan, and nobody is left to use what it would
save (a launcher killed outright leaves its run "running").
"""

from __future__ import annotations

import asyncio
import ctypes
import logging
import os
import select
import signal
import sys
import threading
import time
from collections.abc import Callable, Coroutine
from types import FrameType
from typing import Any, NoReturn, TypeVar

T = TypeVar("T")

__all__ = ["ORPHAN_GRACE", "PARENT_ENV", "PROFILE_ENV", "STOP_GRACE", "arm_deadline", "die_with_parent", "exit_now",
           "install_stop_signals", "profiled", "run_node"]

PARENT_ENV = "FORESIGHT_PARENT_PID"
PROFILE_ENV = "FORESIGHT_PROFILE_DIR"  # set: every node writes a CPU-time profile there
ORPHAN_GRACE = 2.0  # s: how long a node whose parent died may take to clean up
ORPHAN_EXIT = 1  # the exit code of an orphan the watchdog ended
_PR_SET_PDEATHSIG = 1
_watched_in: int | None = None  # the pid whose watchdog runs (a forked child has none)


def die_with_parent(sig: int = signal.SIGTERM, grace: float = ORPHAN_GRACE) -> bool:
    """Ask the kernel to send `sig` when our parent dies (Linux only; False elsewhere).

    If the launcher recorded its pid in FORESIGHT_PARENT_PID: exit at once if it is already
    gone (it died before the request above, which then never fires: nobody is left to end
    us), and with `grace` > 0 start the watchdog that ends us `grace` s after it dies
    (`ORPHAN_GRACE`; once per process). The check comes after the request, so the parent
    dies either before it (we exit here) or after (the signal and the watchdog come).
    """
    global _watched_in
    ok = False
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            ok = libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
        except (OSError, AttributeError):
            ok = False
    want = os.environ.get(PARENT_ENV)
    if not (want and want.isdigit()):
        return ok
    parent = int(want)
    try:
        pidfd: int | None = os.pidfd_open(parent)
    except ProcessLookupError:
        os._exit(ORPHAN_EXIT)
    except (AttributeError, OSError):  # no pidfd (an old kernel): the signal alone
        pidfd = None
    # still our parent after the pidfd was opened: the pidfd is of that very process (a
    # parent's pid is not reused while we are its child)
    if os.getppid() != parent:
        os._exit(ORPHAN_EXIT)
    if pidfd is not None:
        if grace > 0 and _watched_in != os.getpid():
            _watched_in = os.getpid()
            threading.Thread(target=_watch_parent, args=(pidfd, parent, grace), name="orphan-watch",
                             daemon=True).start()
        else:
            os.close(pidfd)
    return ok


def _watch_parent(pidfd: int, parent: int, grace: float) -> None:
    """The watchdog: once the parent's pidfd says it exited, give the clean-up `grace` s."""
    poll = select.poll()
    poll.register(pidfd, select.POLLIN)
    while not poll.poll():  # blocks (without the GIL) until the parent has exited
        pass
    arm_deadline(grace + 0.5)  # the kernel's backstop, should this thread never run again
    time.sleep(grace)
    try:
        os.write(2, f"parent {parent} is gone: ending after {grace:g} s of clean-up\n".encode())
    except OSError:
        pass
    os._exit(ORPHAN_EXIT)


def arm_deadline(seconds: float) -> None:
    """End the process `seconds` from now (SIGALRM, whose default action ends it wherever
    its threads are), unless an earlier deadline is already armed: that one is kept."""
    left, _ = signal.setitimer(signal.ITIMER_REAL, 0)  # reads and cancels in one call
    signal.setitimer(signal.ITIMER_REAL, min(left, seconds) if left > 0 else seconds)


STOP_GRACE = 10  # s: a node asked to stop that has not exited by then is ended by SIGALRM


def install_stop_signals(loop: asyncio.AbstractEventLoop, task: asyncio.Task[Any] | None,
                         grace: int = STOP_GRACE) -> None:
    """SIGTERM / SIGINT cancel `task` (the node's main task), so `finally` blocks and the
    bus's `__aexit__` run and the session closes cleanly.

    The handler is a plain `signal.signal` one, not `loop.add_signal_handler`: Python runs it
    between bytecodes even while the loop is busy, and it arms a SIGALRM `grace` s later
    (`arm_deadline`), whose default action ends the process. So a node whose loop never
    yields again, or whose clean-up hangs, still ends (a world left with no robots once
    ticked through the rest of its run without awaiting anything, deaf to SIGTERM). A main
    thread inside one long native call runs the handler only when the call returns: a live
    parent SIGKILLs such a node after its own grace, and a dead one's watchdog ends it
    (`die_with_parent`).

    `task` is typically `asyncio.current_task()`; None (called outside a task) is a
    programming error and raises RuntimeError.
    """
    if task is None:
        raise RuntimeError("install_stop_signals: call it from inside the node's main task")
    main_task = task  # narrowed for the handler

    def on_signal(signum: int, frame: FrameType | None) -> None:
        if grace > 0:
            arm_deadline(grace)  # the first signal arms it; later ones keep its deadline
        loop.call_soon_threadsafe(main_task.cancel)

    for sig in (signal.SIGTERM, signal.SIGINT):
        try:
            signal.signal(sig, on_signal)
        except ValueError:  # not the main thread
            pass


def exit_now(code: int) -> NoReturn:
    """Leave a node process once its session is closed and its files are written.

    Skips the interpreter's finalization (as multiprocessing's children do): tearing down
    numpy/numba/zenoh modules costs ~0.2-0.8 s of CPU per process, which a fleet of N
    processes pays N times on a 2-core machine at the end of every run.
    """
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(code)


def profiled(fn: Callable[[], T], name: str) -> T:
    """Run fn() under cProfile with a CPU-time clock when FORESIGHT_PROFILE_DIR is set,
    writing <dir>/<name>-<pid>.pstats (a developer's tool: on a loaded machine wall-clock
    samplers mostly see processes waiting for a core); FORESIGHT_PROFILE_DIR_ONLY=world,router
    limits it to the nodes of those names. Otherwise just fn()."""
    out = os.environ.get(PROFILE_ENV)
    only = os.environ.get(PROFILE_ENV + "_ONLY")  # e.g. "world": profile only the nodes of that name
    if not out or (only and name not in only.split(",")):
        return fn()
    import cProfile
    import time

    prof = cProfile.Profile(time.process_time)
    try:
        return prof.runcall(fn)
    finally:
        os.makedirs(out, exist_ok=True)
        prof.dump_stats(os.path.join(out, f"{name}-{os.getpid()}.pstats"))


def run_node(name: str, main: Callable[[], Coroutine[Any, Any, int]],
             errors: tuple[type[BaseException], ...] = ()) -> int:
    """A node process's main: die with the parent, log to stderr, run `main()` on a new event
    loop (profiled when FORESIGHT_PROFILE_DIR is set). An exception of `errors` is a
    one-line message and exit code 2; a cancellation or Ctrl-C, 130."""
    die_with_parent()
    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        return profiled(lambda: asyncio.run(main()), name)
    except errors as e:
        print(f"{name}: {e}", file=sys.stderr)
        return 2
    except (asyncio.CancelledError, KeyboardInterrupt):
        return 130

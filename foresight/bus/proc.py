"""Process hygiene for every node: die with the parent, stop cleanly on SIGTERM/SIGINT.

Linux's PR_SET_PDEATHSIG delivers a signal to us when the *thread* that forked us exits,
so a launcher must start children from a thread that outlives them (its main thread).
"""

from __future__ import annotations

import asyncio
import ctypes
import logging
import os
import signal
import sys
from collections.abc import Callable, Coroutine
from types import FrameType
from typing import Any, NoReturn, TypeVar

T = TypeVar("T")

__all__ = ["PARENT_ENV", "PROFILE_ENV", "STOP_GRACE", "die_with_parent", "exit_now", "install_stop_signals", "profiled", "run_node"]

PARENT_ENV = "FORESIGHT_PARENT_PID"
PROFILE_ENV = "FORESIGHT_PROFILE_DIR"  # set: every node writes a CPU-time profile there
_PR_SET_PDEATHSIG = 1


def die_with_parent(sig: int = signal.SIGTERM) -> bool:
    """Ask the kernel to send `sig` when our parent dies (Linux only; False elsewhere).

    If the launcher recorded its pid in FORESIGHT_PARENT_PID and it is already gone (it
    died before we got here), exit at once: nobody is left to end us.
    """
    ok = False
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            ok = libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
        except (OSError, AttributeError):
            ok = False
    want = os.environ.get(PARENT_ENV)
    if want and want.isdigit() and os.getppid() != int(want):
        os._exit(1)
    return ok


STOP_GRACE = 10  # s: a node asked to stop that has not exited by then is ended by SIGALRM


def install_stop_signals(loop: asyncio.AbstractEventLoop, task: asyncio.Task[Any] | None,
                         grace: int = STOP_GRACE) -> None:
    """SIGTERM / SIGINT cancel `task` (the node's main task), so `finally` blocks and the
    bus's `__aexit__` run and the session closes cleanly.

    The handler is a plain `signal.signal` one, not `loop.add_signal_handler`: Python runs it
    between bytecodes even while the loop is busy, and it arms `signal.alarm(grace)`, whose
    default action ends the process. So a node whose loop never yields again, or whose
    clean-up hangs, still ends (a world left with no robots once ticked through the rest of
    its run without awaiting anything, deaf to SIGTERM).

    `task` is typically `asyncio.current_task()`; None (called outside a task) is a
    programming error and raises RuntimeError.
    """
    if task is None:
        raise RuntimeError("install_stop_signals: call it from inside the node's main task")
    main_task = task  # narrowed for the handler

    def on_signal(signum: int, frame: FrameType | None) -> None:
        if grace > 0:
            left = signal.alarm(0)  # reads (and cancels) a pending alarm
            signal.alarm(left or grace)  # the first signal arms it; later ones keep its deadline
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
    samplers mostly see processes waiting for a core). Otherwise just fn()."""
    out = os.environ.get(PROFILE_ENV)
    if not out:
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

"""The launcher's side of a zygote (`python -m agent.spawner`): agents started by forking.

`SpawnerClient(popen)` talks to a running spawner over its stdin/stdout (JSON lines, see
agent/spawner.py) and hands out `ForkedProcess` objects: the subset of `subprocess.Popen`
a launcher uses (pid, poll, wait, send_signal, kill, returncode), for processes that are
the spawner's children, not ours. Signals go through a pidfd opened as soon as the pid is
known, so a recycled pid is never signalled; exit codes come from the spawner's reports.
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import signal
import subprocess
import threading
from collections.abc import Iterable

from foresight.core.errors import ForesightError

__all__ = ["ForkedProcess", "SpawnerClient", "SpawnerError"]


class SpawnerError(ForesightError, RuntimeError):
    """The spawner could not be started, refused a job, or is gone."""
    pass


class ForkedProcess:
    """A child of the spawner, seen from the launcher. returncode: as Popen's (negative:
    killed by that signal); None while it runs, and also if the spawner died before it
    could report (the process is gone then; its code is unknown)."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.returncode: int | None = None
        self.stdout = None
        self._done = threading.Event()
        try:
            self._pidfd: int | None = os.pidfd_open(pid)
        except (ProcessLookupError, OSError):
            self._pidfd = None

    def poll(self) -> int | None:
        """The exit code once reported, else None (as Popen.poll)."""
        return self.returncode

    @property
    def gone(self) -> bool:
        """It has ended and been reported (returncode may still be None: unknown)."""
        return self._done.is_set()

    def _gone(self, timeout: float) -> bool:
        """The process itself has exited (whether or not it was reported)."""
        if self._pidfd is None:
            return True
        return bool(select.select([self._pidfd], [], [], max(0.0, timeout))[0])

    def wait(self, timeout: float | None = None) -> int | None:
        """The exit code once reported; raises subprocess.TimeoutExpired after `timeout` s."""
        if self._done.wait(timeout):
            return self.returncode
        raise subprocess.TimeoutExpired(f"pid {self.pid}", timeout or 0.0)

    def send_signal(self, sig: int) -> None:
        """Signal it through its pidfd (nothing once it has ended); ProcessLookupError without one."""
        if self._done.is_set():
            return
        if self._pidfd is None:
            raise ProcessLookupError(self.pid)
        signal.pidfd_send_signal(self._pidfd, sig)

    def kill(self) -> None:
        """SIGKILL."""
        self.send_signal(signal.SIGKILL)

    def _exited(self, code: int | None) -> None:
        self.returncode = code
        if self._pidfd is not None:
            fd, self._pidfd = self._pidfd, None
            os.close(fd)
        self._done.set()


class SpawnerClient:
    """Drives one spawner process (a Popen with stdin and stdout pipes)."""

    def __init__(self, popen: subprocess.Popen[bytes], ready_timeout: float = 120.0) -> None:
        if popen.stdin is None or popen.stdout is None:
            raise SpawnerError("the spawner needs its stdin and stdout as pipes")
        self.popen = popen
        self._stdin, self._stdout = popen.stdin, popen.stdout
        self._procs: dict[str, ForkedProcess] = {}
        self._cond = threading.Condition()
        self._errors: list[str] = []
        self._eof = False
        self._ready = threading.Event()
        self._reader = threading.Thread(target=self._read, name="spawner-reader", daemon=True)
        self._reader.start()
        if not self._ready.wait(ready_timeout) or self._eof:
            raise SpawnerError(f"the spawner did not become ready within {ready_timeout} s")

    def spawn(self, jobs: Iterable[tuple[str, list[str], str]], timeout: float = 60.0) -> dict[str, ForkedProcess]:
        """Start (name, argv, log path) jobs; returns name -> process once all are forked."""
        jobs = list(jobs)
        lines = "".join(json.dumps({"spawn": n, "argv": a, "log": str(lg)}) + "\n" for n, a, lg in jobs)
        try:
            self._stdin.write(lines.encode())
            self._stdin.flush()
        except (BrokenPipeError, ValueError, OSError) as e:
            raise SpawnerError(f"the spawner is gone: {e}") from None
        names = [n for n, _, _ in jobs]
        with self._cond:
            if not self._cond.wait_for(lambda: self._eof or self._errors or all(n in self._procs for n in names),
                                       timeout):
                raise SpawnerError(f"the spawner did not start {len(names)} agents within {timeout} s")
            if self._errors:
                raise SpawnerError(f"the spawner refused: {self._errors[0]}")
            if not all(n in self._procs for n in names):
                raise SpawnerError("the spawner exited")
            return {n: self._procs[n] for n in names}

    def close(self) -> None:
        """Close our end of its stdin (it then ends its children and exits)."""
        with contextlib.suppress(OSError, ValueError):
            self._stdin.close()

    def join(self, timeout: float | None = None) -> None:
        """Wait for the reader thread, which ends when the spawner's stdout closes."""
        self._reader.join(timeout)

    def _read(self) -> None:
        try:
            for line in self._stdout:
                try:
                    msg = json.loads(line)
                except ValueError:
                    continue
                with self._cond:
                    if "ready" in msg:
                        self._ready.set()
                    elif "spawned" in msg:
                        self._procs[msg["spawned"]] = ForkedProcess(int(msg["pid"]))
                    elif "exited" in msg:
                        proc = self._procs.get(msg["exited"])
                        if proc is not None:
                            proc._exited(int(msg["code"]))
                    elif "error" in msg:
                        self._errors.append(str(msg["error"]))
                    self._cond.notify_all()
        except (OSError, ValueError):  # the pipe was closed under us
            pass
        finally:
            with self._cond:
                self._eof = True
                self._ready.set()
                self._cond.notify_all()
            # the spawner is gone: its children die with it (PR_SET_PDEATHSIG); once they
            # have, say so, with an unknown code
            for proc in list(self._procs.values()):
                if proc.returncode is None and not proc._done.is_set():
                    proc._gone(10.0)
                    proc._exited(None)

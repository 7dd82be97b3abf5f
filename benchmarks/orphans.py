"""Orphans: SIGKILL the launcher at a random moment, then look for any process of its run still alive.

    .venv/bin/python benchmarks/orphans.py --trials 50 --robots 3 10 [--hogs 2] [--grace 5]

Each trial starts `python -m orchestrator launch --robots N --obstacles 1 --steps 1000000
--method naive --json --out TMP` and SIGKILLs it at a random moment of one of three phases,
taken in turn: `startup` (before its 'started' line), `between` (after it, before the first
tick), `run` (after the first tick). Every process of the run is collected: the pids of the
'started' line, and every process whose environment names the launcher in FORESIGHT_PARENT_PID
(the router, the world, the spawner, and the agents the spawner forked: a fork keeps the
environment block of the exec) or whose command line names TMP, found by scanning /proc from
the kill on. `--grace` s after the kill, any of them alive (a zombie is not) is an orphan: its
name, phase, state and kernel wait channel are printed. Every process found is then SIGKILLed
by pid (its start time checked: never a recycled pid) and waited for before the next trial.

`--hogs K` starts K `yes > /dev/null` (both cores busy on a 2-core machine), ended by pid at
the end. The phases' moments are drawn from the timings of the trials so far (the first is a
`run` trial: it measures them). No figure here is asserted; the table is the result.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import random
import select
import selectors
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

PARENT_ENV = "FORESIGHT_PARENT_PID"
PHASES = ("run", "startup", "between")


def _stat(pid: int) -> tuple[str, int] | None:
    """(state letter, start time in clock ticks) of pid, or None if there is no such process."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text.rsplit(")", 1)[1].split()
    return fields[0], int(fields[19])


def _read(path: str) -> bytes:
    try:
        with open(path, "rb") as f:
            return f.read()
    except OSError:
        return b""


def scan(launcher: int, out: str) -> dict[int, str]:
    """pid -> short command line of every process of this run now in /proc."""
    want = f"{PARENT_ENV}={launcher}".encode()
    found = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) in (os.getpid(), launcher):
            continue
        env = _read(f"/proc/{entry}/environ").split(b"\0")
        cmd = _read(f"/proc/{entry}/cmdline").replace(b"\0", b" ").decode(errors="replace")
        if want in env or out in cmd:
            found[int(entry)] = cmd
    return found


def describe(cmd: str, ppid: int | None, launcher: int) -> str:
    """The node a command line is: router, world, spawner, or an agent (the spawner's own
    command line, forked: its parent, when first seen, was not the launcher)."""
    for mod in ("foresight.bus.router", "agent.spawner", "world", "agent"):
        if f"-m {mod} " in cmd + " ":
            if mod == "agent.spawner":
                return "spawner" if ppid == launcher else "agent (forked)"
            return mod.split(".")[-1]
    return "pre-exec child" if "orchestrator launch" in cmd else cmd[:40]


def _last_log_line(tmp: str, name: str) -> str:
    """The last line of logs/<name>.log of the run under tmp ('' if none)."""
    for log in Path(tmp).glob(f"*/logs/{name}.log"):
        text = log.read_text(errors="replace").strip().splitlines()
        return text[-1][-120:] if text else "(empty)"
    return ""


def _alive(pid: int, start: int) -> bool:
    st = _stat(pid)
    return st is not None and st[1] == start and st[0] not in ("Z", "X")


def _cpu(pid: int) -> float:
    """CPU seconds (user + system) of pid so far (0 if gone)."""
    text = _read(f"/proc/{pid}/stat").decode(errors="replace")
    if not text:
        return 0.0
    f = text.rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def _signals(pid: int) -> str:
    """SIGTERM / SIGALRM pending, blocked, caught: from /proc/PID/status."""
    masks = {}
    for line in _read(f"/proc/{pid}/status").decode(errors="replace").splitlines():
        key, _, val = line.partition(":")
        if key in ("SigPnd", "ShdPnd", "SigBlk", "SigCgt"):
            masks[key] = int(val.strip(), 16)
    out = []
    for sig in (signal.SIGTERM, signal.SIGALRM, signal.SIGKILL):
        bits = [k for k, m in masks.items() if m >> (sig - 1) & 1]
        if bits:
            out.append(f"{sig.name}:{'/'.join(bits)}")
    return " ".join(out)


def _ppid(pid: int) -> int | None:
    text = _read(f"/proc/{pid}/stat").decode(errors="replace")
    return int(text.rsplit(")", 1)[1].split()[1]) if text else None


@dataclass
class Trial:
    robots: int
    phase: str  # the phase aimed at
    killed_in: str = ""  # the phase the kill came in
    t_kill: float = 0.0  # s after the launch
    orphans: list[str] = field(default_factory=list)
    found: int = 0
    lived: dict[str, float] = field(default_factory=dict)  # node kind -> s it outlived the launcher


class Timings:
    """Running estimates of when 'started' and the first tick come, per robot count."""

    def __init__(self) -> None:
        self.started: dict[int, list[float]] = {}
        self.ticked: dict[int, list[float]] = {}

    def est(self, table: dict[int, list[float]], n: int, default: float) -> float:
        v = sorted(table.get(n, []))
        return v[len(v) // 2] if v else default


def run_trial(n: int, phase: str, grace: float, watch: float, timings: Timings, rng: random.Random,
              keep: bool) -> Trial:
    tmp = tempfile.mkdtemp(prefix="orphans-")
    tr = Trial(n, phase)
    err = open(os.path.join(tmp, "launcher.err"), "wb")
    t0 = time.monotonic()
    p = subprocess.Popen([sys.executable, "-m", "orchestrator", "launch", "--robots", str(n), "--obstacles", "1",
                          "--steps", "1000000", "--method", "naive", "--json", "--out", tmp],
                         cwd=tmp, stdout=subprocess.PIPE, stderr=err, text=True)
    t_started = timings.est(timings.started, n, 3.0)
    t_ticked = timings.est(timings.ticked, n, t_started + 1.0)
    kill_at: float | None  # s after the launch; None: decided when an event comes
    kill_at = rng.uniform(0.0, t_started) if phase == "startup" else None
    pids: dict[int, str] = {}
    seen = "startup"
    found: dict[int, tuple[str, int, int | None]] = {}  # pid -> (command line, start time, parent)
    assert p.stdout is not None
    stdout = p.stdout
    with selectors.DefaultSelector() as sel:
        sel.register(stdout, selectors.EVENT_READ)
        while True:
            now = time.monotonic() - t0
            if kill_at is not None and now >= kill_at:
                break
            if now > 180:
                seen = "timeout"
                break
            if not sel.select(None if kill_at is None else kill_at - now):
                continue
            line = stdout.readline()
            if not line:
                seen = "exited"
                break
            with contextlib.suppress(ValueError):
                info = json.loads(line)
                now = time.monotonic() - t0
                if info.get("event") == "started" and seen == "startup":
                    seen = "between"
                    timings.started.setdefault(n, []).append(now)
                    pids = {pid: name for name, pid in info["pids"].items()}
                    if phase == "between":
                        kill_at = now + rng.uniform(0.0, max(0.05, t_ticked - t_started))
                    elif phase == "startup":
                        break  # too late for this phase: kill now, it is still start-up's edge
                elif info.get("event") == "tick" and seen == "between":
                    seen = "run"
                    timings.ticked.setdefault(n, []).append(now)
                    if phase == "run":
                        kill_at = now + rng.uniform(0.0, 3.0)
                    elif kill_at is None:
                        break
    tr.killed_in, tr.t_kill = seen, time.monotonic() - t0
    out = tmp
    # what is there just before the kill (a child may be gone 1 ms after it), with the
    # start time that makes a pid this very process, and its parent then
    for pid, cmd in {**{pid: "" for pid in pids}, **scan(p.pid, out)}.items():
        if (st := _stat(pid)) is not None:
            found[pid] = (cmd or _read(f"/proc/{pid}/cmdline").replace(b"\0", b" ").decode(errors="replace"), st[1],
                          _ppid(pid))
    p.kill()
    t_kill = time.monotonic()
    p.wait()
    stdout.close()
    err.close()
    lived: dict[int, float] = {}  # pid -> s after the kill it was last seen alive
    cpu0 = {pid: _cpu(pid) for pid in found}
    doing: dict[int, str] = {}
    while (now := time.monotonic() - t_kill) < max(grace, watch):
        for pid, cmd in scan(p.pid, out).items():
            if pid not in found and (st := _stat(pid)) is not None:
                found[pid] = (cmd, st[1], _ppid(pid))
                cpu0[pid] = _cpu(pid)
        live = [pid for pid, (_, start, _) in found.items() if _alive(pid, start)]
        for pid in live:
            lived[pid] = now
            if now >= grace and pid not in doing:  # what it is doing when it should have been gone
                doing[pid] = (f"state {_stat(pid)[0]} wchan {_read(f'/proc/{pid}/wchan').decode() or '?'} "  # type: ignore[index]
                             f"cpu {_cpu(pid) - cpu0[pid]:.2f} s {_signals(pid)}")
        if not live and now >= grace:
            break
        time.sleep(0.1)  # a study, not a test: polling /proc is the point
    tr.found = len(found)
    for pid, (cmd, _, ppid) in sorted(found.items()):
        name = pids.get(pid) or describe(cmd, ppid, p.pid)
        kind = name.split("-")[0].split(" ")[0]
        tr.lived[kind] = max(tr.lived.get(kind, 0.0), lived.get(pid, 0.0))
        if pid in doing:
            gone = f"gone after {lived[pid]:.1f} s" if lived[pid] < watch - 0.2 else f"alive after {watch:g} s"
            tr.orphans.append(f"{name} pid {pid} {gone}, at {grace:g} s: {doing[pid]}; log: {_last_log_line(tmp, name)}")
            if keep:
                print(f"  kept {tmp}: {name} pid {pid}", file=sys.stderr)
    end_all(found)
    if not (keep and tr.orphans):
        shutil.rmtree(tmp, ignore_errors=True)
    return tr


def end_all(found: dict[int, tuple[str, int, int | None]]) -> None:
    """SIGKILL every process found that is still the one found (same start time); wait for each."""
    fds = []
    for pid, (_, start, _) in found.items():
        st = _stat(pid)
        if st is None or st[1] != start:
            continue
        with contextlib.suppress(ProcessLookupError, OSError):
            fd = os.pidfd_open(pid)
            if (st := _stat(pid)) is not None and st[1] == start:  # the pidfd is of that very process
                signal.pidfd_send_signal(fd, signal.SIGKILL)
                fds.append(fd)
            else:
                os.close(fd)
    deadline = time.monotonic() + 10
    while fds and (left := deadline - time.monotonic()) > 0:
        ready, _, _ = select.select(fds, [], [], left)
        for fd in ready:
            os.close(fd)
            fds.remove(fd)
    for fd in fds:
        os.close(fd)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=50, help="trials per robot count")
    ap.add_argument("--robots", type=int, nargs="+", default=[3, 10])
    ap.add_argument("--grace", type=float, default=5.0, help="s after the kill by which every process must be gone")
    ap.add_argument("--watch", type=float, default=15.0, help="s to watch an orphan for (when does it go?)")
    ap.add_argument("--hogs", type=int, default=0, help="busy loops (`yes > /dev/null`) beside the fleet")
    ap.add_argument("--phase", choices=PHASES, help="only this phase (default: the three in turn)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--keep", action="store_true", help="keep the run directory of a trial with an orphan")
    a = ap.parse_args()
    rng = random.Random(a.seed)
    hogs = [subprocess.Popen(["yes"], stdout=subprocess.DEVNULL) for _ in range(a.hogs)]
    timings = Timings()
    trials: list[Trial] = []
    try:
        for n in a.robots:
            for i in range(a.trials):
                phase = a.phase or PHASES[i % len(PHASES)]
                tr = run_trial(n, phase, a.grace, max(a.watch, a.grace), timings, rng, a.keep)
                trials.append(tr)
                mark = "; ".join(tr.orphans) or "none"
                print(f"N={n:<3} #{i + 1:<3} aimed {phase:<8} killed in {tr.killed_in:<8} at {tr.t_kill:6.2f} s, "
                      f"{tr.found:2d} processes, orphans: {mark}", flush=True)
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    load = os.getloadavg()[0]
    print(f"\nlauncher SIGKILLed; a process of the run alive (not a zombie) {a.grace:g} s later is an orphan; "
          f"hogs {a.hogs}; load {load:.2f}; {os.cpu_count()} cpus")
    kinds = ("router", "world", "spawner", "agent")
    print("max s alive after the kill, per kind of node; who: the orphans")
    print(f"{'robots':>6} {'phase':>8} {'trials':>6} {'orphans':>7} " + " ".join(f"{k:>7}" for k in kinds) + "  who")
    for n in a.robots:
        for ph in ("startup", "between", "run", "exited", "timeout", "all"):
            sub = [t for t in trials if t.robots == n and ph in (t.killed_in, "all")]
            if not sub:
                continue
            who = Counter(o.split(" pid ")[0].split("-")[0].split(" ")[0] for t in sub for o in t.orphans)
            bad = sum(1 for t in sub if t.orphans)
            lived = " ".join(f"{max(t.lived.get(k, 0.0) for t in sub):>7.2f}" for k in kinds)
            print(f"{n:>6} {ph:>8} {len(sub):>6} {bad:>7} {lived}  {', '.join(f'{k} x{v}' for k, v in who.items()) or '-'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

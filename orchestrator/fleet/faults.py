"""Fault plans: kill, stop/cont and message drop/delay for chosen or random agents, at chosen ticks.

A plan is a TOML file, parsed strictly (an unknown key is an error naming the key and the
file)::

    seed = 7                  # random targets and the agents' drop decisions (default 0)

    [[action]]
    at = 40                   # the tick it happens at (lockstep); at_seconds = realtime clock
    do = "kill"               # kill (SIGKILL) | stop (SIGSTOP) | cont (SIGCONT) | drop | delay
    robots = [3]              # robot ids (agent-<id>), or: random = 2 (chosen with the seed)

    [[action]]
    at = 60
    do = "drop"
    random = 1
    share = 0.5               # drop: the share of messages dropped
    direction = "out"         # drop / delay: out (what it sends) | in (what it receives) | both
    until = 120               # drop / delay: the tick it stops at (default: the end of the run)

    [[action]]
    at = 60
    do = "delay"
    robots = [1]
    seconds = 0.2             # delay: how long each message is held back

kill / stop / cont are signals the orchestrator sends when it sees the tick (`FaultRunner`,
so within a tick or so of `at`); drop / delay run inside the agent's own bus layer
(foresight/bus/faults.py), from the agent's own clock, so they start exactly at `at`. Random
targets are drawn in file order from the robots not killed by an earlier action.
"""

from __future__ import annotations

import json
import random
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from foresight.core.config_io import read_toml
from foresight.core.errors import ForesightError

__all__ = ["Action", "FaultPlan", "FaultPlanError", "FaultRunner", "load_plan", "parse_plan"]

KINDS = ("kill", "stop", "cont", "drop", "delay")
SIGNALS = {"kill": signal.SIGKILL, "stop": signal.SIGSTOP, "cont": signal.SIGCONT}
_COMMON = {"at", "at_seconds", "do", "robots", "random"}
_EXTRA = {"kill": set(), "stop": set(), "cont": set(), "drop": {"share", "direction", "until"},
          "delay": {"seconds", "direction", "until"}}
_TOP = {"seed", "action"}


class FaultPlanError(ForesightError, ValueError):
    """A fault plan that cannot be run; the message names the file, the action and the key."""


@dataclass(frozen=True)
class Action:
    """One action of a plan: what (`do`), when (`at` tick or `at_seconds`), on which robots
    (or how many at random), and drop / delay's share, seconds, direction and end."""

    do: str
    at: int | None  # tick
    at_seconds: float | None
    robots: tuple[int, ...] = ()  # resolved targets (after `resolve`)
    random: int = 0
    share: float = 0.0
    seconds: float = 0.0
    direction: str = "out"
    until: int | None = None


@dataclass
class FaultPlan:
    """A parsed fault plan (`source`: its file, for messages); `resolve` makes its targets concrete."""

    source: str
    seed: int = 0
    actions: list[Action] = field(default_factory=list)
    robots: int | None = None  # set by resolve: the fleet size the targets were drawn for

    # -- resolution ----------------------------------------------------------------------
    def resolve(self, robots: int, mode: str = "lockstep") -> FaultPlan:
        """Concrete targets for a fleet of `robots` (ids 0..robots-1); checks ids and clock."""
        rng = random.Random(self.seed)
        killed: set[int] = set()
        out = []
        for k, a in enumerate(self.actions, 1):
            where = f"{self.source}: action {k}"
            if mode == "lockstep" and a.at is None:
                raise FaultPlanError(f"{where}: 'at_seconds' needs the realtime clock; this run is lockstep, use 'at'")
            if mode == "realtime" and a.at is None and a.do in ("drop", "delay"):
                raise FaultPlanError(f"{where}: drop / delay windows are given in ticks ('at')")
            if a.random:
                pool = [r for r in range(robots) if r not in killed]
                if a.random > len(pool):
                    raise FaultPlanError(f"{where}: random = {a.random}, but only {len(pool)} robots are left")
                targets = tuple(sorted(rng.sample(pool, a.random)))
            else:
                bad = [r for r in a.robots if not 0 <= r < robots]
                if bad:
                    raise FaultPlanError(f"{where}: robots {bad} do not exist (ids are 0..{robots - 1})")
                targets = a.robots
            if a.do == "kill":
                killed.update(targets)
            out.append(Action(**{**a.__dict__, "robots": targets, "random": 0}))
        return FaultPlan(self.source, self.seed, out, robots)

    # -- what the processes get ------------------------------------------------------------
    def agent_json(self, rid: int) -> str | None:
        """The drop / delay windows robot `rid` applies to itself (agent --faults-json)."""
        windows = []
        for a in self.actions:
            if a.do in ("drop", "delay") and rid in a.robots:
                w: dict[str, Any] = {"from": a.at, "until": a.until}
                dirs = ("out", "in") if a.direction == "both" else (a.direction,)
                for d in dirs:
                    w[f"{a.do}_{d}"] = a.share if a.do == "drop" else a.seconds
                windows.append(w)
        if not windows:
            return None
        return json.dumps({"seed": self.seed * 100_003 + rid, "windows": windows})

    def runner(self, children: Callable[[], dict[str, Any]]) -> FaultRunner:
        """A FaultRunner sending this plan's signals to `children()`."""
        return FaultRunner(self, children)

    def describe(self) -> list[dict[str, Any]]:
        """The actions as dicts without their default fields, for the summary."""
        return [{k: v for k, v in a.__dict__.items() if v not in (None, 0, 0.0, "out") or k in ("do", "at")}
                for a in self.actions]


class FaultRunner:
    """Sends the plan's signals when the run reaches their tick, and records what it did.

    children() -> {name: Child} (orchestrator.fleet.supervise.Fleet's children); robot k is
    "agent-k". record: one entry per (action, robot): the tick it was seen at, the pid, the
    wall time, or why it was skipped (the process was already gone)."""

    def __init__(self, plan: FaultPlan, children: Callable[[], dict[str, Any]]) -> None:
        self.pending = [a for a in plan.actions if a.do in SIGNALS]
        self.children = children
        self.record: list[dict[str, Any]] = []

    def on_tick(self, t: int, elapsed: float | None = None) -> None:
        """The run reached tick t, `elapsed` seconds after its first tick."""
        def is_due(a: Action) -> bool:
            if a.at is not None:
                return a.at <= t
            return a.at_seconds is not None and elapsed is not None and a.at_seconds <= elapsed

        due = [a for a in self.pending if is_due(a)]
        if not due:
            return
        self.pending = [a for a in self.pending if not is_due(a)]
        kids = self.children()
        for a in due:
            for rid in a.robots:
                rec: dict[str, Any] = {"do": a.do, "at": a.at if a.at is not None else a.at_seconds,
                                       "tick": t, "robot": rid}
                if elapsed is not None:
                    rec["elapsed"] = round(elapsed, 3)
                child = kids.get(f"agent-{rid}")
                if child is None or not child.alive:
                    rec["skipped"] = "gone"
                else:
                    rec["pid"] = child.pid
                    try:
                        child.popen.send_signal(SIGNALS[a.do])
                        rec["time"] = round(time.time(), 6)
                    except ProcessLookupError:
                        rec["skipped"] = "gone"
                self.record.append(rec)


# -- parsing -------------------------------------------------------------------------------
def load_plan(path: str | Path) -> FaultPlan:
    """Read and parse the TOML plan at `path`; FaultPlanError names the file and key."""
    return parse_plan(read_toml(path, FaultPlanError, "fault plan"), str(path))


def _int(v: Any, where: str, key: str, lo: int = 0) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        raise FaultPlanError(f"{where}: '{key}' must be an integer >= {lo}, got {v!r}")
    return v


def _num(v: Any, where: str, key: str, lo: float, hi: float) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not lo <= v <= hi:
        raise FaultPlanError(f"{where}: '{key}' must be a number in [{lo}, {hi}], got {v!r}")
    return float(v)


def parse_plan(data: dict[str, Any], source: str = "<plan>") -> FaultPlan:
    """A FaultPlan from a plan's parsed TOML; FaultPlanError names `source`, the action and
    the key of the first thing wrong."""
    unknown = set(data) - _TOP
    if unknown:
        raise FaultPlanError(f"{source}: unknown key '{sorted(unknown)[0]}' (known: {sorted(_TOP)})")
    seed = _int(data.get("seed", 0), source, "seed")
    raw = data.get("action", [])
    if not isinstance(raw, list):
        raise FaultPlanError(f"{source}: 'action' must be an array of tables ([[action]])")
    actions = []
    for k, a in enumerate(raw, 1):
        where = f"{source}: action {k}"
        if not isinstance(a, dict):
            raise FaultPlanError(f"{where}: must be a table")
        do = a.get("do")
        if do not in KINDS:
            raise FaultPlanError(f"{where}: 'do' must be one of {list(KINDS)}, got {do!r}")
        known = _COMMON | _EXTRA[do]
        unknown = set(a) - known
        if unknown:
            raise FaultPlanError(f"{where}: unknown key '{sorted(unknown)[0]}' for do = \"{do}\" "
                                 f"(known: {sorted(known)})")
        if ("at" in a) == ("at_seconds" in a):
            raise FaultPlanError(f"{where}: give exactly one of 'at' (tick) or 'at_seconds'")
        at = _int(a["at"], where, "at") if "at" in a else None
        at_s = _num(a["at_seconds"], where, "at_seconds", 0.0, 1e7) if "at_seconds" in a else None
        if ("robots" in a) == ("random" in a):
            raise FaultPlanError(f"{where}: give exactly one of 'robots' (ids) or 'random' (how many)")
        robots: tuple[int, ...] = ()
        if "robots" in a:
            ids = a["robots"]
            if not isinstance(ids, list) or not ids:
                raise FaultPlanError(f"{where}: 'robots' must be a non-empty list of robot ids")
            robots = tuple(sorted({_int(r, where, "robots") for r in ids}))
        rand = _int(a["random"], where, "random", 1) if "random" in a else 0
        kw: dict[str, Any] = {}
        if do in ("drop", "delay"):
            direction = a.get("direction", "out")
            if direction not in ("out", "in", "both"):
                raise FaultPlanError(f"{where}: 'direction' must be out, in or both, got {direction!r}")
            kw["direction"] = direction
            if "until" in a:
                kw["until"] = _int(a["until"], where, "until")
                if at is not None and kw["until"] <= at:
                    raise FaultPlanError(f"{where}: 'until' ({kw['until']}) must be after 'at' ({at})")
            need = "share" if do == "drop" else "seconds"
            if need not in a:
                raise FaultPlanError(f"{where}: do = \"{do}\" needs '{need}'")
            kw[need] = (_num(a["share"], where, "share", 0.0, 1.0) if do == "drop"
                        else _num(a["seconds"], where, "seconds", 0.0, 3600.0))
        actions.append(Action(do=do, at=at, at_seconds=at_s, robots=robots, random=rand, **kw))
    return FaultPlan(source, seed, actions)

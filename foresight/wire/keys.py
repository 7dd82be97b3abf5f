"""Key expressions: builders, the parser, and the cells a robot subscribes to.

Keys are scoped by a run id: ``swarm/<run>/...``. The state of the world at tick t is
published per spatial cell, ``swarm/<run>/cell/<cx>/<cy>``: one message per occupied cell
with the poses of the robots and the states of the obstacles in it (integer cell
coordinates, written as plain decimal integers, negative ones with a leading "-"). A robot
senses by subscribing to the cells that cover its sensing disk (`cells_covering`) and
applying the exact range itself. docs/protocol.md, sections 2 and 3.

A robot's whole sensing neighbourhood also comes in one message: the *view* of a cell,
``swarm/<run>/view/<cx>/<cy>``, published by the world for every cell that holds a robot,
with the states of every occupied cell of that cell's `view_block` (the cells any point of
the cell can sense). A robot subscribes to the view of its own cell only (protocol.md,
section 3a): on this machine a message costs per arrival, not per byte.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # types only: the key builders never need numpy at run time
    import numpy as np
    from numpy.typing import NDArray

from .errors import WireError

ROOT = "swarm"
ROLES = ("world", "robot", "orchestrator")
EVENTS = ("collision", "lost", "joined")
_RUN_RE = re.compile(r"[A-Za-z0-9_-]{1,64}")
_INT_RE = re.compile(r"0|-?[1-9][0-9]{0,9}")  # the builders' spelling: no "-0", no leading zeros
MAX_ID = 2**31 - 1  # ids (robots, obstacles) are in [0, MAX_ID], in keys and in payloads
MAX_CELL = 10**6  # cell coordinates are in [-MAX_CELL, MAX_CELL]

Cell = tuple[int, int]


def check_run_id(run: str) -> str:
    """`run` itself if it is a valid run id (`[A-Za-z0-9_-]{1,64}`); raises WireError otherwise."""
    if not isinstance(run, str) or not _RUN_RE.fullmatch(run):
        raise WireError(f"run id must match {_RUN_RE.pattern}, got {run!r}")
    return run


def _seg(i: int) -> str:
    return str(int(i))


def _key(run: str, *segs: str) -> str:
    """The one spelling of a key: swarm/<run>/<segs>."""
    return "/".join((ROOT, run, *segs))


def _cell(cell: Cell) -> str:
    """A cell's two segments, <cx>/<cy>."""
    return f"{_seg(cell[0])}/{_seg(cell[1])}"


def cell_key(run: str, cell: Cell) -> str:
    """The state of one cell at a tick (world -> observers, when it puts cell states); also the
    subscription key."""
    return _key(run, "cell", _cell(cell))


def cell_all(run: str) -> str:
    """Every cell's state (an observer of the whole run: the live view)."""
    return _key(run, "cell", "**")


def view_key(run: str, cell: Cell) -> str:
    """The view of one cell at a tick (world -> the robots in it): every occupied cell of
    its `view_block`; also the subscription key."""
    return _key(run, "view", _cell(cell))


def view_all(run: str) -> str:
    """Every cell's view (access rules, observers)."""
    return _key(run, "view", "**")


def pose_key(run: str, cell: Cell, rid: int) -> str:
    """A robot's own pose (realtime clock), under the cell it is in."""
    return _key(run, "pose", _cell(cell), _seg(rid))


def pose_sub(run: str, cell: Cell) -> str:
    """Every robot's pose under one cell (a subscription)."""
    return _key(run, "pose", _cell(cell), "*")


def pose_all(run: str) -> str:
    """Every pose of the run (the world's subscription; access rules)."""
    return _key(run, "pose", "**")


def tick_key(run: str) -> str:
    """The world's tick (world -> every node)."""
    return _key(run, "tick")


def move_key(run: str, rid: int) -> str:
    """Robot `rid`'s moves (robot -> world)."""
    return _key(run, "move", _seg(rid))


def move_sub(run: str) -> str:
    """Every robot's moves (the world's subscription)."""
    return _key(run, "move", "*")


def respawn_key(run: str, rid: int) -> str:
    """Respawn orders for robot `rid` (world -> that robot)."""
    return _key(run, "respawn", _seg(rid))


def ready_key(run: str, rid: int) -> str:
    """Robot `rid`'s readies after a respawn (robot -> world)."""
    return _key(run, "ready", _seg(rid))


def ready_sub(run: str) -> str:
    """Every robot's readies (the world's subscription)."""
    return _key(run, "ready", "*")


def join_key(run: str) -> str:
    """The world's join queryable (a robot asks it for an id)."""
    return _key(run, "join")


def alive_key(run: str, role: str, ident: int | str) -> str:
    """The liveliness token of one node of `role` (world and orchestrator use id 0);
    raises WireError for an unknown role."""
    if role not in ROLES:
        raise WireError(f"unknown role {role!r}")
    return _key(run, "alive", role, f"{ident}")


def alive_sub(run: str, role: str = "*") -> str:
    """The tokens of every node of `role` ("*": every role)."""
    return _key(run, "alive", role, "*")


def event_key(run: str, kind: str) -> str:
    """Where the world publishes events of `kind`; raises WireError for an unknown kind."""
    if kind not in EVENTS:
        raise WireError(f"unknown event {kind!r}")
    return _key(run, "event", kind)


def event_sub(run: str) -> str:
    """Every event of the run."""
    return _key(run, "event", "*")


def event_log_key(run: str) -> str:
    """The world's event log, a queryable: every event it has published, in order, by page
    (`event_query` -> `event_page`); an orchestrator catches up on what it missed."""
    return _key(run, "events", "log")


class Key(tuple[str, tuple[Any, ...]]):
    """A parsed key: (kind, args), e.g. ("cell", (cx, cy)), ("alive", ("robot", "3"))."""

    __slots__ = ()

    def __new__(cls, kind: str, args: tuple[Any, ...] = ()) -> Key:
        return super().__new__(cls, (kind, args))

    @property
    def kind(self) -> str:
        """The key's kind: "cell", "tick", "alive", ... ("event_log" for events/log)."""
        return self[0]

    @property
    def args(self) -> tuple[Any, ...]:
        """The kind's typed segments, e.g. (cx, cy) or (id,)."""
        return self[1]


def _int_seg(s: str, lo: int, hi: int, what: str) -> int:
    if not _INT_RE.fullmatch(s):
        raise WireError(f"{what}: not an integer segment: {s!r}")
    v = int(s)
    if not lo <= v <= hi:
        raise WireError(f"{what}: {v} out of range [{lo}, {hi}]")
    return v


class KeyCache:
    """parse_key with memory: a node sees the same few hundred keys every tick. Only keys
    that parse are remembered (garbage keys are parsed, and rejected, every time)."""

    def __init__(self, run: str, limit: int = 1 << 14) -> None:
        self.run, self.limit = run, limit
        self._known: dict[str, Key] = {}

    def parse(self, key: str) -> Key:
        """`parse_key(run, key)`, remembered (up to `limit` keys); raises WireError like it."""
        k = self._known.get(key)
        if k is None:
            k = parse_key(self.run, key)
            if len(self._known) < self.limit:
                self._known[key] = k
        return k


def parse_key(run: str, key: str) -> Key:
    """Split a concrete key of run `run` into its kind and typed arguments."""
    parts = str(key).split("/")
    if len(parts) < 3 or parts[0] != ROOT or parts[1] != run:
        raise WireError(f"key {key!r} is not under {ROOT}/{run}/")
    kind, rest = parts[2], parts[3:]
    if kind == "pose" and len(rest) == 3:
        return Key(kind, (_int_seg(rest[0], -MAX_CELL, MAX_CELL, "cell x"),
                          _int_seg(rest[1], -MAX_CELL, MAX_CELL, "cell y"), _int_seg(rest[2], 0, MAX_ID, "id")))
    if kind in ("cell", "view") and len(rest) == 2:
        return Key(kind, (_int_seg(rest[0], -MAX_CELL, MAX_CELL, "cell x"),
                          _int_seg(rest[1], -MAX_CELL, MAX_CELL, "cell y")))
    if kind in ("move", "respawn", "ready") and len(rest) == 1:
        return Key(kind, (_int_seg(rest[0], 0, MAX_ID, "id"),))
    if kind in ("tick", "join") and not rest:
        return Key(kind)
    if kind == "alive" and len(rest) == 2 and rest[0] in ROLES and rest[1]:
        return Key(kind, (rest[0], rest[1]))
    if kind == "event" and len(rest) == 1 and rest[0] in EVENTS:
        return Key(kind, (rest[0],))
    if kind == "events" and rest == ["log"]:
        return Key("event_log")
    raise WireError(f"unknown key layout {key!r}")


def cell_of(pos: Sequence[float] | NDArray[np.floating[Any]], size: float) -> Cell:
    """Integer cell (floor(x / size), floor(y / size)) of a position (2,)."""
    x, y = float(pos[0]), float(pos[1])
    return (math.floor(x / size), math.floor(y / size))


def cells_around(cell: Cell) -> list[Cell]:
    """The 3x3 block centred on `cell`: it covers a sensing disk when size >= range."""
    cx, cy = cell
    return [(cx + dx, cy + dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1)]


def cells_covering(pos: Sequence[float] | NDArray[np.floating[Any]], radius: float, size: float) -> list[Cell]:
    """Every cell whose square [cx s, (cx+1) s) x [cy s, (cy+1) s) comes within `radius` of
    pos (2,): the cells a disk of that radius touches, in (cx, cy) order. Conservative by a
    hair (1e-9 relative) so float rounding in `cell_of` can never leave a point of the disk
    outside the returned cells. At most 9 cells when size > radius (by more than the hair)."""
    x, y = float(pos[0]), float(pos[1])
    r = radius * (1.0 + 1e-9) + 1e-9 * size
    r2 = r * r
    out = []
    for cx in range(math.floor((x - r) / size), math.floor((x + r) / size) + 1):
        lo, hi = cx * size, (cx + 1) * size
        dx = lo - x if x < lo else (x - hi if x > hi else 0.0)
        for cy in range(math.floor((y - r) / size), math.floor((y + r) / size) + 1):
            lo, hi = cy * size, (cy + 1) * size
            dy = lo - y if y < lo else (y - hi if y > hi else 0.0)
            if dx * dx + dy * dy <= r2:
                out.append((cx, cy))
    return out


def view_block(cell: Cell, radius: float, size: float) -> list[Cell]:
    """Every cell whose square comes within `radius` of the square of `cell`, in (cx, cy)
    order: the union of `cells_covering(p, radius, size)` over every p in `cell` (a robot
    in the cell needs some of them, which depends on where in the cell it is). The 3x3
    block around `cell` when size > radius. Conservative by more than `cells_covering`'s
    hair (1e-8 relative), so rounding in `cell_of` near a cell's edge is covered too."""
    cx, cy = cell
    r = radius * (1.0 + 1e-8) + 1e-8 * size
    r2 = r * r
    k = math.floor(r / size) + 1  # cells beyond k squares away are farther than r
    out = []
    for dx in range(-k, k + 1):
        gx = max(abs(dx) - 1, 0) * size  # the gap between the two squares, per axis
        for dy in range(-k, k + 1):
            gy = max(abs(dy) - 1, 0) * size
            if gx * gx + gy * gy <= r2:
                out.append((cx + dx, cy + dy))
    return out

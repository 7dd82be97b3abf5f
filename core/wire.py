"""The wire: every key expression and every payload schema, versioned and validated.

Pure (msgpack + stdlib). docs/protocol.md is the prose version of this module.

Keys are scoped by a run id: ``swarm/<run>/...``. The state of the world at tick t is
published per spatial cell, ``swarm/<run>/cell/<cx>/<cy>``: one message per occupied cell
with the poses of the robots and the states of the obstacles in it (integer cell
coordinates, written as plain decimal integers, negative ones with a leading "-"). A robot
senses by subscribing to the cells that cover its sensing disk (`cells_covering`) and
applying the exact range itself.

Payloads are msgpack maps with string keys. Every one carries ``v`` (schema version),
``seq`` (the sender's message counter) and ``time`` (sender wall clock, s). Floats are
float64 (msgpack keeps them bit-exact); ints are plain ints. `decode` checks types,
sizes and finiteness and raises `WireError` and nothing else; unknown extra fields are
ignored (a newer minor sender), a different ``v`` is rejected. The hot kinds (cell, tick,
move) have hand-written validators: they run once per message on every node, every tick.
"""

from __future__ import annotations

import itertools
import math
import operator
import re
from collections.abc import Callable, Iterable
from typing import Any

import msgpack

__all__ = [
    "KINDS",
    "VERSION",
    "Key",
    "KeyCache",
    "SeqTracker",
    "WireError",
    "alive_key",
    "alive_sub",
    "cell_all",
    "cell_key",
    "cell_of",
    "cells_around",
    "cells_covering",
    "check_run_id",
    "decode",
    "encode",
    "event_key",
    "event_sub",
    "join_key",
    "move_key",
    "move_sub",
    "parse_key",
    "pose_all",
    "pose_key",
    "pose_sub",
    "ready_key",
    "ready_sub",
    "respawn_key",
    "tick_key",
]

VERSION = 2
ROOT = "swarm"
ROLES = ("world", "robot", "orchestrator")
EVENTS = ("collision", "lost", "joined")
_RUN_RE = re.compile(r"[A-Za-z0-9_-]{1,64}")
_INT_RE = re.compile(r"-?(0|[1-9][0-9]{0,9})")
_MAX_ID = 2**31 - 1
_MAX_CELL = 10**6


class WireError(ValueError):
    """A key or payload that does not follow the protocol."""


# ----------------------------------------------------------------------------- keys
Cell = tuple[int, int]


def check_run_id(run: str) -> str:
    if not isinstance(run, str) or not _RUN_RE.fullmatch(run):
        raise WireError(f"run id must match {_RUN_RE.pattern}, got {run!r}")
    return run


def _seg(i: int) -> str:
    return str(int(i))


def cell_key(run: str, cell: Cell) -> str:
    """The state of one cell at a tick (world -> robots); also the subscription key."""
    return f"{ROOT}/{run}/cell/{_seg(cell[0])}/{_seg(cell[1])}"


def cell_all(run: str) -> str:
    """Every cell's state (an observer of the whole run: the live view)."""
    return f"{ROOT}/{run}/cell/**"


def pose_key(run: str, cell: Cell, rid: int) -> str:
    """A robot's own pose (realtime clock), under the cell it is in."""
    return f"{ROOT}/{run}/pose/{_seg(cell[0])}/{_seg(cell[1])}/{_seg(rid)}"


def pose_sub(run: str, cell: Cell) -> str:
    return f"{ROOT}/{run}/pose/{_seg(cell[0])}/{_seg(cell[1])}/*"


def pose_all(run: str) -> str:
    return f"{ROOT}/{run}/pose/**"


def tick_key(run: str) -> str:
    return f"{ROOT}/{run}/tick"


def move_key(run: str, rid: int) -> str:
    return f"{ROOT}/{run}/move/{_seg(rid)}"


def move_sub(run: str) -> str:
    return f"{ROOT}/{run}/move/*"


def respawn_key(run: str, rid: int) -> str:
    return f"{ROOT}/{run}/respawn/{_seg(rid)}"


def ready_key(run: str, rid: int) -> str:
    return f"{ROOT}/{run}/ready/{_seg(rid)}"


def ready_sub(run: str) -> str:
    return f"{ROOT}/{run}/ready/*"


def join_key(run: str) -> str:
    return f"{ROOT}/{run}/join"


def alive_key(run: str, role: str, ident: int | str) -> str:
    if role not in ROLES:
        raise WireError(f"unknown role {role!r}")
    return f"{ROOT}/{run}/alive/{role}/{ident}"


def alive_sub(run: str, role: str = "*") -> str:
    return f"{ROOT}/{run}/alive/{role}/*"


def event_key(run: str, kind: str) -> str:
    if kind not in EVENTS:
        raise WireError(f"unknown event {kind!r}")
    return f"{ROOT}/{run}/event/{kind}"


def event_sub(run: str) -> str:
    return f"{ROOT}/{run}/event/*"


class Key(tuple):
    """A parsed key: (kind, args), e.g. ("cell", (cx, cy)), ("alive", ("robot", "3"))."""

    __slots__ = ()

    def __new__(cls, kind: str, args: tuple = ()):
        return super().__new__(cls, (kind, args))

    @property
    def kind(self) -> str:
        return self[0]

    @property
    def args(self) -> tuple:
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
        return Key(kind, (_int_seg(rest[0], -_MAX_CELL, _MAX_CELL, "cell x"),
                          _int_seg(rest[1], -_MAX_CELL, _MAX_CELL, "cell y"), _int_seg(rest[2], 0, _MAX_ID, "id")))
    if kind == "cell" and len(rest) == 2:
        return Key(kind, (_int_seg(rest[0], -_MAX_CELL, _MAX_CELL, "cell x"),
                          _int_seg(rest[1], -_MAX_CELL, _MAX_CELL, "cell y")))
    if kind in ("move", "respawn", "ready") and len(rest) == 1:
        return Key(kind, (_int_seg(rest[0], 0, _MAX_ID, "id"),))
    if kind in ("tick", "join") and not rest:
        return Key(kind)
    if kind == "alive" and len(rest) == 2 and rest[0] in ROLES and rest[1]:
        return Key(kind, (rest[0], rest[1]))
    if kind == "event" and len(rest) == 1 and rest[0] in EVENTS:
        return Key(kind, (rest[0],))
    raise WireError(f"unknown key layout {key!r}")


def cell_of(pos, size: float) -> Cell:
    """Integer cell (floor(x / size), floor(y / size)) of a position (2,)."""
    x, y = float(pos[0]), float(pos[1])
    return (math.floor(x / size), math.floor(y / size))


def cells_around(cell: Cell) -> list[Cell]:
    """The 3x3 block centred on `cell`: it covers a sensing disk when size >= range."""
    cx, cy = cell
    return [(cx + dx, cy + dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1)]


def cells_covering(pos, radius: float, size: float) -> list[Cell]:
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


# ------------------------------------------------------------------------- payloads
def _int(lo: int = 0, hi: int = 2**63 - 1) -> Callable[[Any], int]:
    def check(v: Any) -> int:
        if type(v) is not int or not lo <= v <= hi:  # bool is not an int on the wire
            raise WireError(f"expected an integer in [{lo}, {hi}], got {v!r}")
        return v
    return check


def _float(v: Any) -> float:
    if type(v) not in (float, int) or not math.isfinite(v):
        raise WireError(f"expected a finite number, got {v!r}")
    return float(v)


def _bool(v: Any) -> bool:
    if type(v) is not bool:
        raise WireError(f"expected a boolean, got {v!r}")
    return v


def _str(max_len: int = 256) -> Callable[[Any], str]:
    def check(v: Any) -> str:
        if type(v) is not str or len(v) > max_len:
            raise WireError(f"expected a string of at most {max_len} chars, got {v!r:.80}")
        return v
    return check


def _list(item: Callable[[Any], Any], max_len: int) -> Callable[[Any], list]:
    def check(v: Any) -> list:
        if type(v) not in (list, tuple) or len(v) > max_len:
            raise WireError(f"expected a list of at most {max_len} items, got {v!r:.80}")
        return [item(x) for x in v]
    return check


def _tuple(*items: Callable[[Any], Any]) -> Callable[[Any], tuple]:
    def check(v: Any) -> tuple:
        if type(v) not in (list, tuple) or len(v) != len(items):
            raise WireError(f"expected a list of {len(items)} items, got {v!r:.80}")
        return tuple(f(x) for f, x in zip(items, v, strict=True))
    return check


def _optional(f: Callable[[Any], Any]) -> Callable[[Any], Any]:
    return lambda v: None if v is None else f(v)


def _scalar(v: Any) -> Any:
    if type(v) in (bool, str) or (type(v) is int and abs(v) < 2**63):
        return v
    return _float(v)


def _config(v: Any) -> dict:
    """{section: {key: scalar}}: the structure of core.params.Config.to_dict()."""
    if type(v) is not dict or len(v) > 32:
        raise WireError("config must be a map of sections")
    out = {}
    for sec, body in v.items():
        if type(sec) is not str or type(body) is not dict or len(body) > 64:
            raise WireError(f"config section {sec!r} must be a map")
        out[sec] = {_str(64)(k): _scalar(x) for k, x in body.items()}
    return out


_MAX_LIST = 1 << 16
_FINITE = math.isfinite


def _places(v: Any) -> list:
    """[[id, x, y], ...] with strictly ascending ids."""
    if type(v) is not list or len(v) > _MAX_LIST:
        raise WireError(f"expected a list of [id, x, y], got {v!r:.80}")
    last = -1
    for e in v:
        if type(e) is not list or len(e) != 3:
            raise WireError(f"expected [id, x, y], got {e!r:.80}")
        i, x, y = e
        if type(i) is not int or not last < i <= _MAX_ID:
            raise WireError(f"expected ids in strictly ascending order in [0, {_MAX_ID}], got {i!r} after {last}")
        if type(x) not in _NUM_T or type(y) not in _NUM_T or not (_FINITE(x) and _FINITE(y)):
            raise WireError(f"expected a finite number, got {e!r:.80}")
        last = i
    return v


# The hot paths check whole lists with C-level passes (set(map(type, ...)), map(...)):
# a robot decodes about ten of these per tick, every tick.
_INT_T = frozenset((int,))
_NUM_T = frozenset((int, float))


def _ids(v: Any) -> list:
    """A list of ids in [0, 2^31 - 1]."""
    if type(v) is not list or len(v) > _MAX_LIST:
        raise WireError(f"expected a list of ids, got {v!r:.80}")
    if v and (not set(map(type, v)) <= _INT_T or min(v) < 0 or max(v) > _MAX_ID):
        raise WireError(f"expected integers in [0, {_MAX_ID}], got {v!r:.80}")
    return v


def _ascending_ids(v: Any) -> list:
    _ids(v)
    if not all(map(operator.lt, v, itertools.islice(v, 1, None))):
        raise WireError(f"expected ids in strictly ascending order, got {v!r:.80}")
    return v


def _coords(v: Any) -> list:
    """A flat list of finite numbers [x0, y0, x1, y1, ...]."""
    if type(v) is not list or len(v) > 2 * _MAX_LIST or len(v) % 2:
        raise WireError(f"expected a flat list of x, y pairs, got {v!r:.80}")
    if v and (not set(map(type, v)) <= _NUM_T or not all(map(_FINITE, v))):
        raise WireError(f"expected finite numbers, got {v!r:.80}")
    return v


def _cells(v: Any) -> list:
    """The tick's [[cx, cy, [robot ids], [obstacle ids]], ...]."""
    if type(v) is not list or len(v) > _MAX_LIST:
        raise WireError(f"expected a list of cells, got {v!r:.80}")
    lo, hi = -_MAX_CELL, _MAX_CELL
    for e in v:
        if type(e) is not list or len(e) != 4:
            raise WireError(f"expected [cx, cy, [robot ids], [obstacle ids]], got {e!r:.80}")
        cx, cy, rob, obs = e
        if type(cx) is not int or type(cy) is not int or not (lo <= cx <= hi and lo <= cy <= hi):
            raise WireError(f"expected integer cell coordinates in [{lo}, {hi}], got {e!r:.80}")
        _ids(rob)
        _ids(obs)
    return v


def _cell_post(msg: dict[str, Any]) -> None:
    if len(msg["robot_xy"]) != 2 * len(msg["robots"]) or len(msg["obstacle_xy"]) != 2 * len(msg["obstacles"]):
        raise WireError("cell: need one x, y pair per robot and per obstacle")
    if "robot_time" in msg and len(msg["robot_time"]) != len(msg["robots"]):
        raise WireError("cell: need one robot_time per robot")


def _times(v: Any) -> list:
    """A list of finite numbers (sender clocks, s)."""
    if type(v) is not list or len(v) > _MAX_LIST:
        raise WireError(f"expected a list of times, got {v!r:.80}")
    if v and (not set(map(type, v)) <= _NUM_T or not all(map(_FINITE, v))):
        raise WireError(f"expected finite numbers, got {v!r:.80}")
    return v


def _vec2(v: Any) -> list:
    if type(v) is not list or len(v) != 2:
        raise WireError(f"expected a list of 2 items, got {v!r:.80}")
    x, y = v
    if type(x) not in (float, int) or type(y) not in (float, int) or not (_FINITE(x) and _FINITE(y)):
        raise WireError(f"expected a finite number, got {v!r:.80}")
    return v


_ID = _int(0, _MAX_ID)
_CELLC = _int(-_MAX_CELL, _MAX_CELL)
_T = _int(0, 2**40)
_VEC2 = _vec2

# kind -> (max payload bytes, {field: checker}); v, seq and time are common to all.
_SCHEMAS: dict[str, tuple[int, dict[str, Callable[[Any], Any]]]] = {
    # the world's state of one cell at tick t, on cell_key: the robots and obstacles in it;
    # sent for every occupied cell before the tick itself (realtime: t is the world period,
    # and with relay the robots carry their pose sample times, optional field robot_time)
    # ids ascending, positions as a flat [x0, y0, x1, y1, ...] in the same order
    "cell": (1 << 20, {"t": _T, "cx": _CELLC, "cy": _CELLC, "robots": _ascending_ids, "robot_xy": _coords,
                       "obstacles": _ascending_ids, "obstacle_xy": _coords}),
    # the world's tick: who is in which cell, who starts a new life at t; end=True: run over
    "tick": (1 << 22, {"t": _T, "end": _bool, "cells": _cells, "respawns": _places}),
    # a robot's decided position for tick t + 1 (before the collision judge)
    "move": (256, {"t": _T, "id": _ID, "pos": _VEC2}),
    # world -> robot: your new life starts at pos at tick t; reply with "ready"
    "respawn": (256, {"t": _T, "id": _ID, "pos": _VEC2}),
    "ready": (256, {"t": _T, "id": _ID}),
    "join_request": (1024, {"want": _optional(_ID), "pid": _int(0, 2**31), "host": _str(128)}),
    "join_reply": (1 << 16, {
        "ok": _bool, "error": _str(512), "id": _ID, "pos": _VEC2, "t": _T,
        "m": _int(0, _MAX_LIST), "cell_size": _float, "config": _config,
        "pose_deadline": _float, "steps": _T,
    }),
    # realtime clock: a robot's own pose, sampled at `time` (its wall clock), on pose_key;
    # t counts its control periods, life its lives (1 + respawns)
    "pose": (256, {"t": _T, "id": _ID, "pos": _VEC2, "life": _int(1, 2**31)}),
    "collision": (512, {"tick": _T, "robot": _ID, "obstacle": _ID, "pos": _VEC2}),
    "lost": (512, {"tick": _T, "robot": _ID, "reason": _str(64)}),
    "joined": (512, {"tick": _T, "robot": _ID, "pos": _VEC2}),
}
KINDS = tuple(_SCHEMAS)
_COMMON = {"v": _int(0, 2**31), "seq": _int(), "time": _float}
_CHECKS = {kind: tuple((_COMMON | fields).items()) for kind, (_, fields) in _SCHEMAS.items()}
_LIMITS = {kind: limit for kind, (limit, _) in _SCHEMAS.items()}
_POST: dict[str, Callable[[dict[str, Any]], None]] = {"cell": _cell_post}  # checks across fields
_TICK_REST = tuple((k, c) for k, c in _CHECKS["tick"] if k != "cells")
# fields a sender may add without a new version: checked when present
_OPTIONAL: dict[str, dict[str, Callable[[Any], Any]]] = {
    # the clock of the run (absent: lockstep); realtime: control rate (Hz) and how long a
    # neighbour's pose stays valid (s)
    "join_reply": {"clock": lambda v: _choice(v, ("lockstep", "realtime")), "rate": _float, "expire": _float,
                   # realtime: True when the world relays the robots' poses in its cell states
                   # (robots then read each other from the cells, not from the pose keys)
                   "relay": _bool},
    # realtime relay: each robot's pose sample time (its own clock), in `robots` order
    "cell": {"robot_time": _times},
}


def _choice(v: Any, allowed: tuple[str, ...]) -> str:
    if v not in allowed:
        raise WireError(f"expected one of {allowed}, got {v!r:.80}")
    return v


def _fast_cell(msg: Any) -> dict[str, Any] | None:
    """The `cell` validator, written out (every robot decodes ~10 per tick). None: not
    obviously valid; the generic path then finds and names the problem."""
    try:
        if (type(msg) is not dict or msg["v"] != VERSION or type(msg["v"]) is not int
                or type(msg["seq"]) is not int or not 0 <= msg["seq"] < 2**63
                or type(msg["time"]) not in _NUM_T or not _FINITE(msg["time"])):
            return None
        t, cx, cy = msg["t"], msg["cx"], msg["cy"]
        if (type(t) is not int or type(cx) is not int or type(cy) is not int or not 0 <= t <= 2**40
                or not -_MAX_CELL <= cx <= _MAX_CELL or not -_MAX_CELL <= cy <= _MAX_CELL):
            return None
        for ids_key, xy_key in (("robots", "robot_xy"), ("obstacles", "obstacle_xy")):
            ids, xy = msg[ids_key], msg[xy_key]
            if type(ids) is not list or type(xy) is not list or len(xy) != 2 * len(ids) or len(ids) > _MAX_LIST:
                return None
            if ids and (not set(map(type, ids)) <= _INT_T or ids[0] < 0 or ids[-1] > _MAX_ID
                        or not all(map(operator.lt, ids, itertools.islice(ids, 1, None)))
                        or not set(map(type, xy)) <= _NUM_T or not all(map(_FINITE, xy))):
                return None
        out = {k: msg[k] for k in _CELL_FIELDS}
        if "robot_time" in msg:
            rt = msg["robot_time"]
            if (type(rt) is not list or len(rt) != len(out["robots"])
                    or (rt and (not set(map(type, rt)) <= _NUM_T or not all(map(_FINITE, rt))))):
                return None
            out["robot_time"] = rt
    except (KeyError, TypeError):
        return None
    return out


_CELL_FIELDS = ("v", "seq", "time", "t", "cx", "cy", "robots", "robot_xy", "obstacles", "obstacle_xy")


def _fast_tick(msg: Any) -> dict[str, Any] | None:
    """The `tick` validator for its big field, `cells`, checked in a few C-level passes."""
    try:
        cells = msg["cells"]
        if type(cells) is not list or len(cells) > _MAX_LIST or not set(map(type, cells)) <= _LIST_T:
            return None
        if cells:
            if set(map(len, cells)) != {4}:
                return None
            cx, cy, rob, obs = zip(*cells, strict=True)
            if (not set(map(type, cx)) <= _INT_T or not set(map(type, cy)) <= _INT_T
                    or min(cx) < -_MAX_CELL or max(cx) > _MAX_CELL or min(cy) < -_MAX_CELL or max(cy) > _MAX_CELL
                    or not set(map(type, rob)) <= _LIST_T or not set(map(type, obs)) <= _LIST_T):
                return None
            ids = list(itertools.chain.from_iterable(rob + obs))
            if ids and (not set(map(type, ids)) <= _INT_T or min(ids) < 0 or max(ids) > _MAX_ID):
                return None
        rest = {k: msg[k] for k in ("v", "seq", "time", "t", "end", "respawns")}
    except (KeyError, TypeError, ValueError):
        return None
    out = _generic("tick", rest, _TICK_REST)
    out["cells"] = cells
    return out


_LIST_T = frozenset((list,))
_FAST: dict[str, Callable[[Any], dict[str, Any] | None]] = {"cell": _fast_cell, "tick": _fast_tick}


def _validate(kind: str, msg: Any) -> dict[str, Any]:
    fast = _FAST.get(kind)
    if fast is not None and (out := fast(msg)) is not None:
        return out
    try:
        checks = _CHECKS[kind]
    except KeyError:
        raise WireError(f"unknown message kind {kind!r}") from None
    return _generic(kind, msg, checks)


def _generic(kind: str, msg: Any, checks) -> dict[str, Any]:
    if type(msg) is not dict:
        raise WireError(f"{kind}: payload must be a map, got {type(msg).__name__}")
    if type(msg.get("v")) is not int or msg["v"] != VERSION:
        raise WireError(f"{kind}: unsupported version {msg.get('v')!r} (this node speaks {VERSION})")
    out: dict[str, Any] = {}
    for name, check in checks:
        try:
            value = msg[name]
        except KeyError:
            raise WireError(f"{kind}: missing field {name!r}") from None
        try:
            out[name] = check(value)
        except WireError as e:
            raise WireError(f"{kind}.{name}: {e}") from None
    for name, check in _OPTIONAL.get(kind, {}).items():
        if name in msg:
            try:
                out[name] = check(msg[name])
            except WireError as e:
                raise WireError(f"{kind}.{name}: {e}") from None
    post = _POST.get(kind)
    if post is not None:
        post(out)
    return out


def encode(kind: str, *, seq: int, time: float, **fields: Any) -> bytes:
    """Build and validate a payload; numpy scalars/arrays become plain floats and ints."""
    msg = {"v": VERSION, "seq": _plain(seq), "time": _plain(time), **{k: _plain(v) for k, v in fields.items()}}
    _validate(kind, msg)
    data = msgpack.packb(msg, use_bin_type=True)
    if len(data) > _LIMITS[kind]:
        raise WireError(f"{kind}: {len(data)} bytes exceeds the limit {_LIMITS[kind]}")
    return data


def decode(kind: str, data: bytes) -> dict[str, Any]:
    """Parse and validate one payload of `kind`; raises WireError on anything wrong."""
    limit = _LIMITS.get(kind)
    if limit is None:
        raise WireError(f"unknown message kind {kind!r}")
    if not isinstance(data, bytes | bytearray | memoryview):
        raise WireError(f"{kind}: payload must be bytes")
    if len(data) > limit:
        raise WireError(f"{kind}: {len(data)} bytes exceeds the limit {limit}")
    try:
        msg = msgpack.unpackb(data, raw=False, strict_map_key=True)
    except Exception as e:  # msgpack raises several unrelated types for garbage
        raise WireError(f"{kind}: not valid msgpack: {type(e).__name__}: {e}") from None
    return _validate(kind, msg)


_PLAIN = frozenset((int, float, str, bool, type(None)))


def _plain(v: Any) -> Any:
    """numpy -> Python, so msgpack writes float64 / int and the validators see plain types."""
    t = type(v)
    if t in _PLAIN:
        return v
    if t is list and set(map(type, v)) <= _PLAIN:  # already plain: no copy (the common case)
        return v
    if hasattr(v, "tolist"):  # numpy arrays and scalars (np.float64 included)
        return v.tolist()
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_plain(x) for x in v]
    return v


class SeqTracker:
    """Drops duplicates and reordered messages: per sender, seq must increase."""

    def __init__(self) -> None:
        self.last: dict[Any, int] = {}
        self.dropped = 0

    def accept(self, sender: Any, seq: int) -> bool:
        last = self.last.get(sender)
        if last is not None and seq <= last:
            self.dropped += 1
            return False
        self.last[sender] = seq
        return True

    def forget(self, senders: Iterable[Any]) -> None:
        for s in senders:
            self.last.pop(s, None)

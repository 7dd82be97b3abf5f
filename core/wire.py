"""The wire: every key expression and every payload schema, versioned and validated.

Pure (msgpack + stdlib + numpy). docs/protocol.md is the prose version of this module.

Keys are scoped by a run id: ``swarm/<run>/...``. Poses and obstacle states go under
spatial cells ``swarm/<run>/robot/<cx>/<cy>/<id>`` with integer cell coordinates (written
as plain decimal integers, negative ones with a leading "-"), so a robot senses by naming
the 3x3 block of cells around its own (cell size >= sensing range).

Payloads are msgpack maps with string keys. Every one carries ``v`` (schema version),
``seq`` (the sender's message counter) and ``time`` (sender wall clock, s). Floats are
float64 (msgpack keeps them bit-exact); ints are plain ints. `decode` checks types,
sizes and finiteness and raises `WireError` and nothing else; unknown extra fields are
ignored (a newer minor sender), a different ``v`` is rejected.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable
from typing import Any

import msgpack

__all__ = [
    "KINDS",
    "VERSION",
    "Key",
    "SeqTracker",
    "WireError",
    "alive_key",
    "alive_sub",
    "cell_of",
    "cells_around",
    "check_run_id",
    "decode",
    "encode",
    "event_key",
    "event_sub",
    "join_key",
    "move_key",
    "move_sub",
    "obstacle_cell_sub",
    "obstacle_key",
    "parse_key",
    "ready_key",
    "ready_sub",
    "respawn_key",
    "robot_cell_sub",
    "robot_key",
    "tick_key",
]

VERSION = 1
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


def robot_key(run: str, cell: Cell, rid: int) -> str:
    return f"{ROOT}/{run}/robot/{_seg(cell[0])}/{_seg(cell[1])}/{_seg(rid)}"


def robot_cell_sub(run: str, cell: Cell) -> str:
    return f"{ROOT}/{run}/robot/{_seg(cell[0])}/{_seg(cell[1])}/*"


def obstacle_key(run: str, cell: Cell, oid: int) -> str:
    return f"{ROOT}/{run}/obstacle/{_seg(cell[0])}/{_seg(cell[1])}/{_seg(oid)}"


def obstacle_cell_sub(run: str, cell: Cell) -> str:
    return f"{ROOT}/{run}/obstacle/{_seg(cell[0])}/{_seg(cell[1])}/*"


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
    """A parsed key: (kind, args), e.g. ("robot", (cx, cy, id)), ("alive", ("robot", "3"))."""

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


def parse_key(run: str, key: str) -> Key:
    """Split a concrete key of run `run` into its kind and typed arguments."""
    parts = str(key).split("/")
    if len(parts) < 3 or parts[0] != ROOT or parts[1] != run:
        raise WireError(f"key {key!r} is not under {ROOT}/{run}/")
    kind, rest = parts[2], parts[3:]
    if kind in ("robot", "obstacle") and len(rest) == 3:
        cx = _int_seg(rest[0], -_MAX_CELL, _MAX_CELL, "cell x")
        cy = _int_seg(rest[1], -_MAX_CELL, _MAX_CELL, "cell y")
        return Key(kind, (cx, cy, _int_seg(rest[2], 0, _MAX_ID, "id")))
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


_ID = _int(0, _MAX_ID)
_CELLC = _int(-_MAX_CELL, _MAX_CELL)
_T = _int(0, 2**40)
_VEC2 = _tuple(_float, _float)
_PLACE = _tuple(_ID, _float, _float)  # [id, x, y]
_MAX_LIST = 1 << 16

# kind -> (max payload bytes, {field: checker}); v, seq and time are common to all.
_SCHEMAS: dict[str, tuple[int, dict[str, Callable[[Any], Any]]]] = {
    # a robot's pose for tick t, on robot_key(cell of pos)
    "pose": (256, {"t": _T, "id": _ID, "pos": _VEC2}),
    # an obstacle's state at tick t, on obstacle_key(cell of pos)
    "obstacle": (256, {"t": _T, "id": _ID, "pos": _VEC2}),
    # the world's tick: who is in which cell, who respawned/was placed; end=True: run over
    "tick": (1 << 22, {
        "t": _T, "end": _bool,
        "cells": _list(_tuple(_CELLC, _CELLC, _list(_ID, _MAX_LIST), _list(_ID, _MAX_LIST)), _MAX_LIST),
        "respawns": _list(_PLACE, _MAX_LIST), "place": _list(_PLACE, _MAX_LIST),
    }),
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
    "collision": (512, {"tick": _T, "robot": _ID, "obstacle": _ID, "pos": _VEC2}),
    "lost": (512, {"tick": _T, "robot": _ID, "reason": _str(64)}),
    "joined": (512, {"tick": _T, "robot": _ID, "pos": _VEC2}),
}
KINDS = tuple(_SCHEMAS)
_COMMON = {"v": _int(0, 2**31), "seq": _int(), "time": _float}


def _validate(kind: str, msg: Any) -> dict[str, Any]:
    try:
        _, fields = _SCHEMAS[kind]
    except KeyError:
        raise WireError(f"unknown message kind {kind!r}") from None
    if type(msg) is not dict:
        raise WireError(f"{kind}: payload must be a map, got {type(msg).__name__}")
    if type(msg.get("v")) is not int or msg["v"] != VERSION:
        raise WireError(f"{kind}: unsupported version {msg.get('v')!r} (this node speaks {VERSION})")
    out: dict[str, Any] = {}
    for name, check in (_COMMON | fields).items():
        if name not in msg:
            raise WireError(f"{kind}: missing field {name!r}")
        try:
            out[name] = check(msg[name])
        except WireError as e:
            raise WireError(f"{kind}.{name}: {e}") from None
    return out


def encode(kind: str, *, seq: int, time: float, **fields: Any) -> bytes:
    """Build and validate a payload; numpy scalars/arrays become plain floats and ints."""
    msg = {"v": VERSION, **{k: _plain(v) for k, v in {"seq": seq, "time": time, **fields}.items()}}
    _validate(kind, msg)
    data = msgpack.packb(msg, use_bin_type=True)
    if len(data) > _SCHEMAS[kind][0]:
        raise WireError(f"{kind}: {len(data)} bytes exceeds the limit {_SCHEMAS[kind][0]}")
    return data


def decode(kind: str, data: bytes) -> dict[str, Any]:
    """Parse and validate one payload of `kind`; raises WireError on anything wrong."""
    if kind not in _SCHEMAS:
        raise WireError(f"unknown message kind {kind!r}")
    limit = _SCHEMAS[kind][0]
    if not isinstance(data, bytes | bytearray | memoryview):
        raise WireError(f"{kind}: payload must be bytes")
    if len(data) > limit:
        raise WireError(f"{kind}: {len(data)} bytes exceeds the limit {limit}")
    try:
        msg = msgpack.unpackb(data, raw=False, strict_map_key=True)
    except Exception as e:  # msgpack raises several unrelated types for garbage
        raise WireError(f"{kind}: not valid msgpack: {type(e).__name__}: {e}") from None
    return _validate(kind, msg)


def _plain(v: Any) -> Any:
    """numpy -> Python, so msgpack writes float64 / int and the validators see plain types."""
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

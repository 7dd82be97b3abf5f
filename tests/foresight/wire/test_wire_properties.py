"""Properties of the wire, for every message kind and every key parser.

(a) any bytes, any msgpack value, and hostile msgpack built from valid messages (a field
    replaced by junk or by a value at or just past its bounds, dropped, added, a nested
    element swapped, a list reversed, the version changed, the bytes cut or flipped) either
    decode or raise WireError, never anything else; and they decode exactly when `_valid`
    accepts them, into what was sent. `_valid` is docs/protocol.md sections 4 and 5 written
    out independently of foresight.wire (SPEC below), so the schemas' bounds are checked against
    the document's, not against themselves; every bound is also tried one by one;
(b) any valid message encodes into the bytes msgpack-python writes for it (the encoder
    the wire had before msgspec) and decodes back to itself, types and float bits included
    (a row, the fixed-length array of mixed types in a view, a tick or an event page, comes
    back as its schema's named tuple);
(c) every key parser: any string parses into a key that builds back into the same string,
    or raises WireError.
"""

from __future__ import annotations

import itertools
import math
import struct
from collections.abc import Callable
from typing import Any

import msgpack
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from foresight import wire

MAX_ID, MAX_CELL, MAX_LIST = 2**31 - 1, 10**6, 1 << 16


def _examples(n: int) -> settings:
    """Modest counts: the whole file runs in about 15 s of CPU. tests/conftest.py makes
    every run draw the same examples."""
    return settings(max_examples=n, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# ------------------------------------------------ the protocol's rules, independently
class Rule:
    """One field's rule in docs/protocol.md: `ok` judges a value, `edges` lists values
    at and just past its bounds (some valid, some not: `ok` says which)."""

    def ok(self, v: Any) -> bool:
        raise NotImplementedError

    def edges(self) -> list[Any]:
        raise NotImplementedError

    def small_edges(self) -> list[Any]:
        """The edges but the lists of 2^16 items (those are for the one-by-one test)."""
        return [e for e in self.edges() if not (type(e) is list and len(e) > 64)]


class Int(Rule):
    def __init__(self, lo: int, hi: int) -> None:
        self.lo, self.hi = lo, hi

    def ok(self, v: Any) -> bool:
        return type(v) is int and self.lo <= v <= self.hi

    def edges(self) -> list[Any]:
        out = [self.lo, self.hi, self.lo - 1, self.hi + 1, True, float(self.lo), None]
        return [v for v in out if type(v) is not int or -(2**63) <= v < 2**64]  # what msgpack can carry


class Num(Rule):  # a finite float; an int will do
    def ok(self, v: Any) -> bool:
        return type(v) in (int, float) and math.isfinite(v)

    def edges(self) -> list[Any]:
        return [0, -0.0, 5e-324, 1.7976931348623157e308, -(2**63), 2**64 - 1, math.nan, math.inf, -math.inf,
                True, "1.0", None]


class Bool(Rule):
    def ok(self, v: Any) -> bool:
        return type(v) is bool

    def edges(self) -> list[Any]:
        return [True, False, 0, 1, None, "true"]


class Str(Rule):  # at most n characters
    def __init__(self, n: int | None) -> None:
        self.n = n

    def ok(self, v: Any) -> bool:
        return type(v) is str and (self.n is None or len(v) <= self.n)

    def edges(self) -> list[Any]:
        n = self.n or 300
        return ["", "x" * n, "é" * n, "x" * (n + 1), "😀" * (n + 1), b"x", 1, None]


class Bytes(Rule):  # msgpack bin, at most n bytes
    def __init__(self, n: int) -> None:
        self.n = n

    def ok(self, v: Any) -> bool:
        return type(v) is bytes and len(v) <= self.n

    def edges(self) -> list[Any]:
        return [b"", b"x" * self.n, b"x" * (self.n + 1), "x", 1, None]


class Choice(Rule):
    def __init__(self, *values: str) -> None:
        self.values = values

    def ok(self, v: Any) -> bool:
        return type(v) is str and v in self.values

    def edges(self) -> list[Any]:
        return [*self.values, "sundial", self.values[0].upper(), 1, None]


class Maybe(Rule):  # the rule, or nil
    def __init__(self, rule: Rule) -> None:
        self.rule = rule

    def ok(self, v: Any) -> bool:
        return v is None or self.rule.ok(v)

    def edges(self) -> list[Any]:
        return [None, *self.rule.edges()]


class List(Rule):  # at most n items, each following `item`
    def __init__(self, item: Rule, n: int) -> None:
        self.item, self.n = item, n

    def ok(self, v: Any) -> bool:
        return type(v) is list and len(v) <= self.n and all(map(self.item.ok, v))

    def edges(self) -> list[Any]:
        fine = next(e for e in self.item.edges() if self.item.ok(e))
        return [[], [fine] * self.n, [fine] * (self.n + 1), *([e] for e in self.item.small_edges()), "x",
                {"0": fine}]


class Entry(Rule):  # a list of exactly these items
    def __init__(self, *items: Rule) -> None:
        self.items = items

    def ok(self, v: Any) -> bool:
        return type(v) is list and len(v) == len(self.items) and all(r.ok(x) for r, x in zip(self.items, v))

    def edges(self) -> list[Any]:
        fine = [next(e for e in r.edges() if r.ok(e)) for r in self.items]
        out = [fine, fine[:-1], [*fine, fine[-1]], tuple(fine)]
        for i, r in enumerate(self.items):
            out += [[*fine[:i], e, *fine[i + 1:]] for e in r.small_edges()]
        return out


class Config(Rule):
    """foresight.core.params.Config.to_dict(): at most 32 sections of at most 64 scalars, keys of
    at most 64 characters; ints are int64 but for -2^63."""

    SCALAR = (Bool(), Str(None), Int(-(2**63) + 1, 2**63 - 1), Num())

    def ok(self, v: Any) -> bool:
        return type(v) is dict and len(v) <= 32 and all(
            type(s) is str and type(b) is dict and len(b) <= 64
            and all(Str(64).ok(k) and self._scalar(x) for k, x in b.items()) for s, b in v.items())

    def _scalar(self, x: Any) -> bool:
        return type(x) in (bool, str) or self.SCALAR[2].ok(x) or (type(x) is float and math.isfinite(x))

    def edges(self) -> list[Any]:
        out: list[Any] = [{}, {"run": {}}, {f"s{i}": {} for i in range(32)}, {f"s{i}": {} for i in range(33)},
                          {"run": {f"k{i}": 1 for i in range(64)}}, {"run": {f"k{i}": 1 for i in range(65)}},
                          {"run": {"k" * 64: 1}}, {"run": {"k" * 65: 1}}, {"run": []}, [], {"run": {"a": None}},
                          {"run": {"a": [1]}}, {"run": {"a": {"b": 1}}}, {"run": {"a": b"x"}}]
        out += [{"run": {"a": e}} for r in self.SCALAR for e in r.edges()]
        return out


ID, CELLC, T = Int(0, MAX_ID), Int(-MAX_CELL, MAX_CELL), Int(0, 2**40)
IDS, VEC2, NUM = List(ID, MAX_LIST), Entry(Num(), Num()), Num()
COMMON = {"v": Int(2, 2), "seq": Int(0, 2**63 - 1), "time": NUM}


def _asc(ids: list[int]) -> bool:
    return all(a < b for a, b in itertools.pairwise(ids))


def _pairs(m: dict) -> bool:
    return (len(m["robot_xy"]) == 2 * len(m["robots"]) and len(m["obstacle_xy"]) == 2 * len(m["obstacles"])
            and _asc(m["robots"]) and _asc(m["obstacles"])
            and ("robot_time" not in m or len(m["robot_time"]) == len(m["robots"])))


def _anything(m: dict) -> bool:
    return True


def _view_ok(m: dict) -> bool:
    cells, times = m["cells"], m.get("robot_time")
    return (all(len(c[3]) == 2 * len(c[2]) and len(c[5]) == 2 * len(c[4]) and _asc(c[2]) and _asc(c[4])
                for c in cells)
            and all(tuple(a[:2]) < tuple(b[:2]) for a, b in itertools.pairwise(cells))
            and (times is None or (len(times) == len(cells) and all(len(ts) == len(c[2])
                                                                   for ts, c in zip(times, cells)))))


def _in_log(m: dict) -> bool:  # a page's events are entries of the log: since + len <= total
    return not m["events"] or m["since"] + len(m["events"]) <= m["total"]


EVENT = Choice("collision", "lost", "joined")


# kind -> (max bytes, required fields, optional fields, check across fields): docs/protocol.md section 5
SPEC: dict[str, tuple[int, dict[str, Rule], dict[str, Rule], Callable[[dict], bool]]] = {
    "cell": (1 << 20, {"t": T, "cx": CELLC, "cy": CELLC, "robots": IDS, "robot_xy": List(NUM, 2 * MAX_LIST),
                       "obstacles": IDS, "obstacle_xy": List(NUM, 2 * MAX_LIST)},
             {"robot_time": List(NUM, MAX_LIST)}, _pairs),
    "view": (1 << 22, {"t": T, "cx": CELLC, "cy": CELLC,
                       "cells": List(Entry(CELLC, CELLC, IDS, List(NUM, 2 * MAX_LIST), IDS, List(NUM, 2 * MAX_LIST)),
                                     MAX_LIST)},
             {"robot_time": List(List(NUM, MAX_LIST), MAX_LIST)}, _view_ok),
    "tick": (1 << 22, {"t": T, "end": Bool(), "cells": List(Entry(CELLC, CELLC, IDS, IDS), MAX_LIST),
                       "respawns": List(Entry(ID, NUM, NUM), MAX_LIST)}, {},
             lambda m: _asc([r[0] for r in m["respawns"]])),
    "move": (256, {"t": T, "id": ID, "pos": VEC2}, {}, _anything),
    "respawn": (256, {"t": T, "id": ID, "pos": VEC2}, {}, _anything),
    "ready": (256, {"t": T, "id": ID}, {}, _anything),
    "join_request": (1024, {"want": Maybe(ID), "pid": Int(0, 2**31), "host": Str(128)}, {}, _anything),
    "join_reply": (1 << 16, {"ok": Bool(), "error": Str(512), "id": ID, "pos": VEC2, "t": T, "m": Int(0, MAX_LIST),
                             "cell_size": NUM, "config": Config(), "pose_deadline": NUM, "steps": T},
                   {"clock": Choice("lockstep", "realtime"), "rate": NUM, "expire": NUM, "relay": Bool()}, _anything),
    "pose": (256, {"t": T, "id": ID, "pos": VEC2, "life": Int(1, 2**31)}, {}, _anything),
    "collision": (512, {"tick": T, "robot": ID, "obstacle": ID, "pos": VEC2}, {}, _anything),
    "lost": (512, {"tick": T, "robot": ID, "reason": Str(64)}, {}, _anything),
    "joined": (512, {"tick": T, "robot": ID, "pos": VEC2}, {}, _anything),
    "event_query": (256, {"since": T, "limit": Int(1, 256)}, {}, _anything),
    "event_page": (1 << 18, {"since": T, "total": T, "events": List(Entry(EVENT, Bytes(512)), 256)}, {}, _in_log),
}


def _valid(kind: str, msg: Any, size: int) -> bool:
    """docs/protocol.md's verdict on a decoded msgpack object of `size` bytes."""
    limit, req, opt, across = SPEC[kind]
    if size > limit or type(msg) is not dict or not all(type(k) is str for k in msg):
        return False
    if not all(name in msg and rule.ok(msg[name]) for name, rule in (COMMON | req).items()):
        return False
    return all(rule.ok(msg[name]) for name, rule in opt.items() if name in msg) and across(msg)


def _expected(kind: str, msg: dict) -> dict:
    """What decode returns for a valid msg: its schema's fields; ints where floats go
    become floats (scalars and list items alike)."""
    _, req, opt, _ = SPEC[kind]
    return {k: v for k, v in msg.items() if k in COMMON or k in req or k in opt}


# the named tuples rows decode into (each of its own length: the length names the row)
ROWS = (wire.CellState, wire.TickCell, wire.Respawn, wire.LogEntry)


def _same(a: Any, b: Any) -> bool:
    """Equal, with equal types and float bits (-0.0 is not 0.0); a row sent as a list
    comes back as a named tuple."""
    if type(a) in ROWS and type(b) is list:
        return len(a) == len(b) and all(map(_same, a, b))
    if type(a) is not type(b):
        return False
    if type(a) is float:
        return struct.pack("<d", a) == struct.pack("<d", b)
    if type(a) is list:
        return len(a) == len(b) and all(map(_same, a, b))
    if type(a) is dict:
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    return a == b


def _decoded_as(got: Any, sent: Any) -> bool:
    """`_same`, except that an int sent where a float goes comes back as that float."""
    if type(got) is float and type(sent) is int:
        return got == float(sent)  # rounded as any int to float (2**53 + 1 included)
    if type(got) in ROWS and type(sent) is list:
        return len(got) == len(sent) and all(map(_decoded_as, got, sent))
    if type(got) is not type(sent):
        return False
    if type(got) is list:
        return len(got) == len(sent) and all(map(_decoded_as, got, sent))
    if type(got) is dict:
        return got.keys() == sent.keys() and all(_decoded_as(got[k], sent[k]) for k in got)
    return _same(got, sent)


def _all_finite(v: Any) -> bool:
    if type(v) is float:
        return math.isfinite(v)
    if type(v) in (list, tuple):
        return all(map(_all_finite, v))
    if type(v) is dict:
        return all(map(_all_finite, v.values()))
    return True


def test_the_spec_names_every_kind_and_its_size_limit():
    assert set(SPEC) == set(wire.KINDS)
    assert {k: s[0] for k, s in SPEC.items()} == {k: s[0] for k, s in wire.SCHEMAS.items()}


BASE: dict[str, dict] = {
    "cell": dict(t=3, cx=-1, cy=0, robots=[2, 7], robot_xy=[-0.5, 0.1, -7.9, 2.5], obstacles=[0, 2],
                 obstacle_xy=[-2.0, -0.0, -1.0, 0.5], robot_time=[1.5, 2.5]),
    "view": dict(t=3, cx=0, cy=0, cells=[[-1, 0, [2, 7], [-0.5, 0.1, -7.9, 2.5], [0], [-2.0, -0.0]],
                                         [0, 0, [9], [0.5, 0.5], [], []]], robot_time=[[1.5, 2.5], [3.5]]),
    "tick": dict(t=9, end=False, cells=[[-3, 2, [1, 4], [0]], [0, 0, [], [1]]], respawns=[[4, 1.5, -2.25]]),
    "move": dict(t=3, id=7, pos=[1e-300, 5.0]),
    "respawn": dict(t=4, id=7, pos=[12.0, 3.0]),
    "ready": dict(t=4, id=7),
    "join_request": dict(want=None, pid=123, host="vm"),
    "join_reply": dict(ok=True, error="", id=2, pos=[1.0, 2.0], t=0, m=2, cell_size=8.000008,
                       config={"run": {"method": "pred", "robots": 80, "fast": True, "h": 1.0}},
                       pose_deadline=2.0, steps=300, clock="realtime", rate=10.0, expire=0.5, relay=True),
    "pose": dict(t=12, id=7, pos=[-3.5, 0.25], life=2),
    "collision": dict(tick=5, robot=1, obstacle=0, pos=[3.0, 4.0]),
    "lost": dict(tick=5, robot=1, reason="liveliness"),
    "joined": dict(tick=5, robot=21, pos=[3.0, 4.0]),
    "event_query": dict(since=7, limit=256),
    "event_page": dict(since=7, total=2**40, events=[["lost", b"\x80"], ["collision", b"x" * 512]]),
}


@pytest.mark.parametrize("kind", sorted(SPEC))
def test_every_field_at_and_past_its_bounds(kind):
    """Each field of each kind, set to each value at or just past the document's bounds,
    dropped, or reversed, is accepted exactly when docs/protocol.md says so."""
    _, req, opt, _ = SPEC[kind]
    base = {"v": 2, "seq": 1, "time": 2.0, **BASE[kind]}
    _judge(kind, msgpack.packb(base, use_bin_type=True))
    assert wire.decode(kind, msgpack.packb(base, use_bin_type=True))  # the base itself is valid
    verdicts = set()
    for name, rule in (COMMON | req | opt).items():
        for value in rule.edges():
            raw = msgpack.packb({**base, name: value}, use_bin_type=True)
            verdicts.add(_judge(kind, raw))
        raw = msgpack.packb({k: v for k, v in base.items() if k != name}, use_bin_type=True)
        verdicts.add(_judge(kind, raw))
        if name in base and type(base[name]) is list and len(base[name]) > 1:  # ids out of order
            verdicts.add(_judge(kind, msgpack.packb({**base, name: base[name][::-1]}, use_bin_type=True)))
    assert verdicts == {True, False}


# ------------------------------------------------------------------ valid messages
FLOAT = st.floats(allow_nan=False, allow_infinity=False)
IDS_ST = st.integers(0, MAX_ID)
TEXT = st.characters(blacklist_categories=("Cs",))  # encodable as UTF-8


def _ascending(n: int = 6) -> st.SearchStrategy[list[int]]:
    return st.lists(IDS_ST, unique=True, max_size=n).map(sorted)


def _xy(ids: list[int]) -> st.SearchStrategy[list[float]]:
    return st.lists(FLOAT, min_size=2 * len(ids), max_size=2 * len(ids))


@st.composite
def _cell(draw) -> dict:
    rob, obs = draw(_ascending()), draw(_ascending(3))
    msg = dict(t=draw(st.integers(0, 2**40)), cx=draw(st.integers(-MAX_CELL, MAX_CELL)),
               cy=draw(st.integers(-MAX_CELL, MAX_CELL)), robots=rob, robot_xy=draw(_xy(rob)),
               obstacles=obs, obstacle_xy=draw(_xy(obs)))
    if draw(st.booleans()):
        msg["robot_time"] = draw(st.lists(FLOAT, min_size=len(rob), max_size=len(rob)))
    return msg


@st.composite
def _view(draw) -> dict:
    where = sorted(draw(st.lists(st.tuples(st.integers(-MAX_CELL, MAX_CELL), st.integers(-MAX_CELL, MAX_CELL)),
                                 unique=True, max_size=4)))
    cells = []
    for cx, cy in where:
        rob, obs = draw(_ascending(4)), draw(_ascending(2))
        cells.append([cx, cy, rob, draw(_xy(rob)), obs, draw(_xy(obs))])
    msg = dict(t=draw(st.integers(0, 2**40)), cx=draw(st.integers(-MAX_CELL, MAX_CELL)),
               cy=draw(st.integers(-MAX_CELL, MAX_CELL)), cells=cells)
    if draw(st.booleans()):
        msg["robot_time"] = [draw(st.lists(FLOAT, min_size=len(c[2]), max_size=len(c[2]))) for c in cells]
    return msg


@st.composite
def _tick(draw) -> dict:
    cells = draw(st.lists(st.tuples(st.integers(-MAX_CELL, MAX_CELL), st.integers(-MAX_CELL, MAX_CELL),
                                    st.lists(IDS_ST, max_size=4), st.lists(IDS_ST, max_size=2)).map(list),
                          max_size=6))
    respawns = [[i, draw(FLOAT), draw(FLOAT)] for i in draw(_ascending(3))]
    return dict(t=draw(st.integers(0, 2**40)), end=draw(st.booleans()), cells=cells, respawns=respawns)


VEC = st.lists(FLOAT, min_size=2, max_size=2)
TICK, ID_ST = st.integers(0, 2**40), IDS_ST
SCALAR = st.one_of(st.booleans(), st.text(TEXT, max_size=12), st.integers(-(2**63) + 1, 2**63 - 1), FLOAT)
CONFIG = st.dictionaries(st.text(TEXT, max_size=12),
                         st.dictionaries(st.text(TEXT, max_size=64), SCALAR, max_size=6), max_size=4)


@st.composite
def _join_reply(draw) -> dict:
    msg = dict(ok=draw(st.booleans()), error=draw(st.text(TEXT, max_size=512)), id=draw(ID_ST), pos=draw(VEC),
               t=draw(TICK), m=draw(st.integers(0, MAX_LIST)), cell_size=draw(FLOAT), config=draw(CONFIG),
               pose_deadline=draw(FLOAT), steps=draw(TICK))
    for name, value in (("clock", st.sampled_from(["lockstep", "realtime"])), ("rate", FLOAT), ("expire", FLOAT),
                        ("relay", st.booleans())):
        if draw(st.booleans()):
            msg[name] = draw(value)
    return msg


@st.composite
def _event_page(draw) -> dict:
    events = draw(st.lists(st.tuples(EVENT_ST, st.binary(max_size=512)).map(list), max_size=4))
    since = draw(st.integers(0, 2**40 - len(events)))
    total = draw(st.integers(since + len(events), 2**40) if events else TICK)  # empty: any total (a shorter log too)
    return dict(since=since, total=total, events=events)


EVENT_ST = st.sampled_from(["collision", "lost", "joined"])
VALID: dict[str, st.SearchStrategy[dict]] = {
    "cell": _cell(),
    "view": _view(),
    "tick": _tick(),
    "move": st.fixed_dictionaries(dict(t=TICK, id=ID_ST, pos=VEC)),
    "respawn": st.fixed_dictionaries(dict(t=TICK, id=ID_ST, pos=VEC)),
    "ready": st.fixed_dictionaries(dict(t=TICK, id=ID_ST)),
    "join_request": st.fixed_dictionaries(dict(want=st.none() | ID_ST, pid=st.integers(0, 2**31),
                                               host=st.text(TEXT, max_size=128))),
    "join_reply": _join_reply(),
    "pose": st.fixed_dictionaries(dict(t=TICK, id=ID_ST, pos=VEC, life=st.integers(1, 2**31))),
    "collision": st.fixed_dictionaries(dict(tick=TICK, robot=ID_ST, obstacle=ID_ST, pos=VEC)),
    "lost": st.fixed_dictionaries(dict(tick=TICK, robot=ID_ST, reason=st.text(TEXT, max_size=64))),
    "joined": st.fixed_dictionaries(dict(tick=TICK, robot=ID_ST, pos=VEC)),
    "event_query": st.fixed_dictionaries(dict(since=TICK, limit=st.integers(1, 256))),
    "event_page": _event_page(),
}
SEQ, TIME = st.integers(0, 2**63 - 1), FLOAT


def test_every_kind_has_a_strategy():
    assert set(VALID) == set(wire.KINDS)


# --------------------------------------------------------------- (b) round trip
@pytest.mark.parametrize("kind", sorted(VALID))
@given(data=st.data())
@_examples(120)
def test_valid_messages_round_trip_exactly_and_keep_the_bytes(kind, data):
    fields, seq, time = data.draw(VALID[kind]), data.draw(SEQ), data.draw(TIME)
    msg = {"v": 2, "seq": seq, "time": time, **fields}
    raw = msgpack.packb(msg, use_bin_type=True)
    assert _valid(kind, msgpack.unpackb(raw), len(raw))  # the strategy itself follows the protocol
    got = wire.encode(kind, seq=seq, time=time, **fields)
    assert got == raw  # what the msgpack-python encoder wrote: old and new nodes agree
    assert _same(wire.decode(kind, got), msg)


# ---------------------------------------------------- (a) every byte string, hostile maps
EDGE_INTS = st.sampled_from([-(2**63), -(2**63) + 1, -1, 0, 1, 2, 2**31 - 1, 2**31, 2**40, 2**40 + 1,
                             2**63 - 1, 2**63, 2**64 - 1, MAX_CELL, MAX_CELL + 1, -MAX_CELL - 1, MAX_LIST + 1])
EDGE_STRS = st.sampled_from(["x" * n for n in (63, 64, 65, 127, 128, 129, 511, 512, 513)] + ["lockstep", "realtime"])
EDGE_FLOATS = st.sampled_from([math.nan, math.inf, -math.inf, -0.0, 5e-324, 1.7976931348623157e308])
JUNK_SCALAR = st.one_of(st.none(), st.booleans(), st.integers(-(2**63), 2**64 - 1), EDGE_INTS, st.floats(),
                        EDGE_FLOATS, EDGE_STRS, st.text(TEXT, max_size=8), st.binary(max_size=8))
JUNK = st.recursive(JUNK_SCALAR, lambda inner: st.one_of(
    st.lists(inner, max_size=4),
    st.dictionaries(st.one_of(st.text(TEXT, max_size=6), st.integers(-3, 3), st.binary(max_size=3)), inner,
                    max_size=4)), max_leaves=10)


def _paths(v: Any, here: tuple = ()) -> list[tuple]:
    """Every place inside a message (dict keys and list indices), the top one excluded."""
    out = []
    items = v.items() if type(v) is dict else enumerate(v) if type(v) is list else ()
    for k, x in items:
        out.append((*here, k))
        out.extend(_paths(x, (*here, k)))
    return out


def _at(msg: Any, path: tuple) -> Any:
    for k in path:
        msg = msg[k]
    return msg


def _replace(msg: Any, path: tuple, value: Any) -> Any:
    if not path:
        return value
    head, rest = path[0], path[1:]
    if type(msg) is dict:
        return {**msg, head: _replace(msg[head], rest, value)}
    return [_replace(x, rest, value) if i == head else x for i, x in enumerate(msg)]


@st.composite
def _hostile(draw, kind: str) -> bytes:
    msg = {"v": 2, "seq": draw(SEQ), "time": draw(TIME), **draw(VALID[kind])}
    for _ in range(draw(st.integers(1, 3))):
        how = draw(st.sampled_from(["replace", "drop", "extra", "version", "nested", "edge", "edge", "reverse"]))
        if how == "edge":  # a field at or just past one of its bounds
            _, req, opt, _ = SPEC[kind]
            name, rule = draw(st.sampled_from(list((COMMON | req | opt).items())))
            msg = {**msg, name: draw(st.sampled_from(rule.small_edges()))}
        elif how == "replace" and msg:
            msg = {**msg, draw(st.sampled_from(list(msg))): draw(JUNK)}
        elif how == "drop" and msg:
            victim = draw(st.sampled_from(list(msg)))
            msg = {k: v for k, v in msg.items() if k != victim}
        elif how == "extra":
            msg = {**msg, draw(st.text(TEXT, max_size=8) | st.binary(max_size=4)): draw(JUNK)}
        elif how == "version":
            msg = {**msg, "v": draw(EDGE_INTS | JUNK)}
        elif how == "nested" and (paths := [p for p in _paths(msg) if len(p) > 1]):
            msg = _replace(msg, draw(st.sampled_from(paths)), draw(JUNK))
        elif how == "reverse" and (paths := [p for p in _paths(msg) if _at(msg, p) and type(_at(msg, p)) is list]):
            path = draw(st.sampled_from(paths))  # a list in the opposite order (ids no longer ascending)
            msg = _replace(msg, path, _at(msg, path)[::-1])
    data = msgpack.packb(msg, use_bin_type=True)
    if draw(st.integers(0, 9)) == 0:  # now and then: cut short, or one byte changed
        i = draw(st.integers(0, len(data) - 1))
        data = data[:i] if draw(st.booleans()) else data[:i] + bytes([draw(st.integers(0, 255))]) + data[i + 1:]
    return data


def _judge(kind: str, data: bytes) -> bool:
    """decode accepts data exactly when the protocol does, and raises WireError otherwise;
    returns whether it was accepted."""
    try:
        obj = msgpack.unpackb(data, raw=False, strict_map_key=True)
        expect = _valid(kind, obj, len(data))
    except Exception:  # msgpack-python says: not msgpack (not UTF-8, too deep, a map key not a string)
        obj, expect = None, False
    try:
        got = wire.decode(kind, data)
    except wire.WireError:
        assert not expect, f"refused a valid {kind}: {obj!r:.300}"
        return False
    assert expect, f"accepted an invalid {kind}: {obj!r:.300}"
    assert _all_finite(got) and got["v"] == wire.VERSION
    assert _decoded_as(got, _expected(kind, obj))
    return True


KIND = st.sampled_from(sorted(VALID))


@given(kind=KIND, data=st.binary(max_size=64))
@_examples(300)
def test_any_bytes_decode_or_raise_wire_error(kind, data):
    _judge(kind, data)


@pytest.mark.parametrize("kind", sorted(VALID))
@pytest.mark.parametrize("data", [
    b"", b"\xc1", b"\x80", b"\x90",
    b"\x81\xa1v\xa2\xed\xa0",  # a str that is not UTF-8
    b"\x81\xa1x" + b"\x91" * 5000 + b"\xc0",  # an extra field nested 5000 deep
    b"\xdf\xff\xff\xff\xff",  # a map header claiming 2^32 - 1 pairs
    b"\xdd\xff\xff\xff\xff",  # an array header claiming 2^32 - 1 items
], ids=["empty", "reserved", "empty-map", "empty-array", "not-utf8", "deep", "huge-map", "huge-array"])
def test_edge_bytes_decode_or_raise_wire_error(kind, data):
    _judge(kind, data)


@pytest.mark.parametrize("kind", sorted(VALID))
@given(data=st.data())
@_examples(160)
def test_hostile_msgpack_decodes_exactly_when_the_protocol_allows(kind, data):
    _judge(kind, data.draw(_hostile(kind)))


@given(kind=KIND, value=JUNK)
@_examples(300)
def test_any_msgpack_value_decodes_or_raises_wire_error(kind, value):
    _judge(kind, msgpack.packb(value, use_bin_type=True))


def test_decode_refuses_what_is_not_bytes_and_kinds_it_does_not_know():
    for bad in (None, "\x80", 3, [1], {"v": 2}):
        with pytest.raises(wire.WireError):
            wire.decode("move", bad)
    for kind in ("nope", None, ["move"], 1):
        with pytest.raises(wire.WireError):
            wire.decode(kind, b"\x80")
        with pytest.raises(wire.WireError):
            wire.encode(kind, seq=0, time=0.0)
    data = wire.encode("ready", seq=1, time=2.0, t=3, id=4)
    assert wire.decode("ready", bytearray(data)) == wire.decode("ready", memoryview(data)) == wire.decode("ready", data)
    strided = memoryview(bytes(b for x in data for b in (x, 0)))[::2]  # not contiguous: read as its bytes
    assert wire.decode("ready", strided) == wire.decode("ready", data)


def test_string_bounds_count_characters_not_bytes():
    for s, ok in (("é" * 128, True), ("😀" * 128, True), ("é" * 129, False)):
        raw = msgpack.packb({"v": 2, "seq": 0, "time": 0.0, "want": None, "pid": 1, "host": s})
        assert _valid("join_request", msgpack.unpackb(raw), len(raw)) is ok
        if ok:
            assert wire.decode("join_request", raw)["host"] == s
        else:
            with pytest.raises(wire.WireError, match="host"):
                wire.decode("join_request", raw)


def test_senders_cannot_put_what_receivers_refuse():
    import numpy as np
    for kind, fields in [("move", dict(t=0, id=0, pos=[2**70, 0.0])),  # too big for msgpack
                         ("move", dict(t=0, id=0, pos=np.array([np.nan, 0.0]))),
                         ("move", dict(t=0, id=0, pos=[object(), 0.0])),  # not a msgpack type
                         ("lost", dict(tick=0, robot=0, reason="\ud800")),  # not UTF-8
                         ("cell", dict(t=0, cx=0, cy=0, robots=[2, 1], robot_xy=[0.0] * 4, obstacles=[],
                                       obstacle_xy=[]))]:
        with pytest.raises(wire.WireError):
            wire.encode(kind, seq=0, time=0.0, **fields)


# ----------------------------------------------------------------- (c) key parsers
RUN = "r-1_x"


def _rebuild(key: wire.Key) -> str:
    kind, a = key
    build = {"cell": lambda: wire.cell_key(RUN, a), "view": lambda: wire.view_key(RUN, a), "pose": lambda: wire.pose_key(RUN, a[:2], a[2]),
             "move": lambda: wire.move_key(RUN, *a), "respawn": lambda: wire.respawn_key(RUN, *a),
             "ready": lambda: wire.ready_key(RUN, *a), "tick": lambda: wire.tick_key(RUN),
             "join": lambda: wire.join_key(RUN), "alive": lambda: wire.alive_key(RUN, *a),
             "event": lambda: wire.event_key(RUN, *a), "event_log": lambda: wire.event_log_key(RUN)}
    return build[kind]()


SEGMENT = st.one_of(
    st.sampled_from(["cell", "view", "pose", "move", "respawn", "ready", "tick", "join", "alive", "event", "world",
                     "robot", "orchestrator", "collision", "lost", "joined", "events", "log", "king", "", "*", "**", RUN]),
    st.integers(-(10**11), 10**11).map(str),
    st.sampled_from(["-0", "00", "01", "-01", "+1", " 1", "1 ", "1e3", "0x1", "٣", "2147483647", "2147483648",
                     "1000000", "1000001", "-1000000", "-1000001", "9999999999", "10000000000"]),
    st.text(TEXT, max_size=6))
KEYS = st.one_of(st.text(TEXT, max_size=40),
                 st.lists(SEGMENT, min_size=0, max_size=5).map(lambda s: "/".join(["swarm", RUN, *s])))


@given(key=KEYS)
@_examples(300)
@example(key=f"swarm/{RUN}/cell/-0/0")
@example(key=f"swarm/{RUN}/view/3/-1000000")
@example(key=f"swarm/{RUN}/move/-0")
@example(key=f"swarm/{RUN}/pose/0/-0/3")
def test_any_key_parses_into_what_builds_it_back_or_raises_wire_error(key):
    cache = wire.KeyCache(RUN)
    try:
        parsed = wire.parse_key(RUN, key)
    except wire.WireError:
        with pytest.raises(wire.WireError):
            cache.parse(key)
        return
    assert _rebuild(parsed) == key  # one spelling per key: the builders' own
    assert cache.parse(key) == parsed and cache.parse(key) == parsed


@given(run=st.one_of(st.text(TEXT, max_size=70), st.from_regex(r"[A-Za-z0-9_-]{1,64}", fullmatch=True)))
@_examples(200)
def test_any_run_id_is_checked_or_raises_wire_error(run):
    try:
        assert wire.check_run_id(run) == run
    except wire.WireError:
        assert not (1 <= len(run) <= 64 and all(c.isascii() and (c.isalnum() or c in "_-") for c in run))
        return
    assert 1 <= len(run) <= 64 and all(c.isascii() and (c.isalnum() or c in "_-") for c in run)
    assert wire.parse_key(run, wire.tick_key(run)) == ("tick", ())


# ---------------------------------------------- (d) a view holds what its cell can sense
POS = st.floats(-400.0, 400.0, allow_nan=False)
SIZES = st.one_of(st.sampled_from([8.0 * (1 + 1e-6), 8.0, 16.000016, 4.0, 2.7, 8.0 * (1 - 1e-12)]),
                  st.floats(0.5, 40.0))


@given(x=POS, y=POS, radius=st.floats(0.1, 20.0), size=SIZES)
@_examples(400)
@example(x=8.000008, y=-8.000008, radius=8.0, size=8.000008)  # on a corner of four cells
@example(x=-1e-300, y=7.999999999, radius=8.0, size=8.0)
def test_the_view_block_of_a_cell_covers_every_disk_centred_in_it(x, y, radius, size):
    """Wherever a robot is in its cell, every cell its sensing disk touches is in the view
    block of that cell (the union over the cell); and the block is no bigger than the cells
    within the radius of the square, plus the hair."""
    cell = wire.cell_of((x, y), size)
    block = wire.view_block(cell, radius, size)
    assert set(wire.cells_covering((x, y), radius, size)) <= set(block)
    assert block == sorted(set(block)) and cell in block
    k = math.floor(radius * (1 + 1e-8) / size + 1e-8) + 1
    assert all(max(abs(c[0] - cell[0]), abs(c[1] - cell[1])) <= k for c in block)
    if size > radius * (1 + 1e-6):
        assert len(block) == 9  # the 3x3 block

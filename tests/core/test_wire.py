"""The wire: keys round-trip, payloads round-trip bit-exactly, garbage becomes WireError."""

import math

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core import wire
from core.params import Config

RUN = "r-1_x"
GOOD = {
    "pose": dict(t=3, id=7, pos=[0.1, -2.5]),
    "obstacle": dict(t=3, id=0, pos=[17.9, -0.0]),
    "tick": dict(t=9, end=False, cells=[[-3, 2, [1, 4], [0]], [0, 0, [], [1]]],
                 respawns=[[4, 1.5, -2.25]], place=[]),
    "move": dict(t=3, id=7, pos=[1e-300, 5.0]),
    "respawn": dict(t=4, id=7, pos=[12.0, 3.0]),
    "ready": dict(t=4, id=7),
    "join_request": dict(want=None, pid=123, host="vm"),
    "join_reply": dict(ok=True, error="", id=2, pos=[1.0, 2.0], t=0, m=2, cell_size=8.000008,
                       config=Config().to_dict(), pose_deadline=2.0, steps=300),
    "collision": dict(tick=5, robot=1, obstacle=0, pos=[3.0, 4.0]),
    "lost": dict(tick=5, robot=1, reason="liveliness"),
    "joined": dict(tick=5, robot=21, pos=[3.0, 4.0]),
}


def test_every_kind_has_a_sample():
    assert set(GOOD) == set(wire.KINDS)


@pytest.mark.parametrize("kind", sorted(GOOD))
def test_round_trip(kind):
    data = wire.encode(kind, seq=41, time=1.7e9 + 0.125, **GOOD[kind])
    msg = wire.decode(kind, data)
    assert msg["v"] == wire.VERSION and msg["seq"] == 41 and msg["time"] == 1.7e9 + 0.125
    for k, v in GOOD[kind].items():
        got = msg[k]
        assert (list(got) if isinstance(got, tuple) else got) == v or _same(got, v), k


def _same(a, b):
    return np.array_equal(np.asarray(a, dtype=object), np.asarray(b, dtype=object))


@given(st.floats(allow_nan=False, allow_infinity=False), st.floats(allow_nan=False, allow_infinity=False))
@settings(max_examples=200, deadline=None)
def test_floats_are_bit_exact(x, y):
    msg = wire.decode("pose", wire.encode("pose", seq=0, time=0.0, t=0, id=0, pos=np.array([x, y])))
    assert np.array([x, y]).tobytes() == np.array(msg["pos"]).tobytes()


def test_numpy_scalars_are_plain_on_the_wire():
    data = wire.encode("move", seq=np.int64(3), time=np.float64(2.5), t=np.int64(1), id=np.int32(4),
                       pos=np.array([1.0, 2.0]))
    assert wire.decode("move", data)["id"] == 4


def _raw(kind, **over):
    msg = {"v": wire.VERSION, "seq": 1, "time": 2.0, **GOOD[kind]}
    msg.update(over)
    return msgpack.packb(msg)


@pytest.mark.parametrize("data, match", [
    (b"", "msgpack"),
    (b"\xc1\x00\xff", "msgpack"),
    (msgpack.packb([1, 2, 3]), "map"),
    (msgpack.packb({1: 2}), "msgpack"),
    (_raw("pose", v=2), "version"),
    (_raw("pose", v=True), "version"),
    (_raw("pose", pos=[float("nan"), 0.0]), "finite"),
    (_raw("pose", pos=[math.inf, 0.0]), "finite"),
    (_raw("pose", pos=[1.0]), "2 items"),
    (_raw("pose", pos="here"), "2 items"),
    (_raw("pose", id=-1), "integer"),
    (_raw("pose", id=True), "integer"),
    (_raw("pose", t=1.5), "integer"),
    (_raw("pose", seq="1"), "integer"),
    (_raw("pose", time=float("nan")), "finite"),
    (msgpack.packb({"v": 1, "seq": 1, "time": 0.0, "t": 0, "id": 0}), "missing field 'pos'"),
    (_raw("pose") + b"\x00" * 300, "exceeds"),
    (_raw("tick", end=1), "boolean"),
    (_raw("tick", cells=[[0, 0, [1], "x"]]), "list"),
    (_raw("join_reply", config={"robot": {"step": [1, 2]}}), "finite"),
    (_raw("join_reply", config=[1]), "map"),
])
def test_rejects_malformed(data, match):
    kind = "tick" if b"cells" in data else "join_reply" if b"config" in data else "pose"
    with pytest.raises(wire.WireError, match=match):
        wire.decode(kind, data)


def test_extra_fields_are_ignored_but_unknown_kinds_are_not():
    assert "extra" not in wire.decode("ready", _raw("ready", extra=[1, 2]))
    with pytest.raises(wire.WireError):
        wire.decode("nope", b"\x80")
    with pytest.raises(wire.WireError):
        wire.encode("pose", seq=1, time=0.0, t=0, id=0, pos=[np.nan, 0.0])  # senders validate too


def test_keys_build_and_parse():
    assert wire.robot_key(RUN, (-3, 0), 12) == f"swarm/{RUN}/robot/-3/0/12"
    assert wire.parse_key(RUN, wire.robot_key(RUN, (-3, 0), 12)) == ("robot", (-3, 0, 12))
    assert wire.parse_key(RUN, wire.obstacle_key(RUN, (2, -1), 0)) == ("obstacle", (2, -1, 0))
    assert wire.parse_key(RUN, wire.move_key(RUN, 5)).args == (5,)
    assert wire.parse_key(RUN, wire.tick_key(RUN)).kind == "tick"
    assert wire.parse_key(RUN, wire.join_key(RUN)).kind == "join"
    assert wire.parse_key(RUN, wire.alive_key(RUN, "robot", 3)) == ("alive", ("robot", "3"))
    assert wire.parse_key(RUN, wire.event_key(RUN, "collision")) == ("event", ("collision",))
    assert wire.robot_cell_sub(RUN, (1, -2)) == f"swarm/{RUN}/robot/1/-2/*"
    for bad in ("swarm/other/tick", f"swarm/{RUN}/robot/1/2", f"swarm/{RUN}/robot/01/2/3",
                f"swarm/{RUN}/robot/1/2/-3", f"swarm/{RUN}/move/x", f"swarm/{RUN}/what", "x",
                f"swarm/{RUN}/alive/king/1", f"swarm/{RUN}/event/boom"):
        with pytest.raises(wire.WireError):
            wire.parse_key(RUN, bad)
    for bad in ("", "a/b", "has space", "x" * 65, "*"):
        with pytest.raises(wire.WireError):
            wire.check_run_id(bad)


@given(st.floats(-30, 30), st.floats(-30, 30), st.floats(0, 2 * math.pi), st.floats(0, 1))
@settings(max_examples=500, deadline=None)
def test_the_3x3_block_covers_the_sensing_disk(x, y, ang, frac):
    r = 8.0
    size = r * (1 + 1e-6)  # the world's cell size (protocol.md)
    p = np.array([x, y])
    q = p + frac * r * np.array([math.cos(ang), math.sin(ang)])
    if np.sum((p - q) ** 2) <= r * r:
        assert wire.cell_of(q, size) in wire.cells_around(wire.cell_of(p, size))


def test_seq_tracker_drops_duplicates_and_reordering():
    s = wire.SeqTracker()
    assert s.accept("a", 1) and s.accept("a", 2) and s.accept("b", 1)
    assert not s.accept("a", 2) and not s.accept("a", 1)
    s.forget(["a"])
    assert s.accept("a", 1)
    assert s.dropped == 2

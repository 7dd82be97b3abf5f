"""The wire: keys round-trip, payloads round-trip bit-exactly, garbage becomes WireError."""

import math

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from foresight import wire
from foresight.core.params import Config

RUN = "r-1_x"
GOOD = {
    "cell": dict(t=3, cx=-1, cy=0, robots=[2, 7], robot_xy=[-0.5, 0.1, -7.9, 2.5], obstacles=[0],
                 obstacle_xy=[-2.0, -0.0]),
    "view": dict(t=3, cx=0, cy=0, cells=[[-1, 0, [2, 7], [-0.5, 0.1, -7.9, 2.5], [0], [-2.0, -0.0]],
                                         [0, 0, [9], [0.5, 0.5], [], []]]),
    "tick": dict(t=9, end=False, cells=[[-3, 2, [1, 4], [0]], [0, 0, [], [1]]],
                 respawns=[[4, 1.5, -2.25]]),
    "move": dict(t=3, id=7, pos=[1e-300, 5.0]),
    "respawn": dict(t=4, id=7, pos=[12.0, 3.0]),
    "ready": dict(t=4, id=7),
    "join_request": dict(want=None, pid=123, host="vm"),
    "join_reply": dict(ok=True, error="", id=2, pos=[1.0, 2.0], t=0, m=2, cell_size=8.000008,
                       config=Config().to_dict(), pose_deadline=2.0, steps=300),
    "collision": dict(tick=5, robot=1, obstacle=0, pos=[3.0, 4.0]),
    "lost": dict(tick=5, robot=1, reason="liveliness"),
    "joined": dict(tick=5, robot=21, pos=[3.0, 4.0]),
    "pose": dict(t=12, id=7, pos=[-3.5, 0.25], life=2),
    "event_query": dict(since=3, limit=100),
    "event_page": dict(since=3, total=5, events=[
        ["lost", wire.encode("lost", seq=9, time=1.0, tick=5, robot=1, reason="liveliness")],
        ["joined", wire.encode("joined", seq=10, time=1.0, tick=5, robot=21, pos=[3.0, 4.0])]]),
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


def test_rows_decode_as_named_tuples_read_by_field():
    view = wire.decode("view", wire.encode("view", seq=1, time=0.0, **GOOD["view"]))
    first = view["cells"][0]
    assert type(first) is wire.CellState and (first.cx, first.cy) == (-1, 0)
    assert (first.robots, first.robot_xy, first.obstacles, first.obstacle_xy) == (
        [2, 7], [-0.5, 0.1, -7.9, 2.5], [0], [-2.0, -0.0])
    tick = wire.decode("tick", wire.encode("tick", seq=1, time=0.0, **GOOD["tick"]))
    assert [type(c) for c in tick["cells"]] == [wire.TickCell] * 2 and tick["cells"][0].robots == [1, 4]
    (r,) = tick["respawns"]
    assert type(r) is wire.Respawn and (r.id, r.x, r.y) == (4, 1.5, -2.25)
    page = wire.decode("event_page", wire.encode("event_page", seq=1, time=0.0, **GOOD["event_page"]))
    assert [(type(e), e.kind) for e in page["events"]] == [(wire.LogEntry, "lost"), (wire.LogEntry, "joined")]
    assert wire.decode("lost", page["events"][0].payload)["reason"] == "liveliness"
    # a named tuple encodes as the array it came from: the same bytes as the lists
    assert wire.encode("tick", seq=1, time=0.0, **{**GOOD["tick"], "cells": tick["cells"], "respawns": [r]}) \
        == wire.encode("tick", seq=1, time=0.0, **GOOD["tick"])


@given(st.floats(allow_nan=False, allow_infinity=False), st.floats(allow_nan=False, allow_infinity=False))
@settings(max_examples=200, deadline=None)
def test_floats_are_bit_exact(x, y):
    msg = wire.decode("move", wire.encode("move", seq=0, time=0.0, t=0, id=0, pos=np.array([x, y])))
    assert np.array([x, y]).tobytes() == np.array(msg["pos"]).tobytes()
    msg = wire.decode("cell", wire.encode("cell", seq=0, time=0.0, t=0, cx=0, cy=0, robots=[1],
                                          robot_xy=np.array([x, y]), obstacles=[], obstacle_xy=[]))
    assert np.array([x, y]).tobytes() == np.array(msg["robot_xy"]).tobytes()


def test_numpy_scalars_are_plain_on_the_wire():
    data = wire.encode("move", seq=np.int64(3), time=np.float64(2.5), t=np.int64(1), id=np.int32(4),
                       pos=np.array([1.0, 2.0]))
    assert wire.decode("move", data)["id"] == 4


def _raw(kind, **over):
    msg = {"v": wire.VERSION, "seq": 1, "time": 2.0, **GOOD[kind]}
    msg.update(over)
    return msgpack.packb(msg)


@pytest.mark.parametrize("kind, data, match", [
    ("move", b"", "msgpack"),
    ("move", b"\xc1\x00\xff", "msgpack"),
    ("move", msgpack.packb([1, 2, 3]), "map"),
    ("move", msgpack.packb({1: 2}), r"Expected `str`, got `int` - at `key`"),
    ("move", _raw("move", v=1), "version"),
    ("move", _raw("move", v=True), "version"),
    ("move", _raw("move", pos=[float("nan"), 0.0]), r"finite .* at `\$\.pos\[0\]`"),
    ("move", _raw("move", pos=[math.inf, 0.0]), r"finite .* at `\$\.pos\[0\]`"),
    ("move", _raw("move", pos=[0.0, -math.inf]), r"finite .* at `\$\.pos\[1\]`"),
    ("move", _raw("move", pos=[1.0]), r"length >= 2 - at `\$\.pos`"),
    ("move", _raw("move", pos=[1.0, 2.0, 3.0]), r"length <= 2 - at `\$\.pos`"),
    ("move", _raw("move", pos="here"), r"Expected `array`, got `str` - at `\$\.pos`"),
    ("move", _raw("move", id=-1), r"`int` >= 0 - at `\$\.id`"),
    ("move", _raw("move", id=2**31), r"`int` <= 2147483647 - at `\$\.id`"),
    ("move", _raw("move", id=True), r"Expected `int`, got `bool` - at `\$\.id`"),
    ("move", _raw("move", t=1.5), r"Expected `int`, got `float` - at `\$\.t`"),
    ("move", _raw("move", seq="1"), r"Expected `int`, got `str` - at `\$\.seq`"),
    ("move", _raw("move", time=float("nan")), r"finite .* at `\$\.time`"),
    ("move", msgpack.packb({"v": wire.VERSION, "seq": 1, "time": 0.0, "t": 0, "id": 0}), "missing required field `pos`"),
    ("move", _raw("move") + b"\x00" * 300, "exceeds"),
    ("move", _raw("move") + b"\x00", "trailing"),
    ("tick", _raw("tick", end=1), r"Expected `bool`, got `int` - at `\$\.end`"),
    ("tick", _raw("tick", cells=[[0, 0, [1], "x"]]), r"Expected `array`, got `str` - at `\$\.cells\[0\]\[3\]`"),
    ("tick", _raw("tick", cells=[[0, 0, [1, True], []]]), r"got `bool` - at `\$\.cells\[0\]\[2\]\[1\]`"),
    ("tick", _raw("tick", cells=[[0, 10**6 + 1, [], []]]), r"<= 1000000 - at `\$\.cells\[0\]\[1\]`"),
    ("tick", _raw("tick", respawns=[[4, 1.0, 2.0], [3, 1.0, 2.0]]), "ascending"),
    ("tick", _raw("tick", respawns=[[4, 1.0, float("nan")]]), r"finite .* at `\$\.respawns\[0\]\[2\]`"),
    ("cell", _raw("cell", robots=[7, 2]), "ascending"),
    ("cell", _raw("cell", robots=[2, 2]), "ascending"),
    ("cell", _raw("cell", obstacles=[0, 0], obstacle_xy=[0.0] * 4), "ascending"),
    ("cell", _raw("cell", robots=[2, -7]), r">= 0 - at `\$\.robots\[1\]`"),
    ("cell", _raw("cell", robot_xy=[0.0, 1.0, 2.0]), "pairs"),
    ("cell", _raw("cell", robot_xy=[0.0, 1.0]), "one x, y pair per robot"),
    ("cell", _raw("cell", robot_xy=[0.0, 1.0, float("inf"), 2.0]), r"finite .* at `\$\.robot_xy\[2\]`"),
    ("cell", _raw("cell", robot_xy=[0.0, 1.0, "2", 2.0]), r"got `str` - at `\$\.robot_xy\[2\]`"),
    ("cell", _raw("cell", obstacle_xy=[True, 1.0]), r"got `bool` - at `\$\.obstacle_xy\[0\]`"),
    ("join_reply", _raw("join_reply", config={"robot": {"step": [1, 2]}}), r"got `array` - at `\$\.config"),
    ("join_reply", _raw("join_reply", config={"robot": {"step": float("nan")}}), r"finite .* at `\$\.config"),
    ("join_reply", _raw("join_reply", config=[1]), r"Expected `object`, got `array` - at `\$\.config`"),
    ("join_request", _raw("join_request", host="h" * 129), r"length <= 128 - at `\$\.host`"),
    ("lost", _raw("lost", reason="r" * 65), r"length <= 64 - at `\$\.reason`"),
    ("pose", _raw("pose", life=0), r">= 1 - at `\$\.life`"),
])
def test_rejects_malformed(kind, data, match):
    with pytest.raises(wire.WireError, match=match):
        wire.decode(kind, data)


def test_optional_fields_are_checked_when_present():
    rep = wire.decode("join_reply", wire.encode("join_reply", seq=1, time=0.0, **GOOD["join_reply"]))
    assert "clock" not in rep  # absent: the lockstep clock
    rt = wire.decode("join_reply", wire.encode("join_reply", seq=1, time=0.0, clock="realtime", rate=10.0,
                                               expire=0.5, **GOOD["join_reply"]))
    assert (rt["clock"], rt["rate"], rt["expire"]) == ("realtime", 10.0, 0.5)
    with pytest.raises(wire.WireError, match=r"join_reply: .* at `\$\.clock`"):
        wire.decode("join_reply", _raw("join_reply", clock="sundial"))
    assert wire.parse_key(RUN, wire.pose_key(RUN, (-2, 3), 9)) == ("pose", (-2, 3, 9))
    assert wire.pose_sub(RUN, (-2, 3)) == f"swarm/{RUN}/pose/-2/3/*"


def test_extra_fields_are_ignored_but_unknown_kinds_are_not():
    assert "extra" not in wire.decode("ready", _raw("ready", extra=[1, 2]))
    with pytest.raises(wire.WireError):
        wire.decode("nope", b"\x80")
    with pytest.raises(wire.WireError):
        wire.encode("move", seq=1, time=0.0, t=0, id=0, pos=[np.nan, 0.0])  # senders validate too


def test_keys_build_and_parse():
    assert wire.cell_key(RUN, (-3, 0)) == f"swarm/{RUN}/cell/-3/0"
    assert wire.parse_key(RUN, wire.cell_key(RUN, (-3, 0))) == ("cell", (-3, 0))
    assert wire.parse_key(RUN, wire.move_key(RUN, 5)).args == (5,)
    assert wire.parse_key(RUN, wire.tick_key(RUN)).kind == "tick"
    assert wire.parse_key(RUN, wire.join_key(RUN)).kind == "join"
    assert wire.parse_key(RUN, wire.alive_key(RUN, "robot", 3)) == ("alive", ("robot", "3"))
    assert wire.parse_key(RUN, wire.event_key(RUN, "collision")) == ("event", ("collision",))
    for bad in ("swarm/other/tick", f"swarm/{RUN}/cell/1", f"swarm/{RUN}/cell/01/2", f"swarm/{RUN}/cell/1/2/3",
                f"swarm/{RUN}/cell/1/--2", f"swarm/{RUN}/move/x", f"swarm/{RUN}/what", "x",
                f"swarm/{RUN}/cell/-0/0", f"swarm/{RUN}/move/-0", f"swarm/{RUN}/pose/0/-0/1",  # 0 is "0"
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


@given(st.floats(-30, 30), st.floats(-30, 30), st.floats(0, 2 * math.pi), st.floats(0, 1),
       st.sampled_from([8.0 * (1 + 1e-6), 8.44, 4.0, 16.000016, 2.5]))
@settings(max_examples=500, deadline=None)
def test_cells_covering_a_disk_contain_every_point_of_it(x, y, ang, frac, size):
    r = 8.44
    p = np.array([x, y])
    q = p + frac * r * np.array([math.cos(ang), math.sin(ang)])
    cells = wire.cells_covering(p, r, size)
    if np.sum((p - q) ** 2) <= r * r:
        assert wire.cell_of(q, size) in cells
    assert len(cells) == len(set(cells))
    if size > r * (1 + 1e-6):  # (at size == r the hair of slack can touch a 4th row)
        assert len(cells) <= 9 and set(cells) <= set(wire.cells_around(wire.cell_of(p, size)))


def test_seq_tracker_drops_duplicates_and_reordering():
    s = wire.SeqTracker()
    assert s.accept("a", 1) and s.accept("a", 2) and s.accept("b", 1)
    assert not s.accept("a", 2) and not s.accept("a", 1)
    s.forget(["a"])
    assert s.accept("a", 1)
    assert s.dropped == 2


def test_relayed_cell_states_carry_one_sample_time_per_robot():
    base = dict(seq=0, time=5.0, t=3, cx=0, cy=0, robots=[1, 4], robot_xy=[0.5, 0.5, 1.0, 1.0],
                obstacles=[], obstacle_xy=[])
    msg = wire.decode("cell", wire.encode("cell", robot_time=[4.25, 4.5], **base))
    assert msg["robot_time"] == [4.25, 4.5]
    assert "robot_time" not in wire.decode("cell", wire.encode("cell", **base))  # optional
    for bad, match in [([4.25], "one robot_time per robot"), ([4.25, float("nan")], "finite"),
                       ("now", r"got `str` - at `\$\.robot_time`")]:
        with pytest.raises(wire.WireError, match=match):
            wire.decode("cell", msgpack.packb({"v": wire.VERSION, **base, "robot_time": bad}))


# Written by the encoder before msgspec (core/wire.py at 11aeb79: msgpack-python), seq 41,
# time 1.7e9 + 0.125; the fields are below. The new encoder must write the same bytes and
# the new decoder read them.
OLD_BYTES = {
    "move": "86a17602a373657129a474696d65cb41d954fc40080000a17403a2696407a3706f7392cb01a56e1fc2f8f359cb8000000000000000",
    "pose": "87a17602a373657129a474696d65cb41d954fc40080000a1740ca2696407a3706f7392cbc00c000000000000cb3fd0000000000000"
            "a46c69666502",
    "cell": "8ba17602a373657129a474696d65cb41d954fc40080000a17403a26378ffa2637900a6726f626f7473920207a8726f626f745f78"
            "7994cbbfe0000000000000cb3fb999999999999acbc01f99999999999acb4004000000000000a96f62737461636c65739100ab6f"
            "62737461636c655f787992cbc00000000000000001aa726f626f745f74696d6592cb3ff8000000000000cb4004000000000000",
    "tick": "87a17602a373657129a474696d65cb41d954fc40080000a17409a3656e64c2a563656c6c739294fd029201049100940000909101"
            "a87265737061776e73919304cb3ff8000000000000cbc002000000000000",
    "lost": "86a17602a373657129a474696d65cb41d954fc40080000a47469636b05a5726f626f7401a6726561736f6eaf6e65766572206a6f"
            "696e656420c3a9",
}
OLD_FIELDS = {
    "move": dict(t=3, id=7, pos=np.array([1e-300, -0.0])),
    "pose": dict(t=12, id=7, pos=[-3.5, 0.25], life=2),
    "cell": dict(t=3, cx=-1, cy=0, robots=[2, 7], robot_xy=np.array([-0.5, 0.1, -7.9, 2.5]), obstacles=[0],
                 obstacle_xy=[-2.0, 1], robot_time=[1.5, 2.5]),
    "tick": dict(t=9, end=False, cells=[[-3, 2, [1, 4], [0]], [0, 0, [], [1]]], respawns=[[4, 1.5, -2.25]]),
    "lost": dict(tick=5, robot=1, reason="never joined é"),
}
# what the rows of OLD_FIELDS decode into (the rest decodes into what was sent)
OLD_ROWS = {("tick", "cells"): [wire.TickCell(-3, 2, [1, 4], [0]), wire.TickCell(0, 0, [], [1])],
            ("tick", "respawns"): [wire.Respawn(4, 1.5, -2.25)]}


@pytest.mark.parametrize("kind", sorted(OLD_BYTES))
def test_bytes_of_the_previous_encoder(kind):
    old = bytes.fromhex(OLD_BYTES[kind])
    assert wire.encode(kind, seq=np.int64(41), time=1.7e9 + 0.125, **OLD_FIELDS[kind]) == old
    msg = wire.decode(kind, old)
    assert list(msg) == ["v", "seq", "time", *OLD_FIELDS[kind]]  # the wire's order, as before
    for k, v in OLD_FIELDS[kind].items():
        want = OLD_ROWS.get((kind, k), v.tolist() if isinstance(v, np.ndarray) else v)
        assert msg[k] == want and type(msg[k]) is type(want), k
        if (kind, k) in OLD_ROWS:
            assert [type(r) for r in msg[k]] == [type(r) for r in want], k
    if kind == "cell":  # an int where a float goes reads as that float, in lists too
        assert [type(x) for x in msg["obstacle_xy"]] == [float, float]
    if kind == "move":
        assert math.copysign(1.0, msg["pos"][1]) == -1.0  # -0.0 stays -0.0


def test_protocol_md_states_the_version_and_size_limits_of_the_code():
    import re
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[3] / "docs" / "protocol.md").read_text()
    assert f"| `v` | int | schema version, `{wire.VERSION}`" in doc and f"`v` is {wire.VERSION} " in doc
    units = {"": 1, " KiB": 1 << 10, " MiB": 1 << 20}
    limits = {k: int(n) * units[u] for k, n, u in re.findall(r"^\| `(\w+)` \((\d+)( KiB| MiB|)\) \|", doc, re.M)}
    assert limits == {kind: limit for kind, (limit, _) in wire.SCHEMAS.items()}

"""World protocol logic against a fake bus: joins, move validation, deadlines, respawn orders.

Only public interfaces: the session's `dispatch`, the lockstep loop driven tick by tick
(`LockstepWorld.tick`)."""

import asyncio

import numpy as np

from foresight import wire
from foresight.bus import Sample
from foresight.core.nodeopts import WorldOptions
from foresight.core.params import Config
from tests.fakes import FakeBus, FakeQuery
from world.lockstep import LockstepWorld
from world.session import WorldSession

RUN = "w1"
CFG = Config().replace(run__method="naive", run__robots=3, obstacles__count=2, run__steps=5)


class _World:
    """A lockstep world's session and loop, as one handle for the tests."""

    def __init__(self, **kw):
        self.bus = FakeBus()
        self.s = WorldSession(WorldOptions(run=RUN, **kw), self.bus, CFG)
        self.loop = LockstepWorld(self.s)
        self.sim, self.c, self.inbox, self.cell_size = self.s.sim, self.s.c, self.s.inbox, self.s.cell_size
        self.dispatch, self.tick, self.events = self.s.dispatch, self.loop.tick, self.s.record.events


def _world(**kw):
    w = _World(**kw)
    return w, w.bus


def _join(node, payload):
    q = FakeQuery(wire.join_key(RUN), payload)
    node.dispatch(q)
    assert q.closed  # always finalized, answered or not
    return wire.decode("join_reply", q.replies[0][1])


def test_join_answers_and_garbage_join_is_refused():
    node, _ = _world()
    rep = _join(node, wire.encode("join_request", seq=1, time=0.0, want=None, pid=1, host="h"))
    assert rep["ok"] and rep["id"] == 0 and rep["m"] == 2
    np.testing.assert_array_equal(rep["pos"], node.sim.initial[0])
    assert Config().replace(**{}).to_dict().keys() == rep["config"].keys()
    bad = _join(node, b"\x00\x01")
    assert not bad["ok"] and "malformed" in bad["error"] and node.c.malformed == 1
    taken = _join(node, wire.encode("join_request", seq=2, time=0.0, want=0, pid=1, host="h"))
    assert not taken["ok"] and "taken" in taken["error"]


def _activate_all(node):
    for _ in range(3):
        rid, _ = node.sim.join()
        node.dispatch(Sample(wire.alive_key(RUN, "robot", rid), b"", "put"))
    node.sim.start()


def _move(rid, t, pos, seq):
    return Sample(wire.move_key(RUN, rid), wire.encode("move", seq=seq, time=0.0, t=t, id=rid, pos=list(pos)))


def test_moves_are_validated():
    node, _ = _world()
    _activate_all(node)
    node.dispatch(_move(0, 0, node.sim.pos[0], seq=1))
    node.dispatch(_move(0, 0, node.sim.pos[0], seq=1))  # replayed
    node.dispatch(_move(1, 7, node.sim.pos[1], seq=1))  # wrong tick
    node.dispatch(Sample(wire.move_key(RUN, 2), wire.encode("move", seq=1, time=0.0, t=0, id=1, pos=[0.0, 0.0])))
    node.dispatch(Sample(wire.move_key(RUN, 2), b"\xc1"))
    node.dispatch(Sample(f"swarm/{RUN}/move/two", b""))
    assert list(node.loop.moves) == [0]
    assert node.c.duplicate == 1 and node.c.stale == 1 and node.c.malformed == 3


def test_a_silent_robot_is_held_then_dropped_and_the_tick_goes_on():
    node, bus = _world(move_deadline=0.3, pose_deadline=0.1, max_missed=2)
    _activate_all(node)

    async def tick(seq, respawns):
        t = node.sim.t
        for rid in (0, 1):  # robot 2 says nothing; moves are not urgent (the world wakes for all)
            node.inbox.push(_move(rid, t, node.sim.pos[rid], seq), urgent=False)
        return await node.tick(respawns)

    async def two_ticks():
        respawns = await tick(1, [])
        assert node.loop.missed[2] == 1 and 2 in node.sim.pos
        held = node.sim.pos[2].copy()
        await tick(2, respawns)
        return held

    held = asyncio.run(two_ticks())
    assert node.loop.missed == {0: 0, 1: 0} and node.c.move_misses == 2  # the two that moved were counted
    assert 2 not in node.sim.pos
    assert [e for e in node.events if e["event"] == "lost"] == [
        {"event": "lost", "tick": 1, "robot": 2, "reason": "deadline"}]
    ticks = [wire.decode("tick", p) for k, p in bus.puts if k == wire.tick_key(RUN)]
    assert [t["t"] for t in ticks] == [0, 1]
    # "you are still here": tick 1's cell states put robot 2 where it was at tick 0
    at1 = [s for s in _states(bus, 1).values() if 2 in s[2]]
    assert len(at1) == 1
    k = at1[0][2].index(2)
    assert at1[0][3][2 * k:2 * k + 2] == [float(held[0]), float(held[1])]


def test_a_dead_robot_is_removed_without_waiting():
    node, _ = _world(move_deadline=60.0, pose_deadline=1.0)
    _activate_all(node)

    async def tick():
        node.inbox.offer(_move(0, 0, node.sim.pos[0], 1))
        node.inbox.offer(_move(1, 0, node.sim.pos[1], 1))
        node.inbox.offer(Sample(wire.alive_key(RUN, "robot", 2), b"", "delete"))
        async with asyncio.timeout(30):  # far below the 60 s deadline
            return await node.tick([])

    asyncio.run(tick())
    assert node.sim.t == 1 and 2 not in node.sim.pos
    assert node.events[-1] == {"event": "lost", "tick": 0, "robot": 2, "reason": "liveliness"}


def _views(bus, t=None):
    """(cell, view) of every view put (of tick t)."""
    out = [(wire.parse_key(RUN, k).args, wire.decode("view", p)) for k, p in bus.puts
           if wire.parse_key(RUN, k).kind == "view"]
    return [(c, v) for c, v in out if t is None or v["t"] == t]


def _states(bus, t):
    """cell -> [cx, cy, robots, robot_xy, obstacles, obstacle_xy] at t, from the views of t."""
    return {(st[0], st[1]): st for _, v in _views(bus, t) for st in v["cells"]}


def _one_tick(node):
    async def tick():
        for rid in range(3):
            node.inbox.offer(_move(rid, 0, node.sim.pos[rid], 1))
        await node.tick([])

    asyncio.run(tick())


def test_views_precede_the_tick_and_hold_every_cell_a_robot_there_may_sense():
    node, bus = _world()
    _activate_all(node)
    before = {rid: p.tolist() for rid, p in node.sim.pos.items()}
    _one_tick(node)
    kinds = [wire.parse_key(RUN, k).kind for k, _ in bus.puts]
    first_tick = kinds.index("tick")
    assert set(kinds[:first_tick]) == {"view"}  # no `cell` states unless asked for
    tick = wire.decode("tick", bus.puts[first_tick][1])
    occupied = {(c[0], c[1]): c for c in tick["cells"]}
    views = _views(bus, 0)
    # one view per cell holding a robot, of that cell, on its key
    assert sorted(c for c, _ in views) == sorted(c for c, e in occupied.items() if e[2])
    assert all(v["cx"] == c[0] and v["cy"] == c[1] for c, v in views)
    for c, v in views:  # exactly the occupied cells of its block, as the tick lists them
        block = wire.view_block(c, CFG.robot.sensing_range, node.cell_size)
        assert [(s[0], s[1]) for s in v["cells"]] == [b for b in block if b in occupied]
        assert all([s[0], s[1], s[2], s[4]] == list(occupied[(s[0], s[1])]) for s in v["cells"])
    states = _states(bus, 0)
    assert sorted(r for s in states.values() for r in s[2]) == [0, 1, 2]
    near = {b for c, _ in views for b in wire.view_block(c, CFG.robot.sensing_range, node.cell_size)}
    # every obstacle near a robot's cell; one far from all of them is in no view
    assert sorted(o for s in states.values() for o in s[4]) == sorted(o for c, e in occupied.items() if c in near
                                                                      for o in e[3])
    for s in states.values():
        for k, rid in enumerate(s[2]):
            assert s[3][2 * k:2 * k + 2] == before[rid]
            assert wire.cell_of(s[3][2 * k:2 * k + 2], node.cell_size) == (s[0], s[1])


def test_cell_states_too_when_asked_for_them():
    node, bus = _world(cell_states="on")
    _activate_all(node)
    _one_tick(node)
    kinds = [wire.parse_key(RUN, k).kind for k, _ in bus.puts]
    first_tick = kinds.index("tick")
    assert set(kinds[:first_tick]) == {"cell", "view"}
    cells = [wire.decode("cell", p) for k, p in bus.puts[:first_tick] if wire.parse_key(RUN, k).kind == "cell"]
    tick = wire.decode("tick", bus.puts[first_tick][1])
    assert [[s["cx"], s["cy"], s["robots"], s["obstacles"]] for s in cells] == [list(c) for c in tick["cells"]]


# -- the realtime loop, on a clock the test moves -----------------------------------------
def _pose(rid, pos, seq, time, life=1):
    cx, cy = wire.cell_of(pos, CFG.robot.sensing_range * (1 + 1e-6))
    return Sample(wire.pose_key(RUN, (cx, cy), rid),
                  wire.encode("pose", seq=seq, time=time, t=seq, id=rid, pos=[float(pos[0]), float(pos[1])], life=life))


def test_the_realtime_world_ticks_on_its_clock_and_drops_a_silent_robot():
    from tests.fakes import ManualClock
    from world.realtime import RealtimeWorld

    clock = ManualClock()
    bus = FakeBus()
    session = WorldSession(WorldOptions(run=RUN, clock="realtime", rate=10.0, silent_timeout=0.35), bus,
                           CFG.replace(run__steps=10), clock)
    world = RealtimeWorld(session)
    sim = session.sim
    for _ in range(3):
        rid, _ = sim.join()
        session.dispatch(Sample(wire.alive_key(RUN, "robot", rid), b"", "put"))
    sim.start()
    for rid in range(3):  # heard at the start (as a robot joining mid-run is)
        world.heard[rid] = (clock.now(), 1)

    async def go():
        task = asyncio.create_task(world.run())
        for k in range(10):  # robots 0 and 1 report every period; robot 2 stays silent
            for rid in (0, 1):
                session.inbox.push(_pose(rid, sim.pos[rid], k + 1, clock.now()), urgent=False)
            await clock.advance(0.1)
        return await asyncio.wait_for(task, 5)

    asyncio.run(go())
    ticks = [wire.decode("tick", p) for k, p in bus.puts if k == wire.tick_key(RUN)]
    assert [t["t"] for t in ticks] == list(range(10))  # one period per 0.1 s of its clock
    lost = [e for e in session.record.events if e["event"] == "lost"]
    assert [(e["robot"], e["reason"]) for e in lost] == [(2, "silent")]
    # silent for more than 0.35 s: dropped at the first period after that, not before
    assert 0.35 < session.record.tick_starts[lost[0]["tick"]] - session.record.tick_starts[0] <= 0.45
    assert set(sim.pos) == {0, 1} and session.c.malformed == 0


def _log_page(node, payload, key=None):
    q = FakeQuery(key or wire.event_log_key(RUN), payload)
    node.dispatch(q)
    assert q.closed  # always finalized, answered or not
    return [wire.decode("event_page", p) for _, p in q.replies]


def test_the_event_log_serves_every_published_event_by_page():
    """The log holds each event's payload exactly as put on event/<kind>, in order; a query
    reads it from any position, at most `limit` at a time; junk is counted, never answered."""
    node, bus = _world()
    for rid in range(3):
        node.s.event("lost", tick=rid, robot=rid, reason="test")
    published = [(k.rsplit("/", 1)[1], p) for k, p in bus.puts if k.startswith(f"swarm/{RUN}/event/")]
    assert len(published) == 3

    def query(since, limit):
        return wire.encode("event_query", seq=1, time=0.0, since=since, limit=limit)

    (page,) = _log_page(node, query(0, 2))
    assert (page["since"], page["total"]) == (0, 3) and [tuple(e) for e in page["events"]] == published[:2]
    (page,) = _log_page(node, query(2, 256))
    assert [tuple(e) for e in page["events"]] == published[2:]
    (page,) = _log_page(node, query(7, 1))  # past the end: nothing, and the log's length
    assert page["events"] == [] and page["total"] == 3
    for junk in (b"", b"\xc1", wire.encode("event_query", seq=1, time=0.0, since=0, limit=1)[:-1]):
        assert _log_page(node, junk) == []
    assert node.c.malformed == 3
    assert _log_page(node, query(0, 1), key=f"swarm/{RUN}/*") == [] and node.c.unexpected == 1

"""Agent protocol logic against a fake bus: validation, windows, cell focus, one tick.

Only public interfaces: the session joins through the fake bus (a join reply queued for its
query), the lockstep loop is driven tick by tick (`LockstepLoop.tick`)."""

import asyncio

import numpy as np

from agent.lockstep import LockstepLoop
from agent.robot import Robot
from agent.session import AgentSession
from core import wire
from core.bus import Sample
from core.nodeopts import AgentOptions
from core.params import Config
from tests.fakes import FakeBus

RUN = "t1"
CFG = Config().replace(run__method="naive", obstacles__count=1)
SIZE = CFG.robot.sensing_range * (1 + 1e-6)
FOCUS = CFG.robot.sensing_range + CFG.robot.step * (1 + 1e-6)


def join_reply(pos, cfg=CFG, pose_deadline=1.0, t=0, **extra):
    return wire.encode("join_reply", seq=1, time=0.0, ok=True, error="", id=3, pos=list(pos), t=t, m=1,
                       cell_size=SIZE, config=cfg.to_dict(), pose_deadline=pose_deadline, steps=100, **extra)


def joined(pos=(1.0, 1.0), clock=None, **reply):
    """A session that has joined as robot 3 at pos (through the fake bus)."""
    bus = FakeBus()
    bus.answer(wire.join_key(RUN), join_reply(pos, **reply))
    session = AgentSession(AgentOptions(run=RUN), bus, clock)
    asyncio.run(session.join())
    return session, bus


def _node(pos=(1.0, 1.0), **reply):
    session, bus = joined(pos, **reply)
    return LockstepLoop(session), bus


def test_joining_declares_the_focus_before_the_token():
    session, bus = joined()
    kinds = [k for k, _ in bus.declared]
    assert kinds[-1] == "token" and "ring" in kinds and bus.declared[-1][1] == wire.alive_key(RUN, "robot", 3)
    assert session.robot.id == 3 and session.mode == "lockstep"


def _cell(t, cell, robots=(), obstacles=(), seq=1):
    """A cell state: robots / obstacles as {id: (x, y)}."""
    rob, obs = dict(robots), dict(obstacles)
    return Sample(wire.cell_key(RUN, cell), wire.encode(
        "cell", seq=seq, time=0.0, t=t, cx=cell[0], cy=cell[1],
        robots=sorted(rob), robot_xy=[c for k in sorted(rob) for c in rob[k]],
        obstacles=sorted(obs), obstacle_xy=[c for k in sorted(obs) for c in obs[k]]))


def test_garbage_is_counted_and_dropped():
    node, bus = _node()
    for item in (Sample(wire.tick_key(RUN), b"\xff\x00garbage"),
                 Sample(wire.cell_key(RUN, (0, 0)), b"\x93\x01\x02"),
                 Sample("swarm/other-run/tick", b""),
                 _cell(0, (1, 0), {5: (1.0, 1.0)})):  # a state that lies about its cell...
        node.s.dispatch(item)
    lying = _cell(0, (0, 0), {5: (1.0, 1.0)})
    bus.deliver(Sample(wire.cell_key(RUN, (1, 0)), lying.payload))  # ... on the key of another
    bus.deliver(_cell(0, (0, 0), {6: (9.5, 1.0)}))  # a robot outside the cell it is listed in
    node.s.collect()
    assert node.s.stats.malformed == 6
    assert node.s.latest_tick is None and not any(node.snaps.values())


def test_stale_and_duplicate_cell_states_are_dropped():
    node, bus = _node()
    node.s.t = 5
    for t in (4, 99, 5):
        bus.deliver(_cell(t, (0, 0), {1: (2.0, 2.0)}))
    bus.deliver(_cell(5, (0, 0), {1: (2.5, 2.0)}, seq=2))
    node.s.collect()
    assert node.s.stats.stale == 2 and node.s.stats.duplicate == 1
    assert node.snaps[5][(0, 0)]["robot_xy"] == [2.0, 2.0]


def test_focus_covers_range_plus_a_step_and_follows_the_robot():
    node, bus = _node((1.0, 1.0))
    want = {wire.cell_key(RUN, c) for c in wire.cells_covering((1.0, 1.0), FOCUS, SIZE)}
    assert set(bus.subs("ring")) == want and len(want) == 8  # (1, 1)'s nearest corner is 9.9 away
    node.s.focus(np.array([9.0, 1.0]))  # one cell to the right: 3 new, 3 released
    assert set(bus.subs("ring")) == {wire.cell_key(RUN, c) for c in wire.cells_covering((9.0, 1.0), FOCUS, SIZE)}
    assert wire.cell_key(RUN, (2, 0)) in bus.subs("ring") and wire.cell_key(RUN, (-1, 0)) not in bus.subs("ring")


def test_one_tick_uses_the_world_s_cells_and_moves_like_the_robot():
    node, bus = _node((1.0, 1.0))
    twin = Robot(3, [1.0, 1.0], CFG, 1)
    others = {7: np.array([2.0, 3.0]), 8: np.array([-4.0, 1.5])}
    obstacle = np.array([3.0, 1.0])
    tick = {"t": 0, "end": False, "respawns": [], "cells": [[0, 0, [3, 7], [0]], [-1, 0, [8], []]]}
    node.s.latest_tick = tick
    bus.deliver(_cell(0, (0, 0), {3: (1.0, 1.0), 7: tuple(others[7])}, {0: tuple(obstacle)}))

    async def go():
        async def late():  # the other cell comes while the node waits for it
            await asyncio.sleep(0.05)
            bus.deliver(_cell(0, (-1, 0), {8: tuple(others[8])}))
        task = asyncio.create_task(late())
        ok = await node.tick(tick)
        await task
        return ok

    assert asyncio.run(go())
    assert node.s.stats.pose_timeouts == 0 and node.s.stats.ticks == 1 and node.s.stats.malformed == 0
    expected = twin.step(0, others, {0: obstacle})
    kinds = [wire.parse_key(RUN, k).kind for k, _ in bus.puts]
    assert kinds == ["move"]
    move = wire.decode("move", bus.puts[-1][1])
    assert move["t"] == 0 and move["id"] == 3
    np.testing.assert_array_equal(move["pos"], expected)
    assert node.s.stats.sensed == {"7": [0, 0], "8": [0, 0]}


def test_the_world_s_position_wins_over_our_own_belief():
    """A move that was not accepted: the cell state says where we are."""
    node, bus = _node((1.0, 1.0))
    node.s.robot.pos = np.array([1.4, 1.0])  # what we moved to; the world held us at (1, 1)
    tick = {"t": 1, "end": False, "respawns": [], "cells": [[0, 0, [3], []]]}
    node.s.latest_tick = tick
    bus.deliver(_cell(1, (0, 0), {3: (1.0, 1.0)}))
    assert asyncio.run(node.tick(tick))
    np.testing.assert_array_equal(node.s.robot.last_pos, [1.0, 1.0])


def test_a_missing_cell_state_costs_the_pose_deadline_then_the_tick_goes_on():
    node, bus = _node((1.0, 1.0), pose_deadline=0.2)
    tick = {"t": 0, "end": False, "respawns": [], "cells": [[0, 0, [3], []], [-1, 0, [8], []]]}
    node.s.latest_tick = tick
    bus.deliver(_cell(0, (0, 0), {3: (1.0, 1.0)}))
    assert asyncio.run(node.tick(tick))
    assert node.s.stats.pose_timeouts == 1 and node.s.stats.ticks == 1  # moved with what it had


def test_a_robot_missing_from_its_cell_after_being_counted_leaves():
    node, _ = _node()
    node.was_member = True
    tick = {"t": 4, "end": False, "respawns": [], "cells": [[0, 0, [1], []]]}
    node.s.latest_tick = tick
    assert asyncio.run(node.tick(tick)) is False

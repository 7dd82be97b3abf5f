"""Agent protocol logic against a fake bus: validation, windows, cell focus, one tick."""

import asyncio

import numpy as np

from agent.node import AgentNode, AgentOptions
from agent.robot import Robot
from core import wire
from core.bus import Sample
from core.params import Config
from tests.fakes import FakeBus

RUN = "t1"
CFG = Config().replace(run__method="naive", obstacles__count=1)
SIZE = CFG.robot.sensing_range * (1 + 1e-6)


def _node(pos=(1.0, 1.0)):
    bus = FakeBus()
    node = AgentNode(AgentOptions(run=RUN), bus)
    node._joined({"id": 3, "pos": list(pos), "m": 1, "cell_size": SIZE, "pose_deadline": 1.0, "t": 0}, CFG)
    node._focus(node.robot.pos)
    return node, bus


def _pose(t, rid, pos, seq=1):
    key = wire.robot_key(RUN, wire.cell_of(pos, SIZE), rid)
    return Sample(key, wire.encode("pose", seq=seq, time=0.0, t=t, id=rid, pos=list(pos)))


def test_garbage_is_counted_and_dropped():
    node, _ = _node()
    for item in (Sample(wire.tick_key(RUN), b"\xff\x00garbage"),
                 Sample(wire.robot_key(RUN, (0, 0), 5), b"\x93\x01\x02"),
                 Sample("swarm/other-run/tick", b""),
                 Sample(wire.robot_key(RUN, (0, 0), 5),  # a pose that lies about its cell
                        wire.encode("pose", seq=1, time=0.0, t=0, id=5, pos=[20.0, 20.0])),
                 Sample(wire.robot_key(RUN, (0, 0), 6),  # ... or about its id
                        wire.encode("pose", seq=1, time=0.0, t=0, id=5, pos=[1.0, 1.0]))):
        node._dispatch(item)
    assert node.stats.malformed == 5
    assert node.latest_tick is None and all(not f.robots for f in node.frames.values())


def test_stale_and_duplicate_poses_are_dropped():
    node, _ = _node()
    node.floor_t = 5
    node._dispatch(_pose(4, 1, (2.0, 2.0)))
    node._dispatch(_pose(99, 1, (2.0, 2.0)))
    node._dispatch(_pose(5, 1, (2.0, 2.0)))
    node._dispatch(_pose(5, 1, (2.5, 2.0), seq=2))
    assert node.stats.stale == 2 and node.stats.duplicate == 1
    np.testing.assert_array_equal(node.frames[5].robots[1], [2.0, 2.0])


def test_cell_focus_follows_the_robot():
    node, bus = _node((1.0, 1.0))
    cells = [wire.robot_cell_sub(RUN, c) for c in wire.cells_around((0, 0))]
    assert set(cells) <= set(bus.subs()) and len(bus.subs()) == 18
    node._focus(np.array([9.0, 1.0]))  # one cell to the right: 3 + 3 new, 3 + 3 released
    assert len(bus.subs()) == 18
    assert wire.robot_cell_sub(RUN, (2, 0)) in bus.subs()
    assert wire.robot_cell_sub(RUN, (-1, 0)) not in bus.subs()


def test_one_tick_waits_for_the_announced_poses_and_moves_like_the_robot():
    node, bus = _node((1.0, 1.0))
    twin = Robot(3, [1.0, 1.0], CFG, 1)
    others = {7: np.array([2.0, 3.0]), 8: np.array([-4.0, 1.5])}
    obstacle = np.array([3.0, 1.0])
    tick = {"t": 0, "end": False, "respawns": [], "place": [],
            "cells": [[0, 0, [3, 7], [0]], [-1, 0, [8], []]]}
    node.latest_tick = tick

    async def go():
        for rid, p in others.items():  # they arrive while the node waits
            node.inbox.offer(_pose(0, rid, p))
        node.inbox.offer(Sample(wire.obstacle_key(RUN, wire.cell_of(obstacle, SIZE), 0),
                                wire.encode("obstacle", seq=1, time=0.0, t=0, id=0, pos=list(obstacle))))
        return await node._tick(tick)

    assert asyncio.run(go())
    assert node.stats.pose_timeouts == 0 and node.stats.ticks == 1 and node.stats.malformed == 0
    expected = twin.step(0, others, {0: obstacle})
    kinds = [wire.parse_key(RUN, k).kind for k, _ in bus.puts]
    assert kinds == ["robot", "move"]
    move = wire.decode("move", bus.puts[-1][1])
    assert move["t"] == 0 and move["id"] == 3
    np.testing.assert_array_equal(move["pos"], expected)


def test_a_robot_missing_from_its_cell_after_being_counted_leaves():
    node, _ = _node()
    node.was_member = True
    tick = {"t": 4, "end": False, "respawns": [], "place": [], "cells": [[0, 0, [1], []]]}
    node.latest_tick = tick
    assert asyncio.run(node._tick(tick)) is False

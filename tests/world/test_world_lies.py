"""The world against a lying robot, on a fake bus: invalid moves are held, counted, and the
max_invalid-th drops the robot; a forged huge seq locks no robot out (lockstep and realtime).

Only public interfaces: the session's `dispatch`, the loops' `tick` / `period`, the summary."""

import asyncio

import numpy as np

from foresight import wire
from foresight.bus import Sample
from foresight.core.nodeopts import WorldOptions
from foresight.core.params import Config
from tests.fakes import FakeBus
from world.lockstep import LockstepWorld
from world.realtime import RealtimeWorld
from world.session import WorldSession

RUN = "w1"
CFG = Config().replace(run__method="naive", run__robots=2, obstacles__count=0, run__steps=10)


def _world(loop_cls, **kw):
    s = WorldSession(WorldOptions(run=RUN, **kw), FakeBus(), CFG)
    loop = loop_cls(s)
    for _ in range(CFG.run.robots):
        rid, _ = s.sim.join()
        s.dispatch(Sample(wire.alive_key(RUN, "robot", rid), b"", "put"))
    s.sim.start()
    return s, loop


def _move(rid, t, pos, seq):
    return Sample(wire.move_key(RUN, rid), wire.encode("move", seq=seq, time=0.0, t=t, id=rid, pos=list(pos)))


def _lost(s):
    return [(e["robot"], e["reason"]) for e in s.record.of("lost")]


def test_lockstep_holds_invalid_moves_and_drops_the_liar_after_max_invalid():
    s, loop = _world(LockstepWorld, max_invalid=3, move_deadline=0.5, pose_deadline=0.1)
    step = CFG.robot.step
    lies = [[1e300, 1e300], [100.0, 100.0], None]  # None: three steps from where it is
    for t, lie in enumerate(lies):
        p0, p1 = s.sim.pos[0].copy(), s.sim.pos[1].copy()
        honest = p1 + np.array([0.5 * step, 0.0])
        far = p0 + np.array([3 * step, 0.0]) if lie is None else lie
        s.inbox.push(_move(0, t, far, seq=2**62 if t == 0 else 1))  # a huge seq, then a small one
        s.inbox.push(_move(1, t, honest, seq=t + 1))  # both taken during the tick
        asyncio.run(loop.tick([]))
        np.testing.assert_array_equal(s.sim.pos[1], honest)  # the honest robot moved as it said
        if t < 2:
            np.testing.assert_array_equal(s.sim.pos[0], p0)  # held: the lie is not recorded
    assert 0 not in s.sim.pos and _lost(s) == [(0, "invalid moves")]
    summary = s.summary(0.0, 1.0, loop.summary_extra())
    assert summary["invalid_moves"] == 3 and summary["invalid_moves_by_robot"] == {"0": 3}
    assert summary["move_misses"] == 0  # held, not missed
    # a forged move of robot 1 with a huge seq for a past tick locks robot 1 out of nothing
    t, stale = s.sim.t, s.c.stale
    to = s.sim.pos[1] + np.array([0.0, 0.5 * step])
    s.inbox.push(_move(1, t - 1, s.sim.pos[1], seq=2**62))
    s.inbox.push(_move(1, t, to, seq=5))
    asyncio.run(loop.tick([]))
    np.testing.assert_array_equal(s.sim.pos[1], to)
    assert s.c.stale == stale + 1 and s.c.move_misses == 0 and _lost(s) == [(0, "invalid moves")]


def _pose(rid, pos, seq, life=1, t=0):
    cell = wire.cell_of(pos, CFG.robot.sensing_range * (1.0 + 1e-6))
    return Sample(wire.pose_key(RUN, cell, rid),
                  wire.encode("pose", seq=seq, time=0.0, t=t, id=rid, pos=list(pos), life=life))


def test_realtime_bounds_the_seq_jump_and_judges_poses():
    s, loop = _world(RealtimeWorld, clock="realtime", max_invalid=3)
    step = CFG.robot.step
    p = s.sim.pos[1].copy()
    s.dispatch(_pose(1, p + np.array([0.5 * step, 0.0]), seq=2**62))  # forged: a huge seq is an invalid move
    assert s.c.invalid == {1: 1} and 1 not in loop.moves
    s.dispatch(_pose(1, p + np.array([0.5 * step, 0.0]), seq=3))  # the real robot's poses still count
    np.testing.assert_array_equal(loop.moves[1], p + np.array([0.5 * step, 0.0]))
    s.dispatch(_pose(1, p + np.array([0.5 * step + 2.5 * step, 0.0]), seq=5))  # 2.5 steps in 2 seqs: too far
    assert s.c.invalid == {1: 2}
    s.dispatch(_pose(1, p + np.array([0.5 * step + 1.5 * step, 0.0]), seq=5))  # 1.5 steps in 2 seqs: a dropped pose
    np.testing.assert_array_equal(loop.moves[1], p + np.array([2.0 * step, 0.0]))
    s.dispatch(_pose(1, [100.0, 100.0], seq=6))  # outside the arena: the third
    assert 1 not in s.sim.pos and _lost(s) == [(1, "invalid moves")]

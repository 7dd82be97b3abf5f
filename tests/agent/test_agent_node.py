"""Agent protocol logic against a fake bus: validation, windows, the view focus, one tick.

Only public interfaces: the session joins through the fake bus (a join reply queued for its
query), the lockstep loop is driven tick by tick (`LockstepLoop.tick`)."""

import asyncio
import dataclasses

import numpy as np
import pytest

from agent.lockstep import LockstepLoop
from agent.robot import Robot
from agent.session import AgentSession, JoinError
from foresight import wire
from foresight.bus import Sample
from foresight.core.nodeopts import AgentOptions
from foresight.core.params import Config
from tests.fakes import FakeBus, ManualClock

RUN = "t1"
CFG = Config().replace(run__method="naive", obstacles__count=1)
SIZE = CFG.robot.sensing_range * (1 + 1e-6)


def join_reply(pos, cfg=CFG, pose_deadline=1.0, t=0, cell_size=SIZE, config=None, ok=True, error="", **extra):
    return wire.encode("join_reply", seq=1, time=0.0, ok=ok, error=error, id=3, pos=list(pos), t=t, m=1,
                       cell_size=cell_size, config=config or cfg.to_dict(), pose_deadline=pose_deadline, steps=100,
                       **extra)


def joined(pos=(1.0, 1.0), node_clock=None, **reply):
    """A session that has joined as robot 3 at pos (through the fake bus), on node_clock."""
    bus = FakeBus()
    bus.answer(wire.join_key(RUN), join_reply(pos, **reply))
    session = AgentSession(AgentOptions(run=RUN), bus, node_clock)
    asyncio.run(session.join())
    return session, bus


def _node(pos=(1.0, 1.0), node_clock=None, **reply):
    session, bus = joined(pos, node_clock, **reply)
    return LockstepLoop(session), bus


def test_joining_declares_the_focus_before_the_token():
    session, bus = joined()
    kinds = [k for k, _ in bus.declared]
    assert kinds[-1] == "token" and "ring" in kinds and bus.declared[-1][1] == wire.alive_key(RUN, "robot", 3)
    assert session.robot.id == 3 and session.terms.clock == "lockstep"


def _tick_msg(t, cells):
    """The tick t listing cells [cx, cy, robot ids, obstacle ids], as the robot decodes it."""
    return wire.decode("tick", wire.encode("tick", seq=1, time=0.0, t=t, end=False, cells=cells, respawns=[]))


def test_the_join_terms_are_one_frozen_record_taken_whole():
    session, _ = joined((1.0, 2.0), clock="realtime", rate=20.0, expire=0.25, t=7)
    terms = session.terms
    assert (terms.id, terms.pos, terms.t, terms.m, terms.steps, terms.cell_size, terms.pose_deadline) == (
        3, (1.0, 2.0), 7, 1, 100, SIZE, 1.0)
    assert (terms.clock, terms.rate, terms.expire, terms.relay, terms.direct_poses) == (
        "realtime", 20.0, 0.25, False, True)
    assert terms.cfg == CFG and terms.focus_radius == CFG.robot.sensing_range + CFG.robot.step * (1 + 1e-6)
    assert session.t == 7 and session.robot.id == 3
    with pytest.raises(dataclasses.FrozenInstanceError):
        terms.rate = 1.0  # type: ignore[misc]
    lockstep = joined()[0].terms
    assert (lockstep.clock, lockstep.rate, lockstep.expire, lockstep.relay, lockstep.direct_poses) == (
        "lockstep", 10.0, 0.5, False, False)


def test_a_join_reply_with_unusable_terms_is_malformed_and_a_refusal_ends_the_join():
    bus = FakeBus()
    for bad in (join_reply((1.0, 1.0), cell_size=0.0), join_reply((1.0, 1.0), pose_deadline=0.0),
                join_reply((1.0, 1.0), clock="realtime", rate=0.0, expire=0.5),
                join_reply((1.0, 1.0), clock="realtime", rate=10.0, expire=-1.0),
                join_reply((1.0, 1.0), config={"run": {"method": "no such method"}})):
        bus.answer(wire.join_key(RUN), bad)
    bus.answer(wire.join_key(RUN), join_reply((4.0, 1.0)))
    session = AgentSession(AgentOptions(run=RUN), bus)
    assert asyncio.run(session.ask()).pos == (4.0, 1.0) and session.stats.malformed == 5
    with pytest.raises(RuntimeError, match="not joined"):
        session.terms  # noqa: B018  # asked, not joined: no terms yet
    bus.answer(wire.join_key(RUN), join_reply((1.0, 1.0), ok=False, error="id 3 is taken"))
    with pytest.raises(JoinError, match="id 3 is taken"):
        asyncio.run(session.ask())


def _view(t, cell, states=None, seq=1, time=0.0, key=None, times=None):
    """The view of `cell` at t: states {cell: (robots {id: (x, y)}, obstacles {id: (x, y)})}
    (default: the cell itself, empty); times: one list of sample times per cell (relay)."""
    cells = []
    for c, (rob, obs) in sorted((states or {cell: ({}, {})}).items()):
        cells.append([c[0], c[1], sorted(rob), [v for k in sorted(rob) for v in rob[k]],
                      sorted(obs), [v for k in sorted(obs) for v in obs[k]]])
    extra = {} if times is None else {"robot_time": times}
    return Sample(wire.view_key(RUN, key or cell), wire.encode("view", seq=seq, time=time, t=t, cx=cell[0],
                                                               cy=cell[1], cells=cells, **extra))


def test_garbage_is_counted_and_dropped():
    node, bus = _node()
    for item in (Sample(wire.tick_key(RUN), b"\xff\x00garbage"),
                 Sample("swarm/other-run/tick", b"")):
        node.s.dispatch(item)
    here = {(0, 0): ({5: (1.0, 1.0)}, {})}
    for item in (Sample(wire.view_key(RUN, (0, 0)), b"\x93\x01\x02"),
                 _view(0, (1, 0), {(1, 0): ({5: (9.0, 1.0)}, {})}, key=(0, 0)),  # the view of another cell
                 _view(0, (0, 0), {**here, (2, 0): ({6: (17.0, 1.0)}, {})}),  # a cell outside its block
                 _view(0, (0, 0), {(0, 0): ({6: (9.5, 1.0)}, {})}),  # a robot outside the cell it is listed in
                 _view(0, (0, 0), {(0, 0): ({}, {0: (1.0, -0.5)})})):  # an obstacle likewise
        bus.deliver(item)
    node.s.collect()
    assert node.s.stats.malformed == 7
    assert node.s.latest_tick is None and not any(node.snaps.values())


def test_stale_and_duplicate_views_are_dropped():
    node, bus = _node()
    node.s.t = 5
    for t in (4, 99, 5):
        bus.deliver(_view(t, (0, 0), {(0, 0): ({1: (2.0, 2.0)}, {})}))
    bus.deliver(_view(5, (0, 0), {(0, 0): ({1: (2.5, 2.0)}, {})}, seq=2))
    node.s.collect()
    assert node.s.stats.stale == 2 and node.s.stats.duplicate == 1
    assert node.snaps[5][(0, 0)][3] == [2.0, 2.0]


def test_focus_is_the_view_of_our_cell_and_of_the_cell_we_move_to():
    node, bus = _node((1.0, 1.0))
    assert bus.subs("ring") == [wire.view_key(RUN, (0, 0))]  # one subscription, whatever the range
    node.s.focus(np.array([7.9, 1.0]), np.array([8.2, 1.0]))  # crossing into the next cell
    assert bus.subs("ring") == sorted([wire.view_key(RUN, (0, 0)), wire.view_key(RUN, (1, 0))])
    node.s.focus(np.array([8.2, 1.0]), np.array([8.6, 1.0]))  # then the old one is released
    assert bus.subs("ring") == [wire.view_key(RUN, (1, 0))]


def test_one_tick_uses_the_world_s_cells_and_moves_like_the_robot():
    clock = ManualClock()
    node, bus = _node((1.0, 1.0), clock)
    twin = Robot(3, [1.0, 1.0], CFG, 1)
    others = {7: np.array([2.0, 3.0]), 8: np.array([-4.0, 1.5])}
    obstacle = np.array([3.0, 1.0])
    tick = _tick_msg(0, [[0, 0, [3, 7], [0]], [-1, 0, [8], []]])
    node.s.latest_tick = tick

    async def go():
        task = asyncio.create_task(node.tick(tick))
        await clock.advance(0.05)
        assert not task.done()  # it waits for the view of its cell
        bus.deliver(_view(0, (0, 0), {(0, 0): ({3: (1.0, 1.0), 7: tuple(others[7])}, {0: tuple(obstacle)}),
                                      (-1, 0): ({8: tuple(others[8])}, {})}))  # ... which comes late
        await clock.advance(0.05)  # its next look at the rings
        return await asyncio.wait_for(task, 5)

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
    tick = _tick_msg(1, [[0, 0, [3], []]])
    node.s.latest_tick = tick
    bus.deliver(_view(1, (0, 0), {(0, 0): ({3: (1.0, 1.0)}, {})}))
    assert asyncio.run(node.tick(tick))
    np.testing.assert_array_equal(node.s.robot.last_pos, [1.0, 1.0])


def test_a_missing_cell_state_costs_the_pose_deadline_then_the_tick_goes_on():
    clock = ManualClock()
    node, bus = _node((1.0, 1.0), clock, pose_deadline=0.2)
    tick = _tick_msg(0, [[0, 0, [3], []], [-1, 0, [8], []]])
    node.s.latest_tick = tick
    bus.deliver(_view(0, (0, 0), {(0, 0): ({3: (1.0, 1.0)}, {})}))  # a view without (-1, 0): garbled

    async def go():
        task = asyncio.create_task(node.tick(tick))
        await clock.advance(0.199)
        assert not task.done() and node.s.stats.pose_timeouts == 0  # still waiting, within the deadline
        await clock.advance(0.002)
        return await asyncio.wait_for(task, 5)

    assert asyncio.run(go())
    assert node.s.stats.pose_timeouts == 1 and node.s.stats.ticks == 1  # moved with what it had


def test_a_robot_missing_from_its_cell_after_being_counted_leaves():
    node, _ = _node()
    node.was_member = True
    tick = _tick_msg(4, [[0, 0, [1], []]])
    node.s.latest_tick = tick
    assert asyncio.run(node.tick(tick)) is False


# -- the realtime loop, on a clock the test moves -----------------------------------------
def _tick(t, cells, end=False, seq=1):
    return Sample(wire.tick_key(RUN), wire.encode("tick", seq=seq, time=0.0, t=t, end=end, cells=cells, respawns=[]))


def test_a_realtime_robot_controls_once_per_period_and_forgets_a_silent_neighbour():
    from agent.realtime import RealtimeLoop

    clock = ManualClock()
    session, bus = joined((1.0, 1.0), clock, clock="realtime", rate=10.0, expire=0.5, relay=True)
    loop = RealtimeLoop(session)
    cells = [[0, 0, [3, 7], []]]

    async def go():
        task = asyncio.create_task(loop.run())
        session.inbox.offer(_tick(0, cells))  # the world's first period: the run is on
        await clock.advance(0.0)
        t0 = clock.now()
        # robot 7's pose, relayed by the world with its sample time: heard now, then never again
        bus.deliver(_view(0, (0, 0), {(0, 0): ({3: (1.0, 1.0), 7: (2.0, 3.0)}, {})}, time=t0, times=[[t0, t0]]))
        await clock.advance(1.0)  # ten periods
        ticks_1s = session.stats.ticks
        sensed = session.stats.sensed_time.get("7")
        session.inbox.offer(_tick(1, cells, end=True))
        await clock.advance(0.1)
        return await asyncio.wait_for(task, 5), ticks_1s, sensed, t0

    reason, ticks_1s, sensed, t0 = asyncio.run(go())
    assert reason == "end"
    assert ticks_1s == 10  # one control per period, on absolute deadlines (no drift, no burst)
    # robot 7 was used while its pose was fresh, and forgotten once it was `expire` old
    assert sensed is not None and t0 < sensed <= t0 + 0.5 and 7 not in loop.nbrs and loop.expired >= 1
    assert session.stats.control_rate_hz is not None and session.stats.data_age_ms["p99"] <= 500
    poses = [wire.decode("pose", p) for k, p in bus.puts if wire.parse_key(RUN, k).kind == "pose"]
    assert len(poses) == session.stats.ticks and all(p["id"] == 3 for p in poses)
    assert [p["time"] for p in poses] == sorted(p["time"] for p in poses)  # stamped by the test's clock


def test_a_realtime_robot_the_world_no_longer_counts_leaves():
    from agent.realtime import RealtimeLoop

    clock = ManualClock()
    session, _ = joined((1.0, 1.0), clock, clock="realtime", rate=10.0, expire=0.5, relay=True)
    loop = RealtimeLoop(session)

    async def go():
        task = asyncio.create_task(loop.run())
        session.inbox.offer(_tick(0, [[0, 0, [3], []]]))
        await clock.advance(0.25)
        session.inbox.offer(_tick(1, [[0, 0, [5], []]], seq=2))  # we are gone from the world's count
        await clock.advance(0.0)
        return await asyncio.wait_for(task, 5)

    assert asyncio.run(go()) == "removed"


def test_a_compensating_realtime_robot_moves_its_neighbours_to_the_present():
    """Robot 7 is relayed twice, 0.1 s apart, moving 0.02 per 0.1 s; then it falls silent.
    A compensating robot uses its pose carried forward to each decision time; one that does
    not compensate uses the newest pose as sent."""
    from agent.realtime import RealtimeLoop

    def run(compensate):
        clock = ManualClock()
        cfg = CFG.replace(delay__compensate=compensate)
        session, bus = joined((1.0, 1.0), clock, cfg=cfg, clock="realtime", rate=10.0, expire=5.0, relay=True)
        loop = RealtimeLoop(session)
        seen = []
        decide = session.robot.decide
        session.robot.decide = lambda now, ids, nbr: (seen.append((now, ids, nbr.copy())), decide(now, ids, nbr))[1]
        cells = [[0, 0, [3, 7], []]]

        async def go():
            task = asyncio.create_task(loop.run())
            session.inbox.offer(_tick(0, cells))
            await clock.advance(0.0)
            t0 = clock.now()
            for k in range(2):
                bus.deliver(_view(k, (0, 0), {(0, 0): ({3: (1.0, 1.0), 7: (2.0 + 0.02 * k, 1.5)}, {})},
                                  seq=k + 1, time=t0 + 0.1 * k, times=[[t0, t0 + 0.1 * k]]))
                await clock.advance(0.1)
            n = len(seen)
            await clock.advance(0.5)
            session.inbox.offer(_tick(1, cells, end=True, seq=2))
            await clock.advance(0.1)
            await asyncio.wait_for(task, 5)
            return t0, n

        t0, n = asyncio.run(go())
        return [(now, nbr[0]) for now, ids, nbr in seen[n:] if ids == [7]], t0

    late, t0 = run(True)
    assert len(late) >= 4
    for now, p in late:  # now in steps (seconds x 10); the newest sample is at t0 + 0.1 s
        age = now - (t0 + 0.1) * 10
        assert age > 0 and np.allclose(p, [2.02 + 0.02 * age, 1.5], atol=1e-9)
    raw, _ = run(False)
    assert len(raw) >= 4 and all(np.array_equal(p, [2.02, 1.5]) for _, p in raw)


def test_realtime_obstacle_records_are_timed_on_the_world_s_period_grid_not_by_jittery_stamps():
    """The world starts period k at epoch + k / rate and stamps its views a few ms late, by a
    varying amount. The records' times must be regular (one step apart): the velocity the
    predictor fits must not carry the stamps' jitter."""
    from agent.realtime import RealtimeLoop

    clock = ManualClock()
    cfg = Config().replace(run__method="pred", obstacles__count=1)
    session, bus = joined((1.0, 1.0), clock, cfg=cfg, clock="realtime", rate=10.0, expire=5.0, relay=True)
    loop = RealtimeLoop(session)
    cells = [[0, 0, [3], []]]
    late = [0.03, 0.0, 0.02, 0.045]

    async def go():
        task = asyncio.create_task(loop.run())
        session.inbox.offer(_tick(0, cells))
        await clock.advance(0.0)
        t0 = clock.now()
        for k, lag in enumerate(late):
            bus.deliver(_view(k, (0, 0), {(0, 0): ({3: (1.0, 1.0)}, {0: (4.0 - 0.3 * k, 1.0)})},
                              seq=k + 1, time=t0 + 0.1 * k + lag))
            await clock.advance(0.1)
        session.inbox.offer(_tick(1, cells, end=True, seq=2))
        await clock.advance(0.1)
        await asyncio.wait_for(task, 5)
        return t0

    t0 = asyncio.run(go())
    times = session.robot.memory.time[0, : len(late)]  # newest first, in steps
    assert np.allclose(-np.diff(times), 1.0, atol=1e-9)  # one step apart, whatever the stamps
    assert abs(times[0] - (t0 + 0.3) * 10) < 1e-6  # on the grid of the least-late stamp (period 1)

"""A realtime robot gives up on its world only when the world is gone: its liveliness token
gone for `world_grace` *and* no new tick (nor view) for as long. A token that vanished while
the ticks still come (a lease that lapsed on a busy machine) costs no robot (agent/realtime.py)."""

import asyncio

import pytest

from agent.realtime import RealtimeLoop
from agent.session import AgentSession, WorldGone
from foresight import wire
from foresight.bus import Sample
from foresight.core.nodeopts import AgentOptions
from foresight.core.params import Config
from tests.fakes import FakeBus, ManualClock

RUN = "t1"
CFG = Config().replace(run__method="naive", obstacles__count=1)
GRACE = 1.0
CELLS = [[0, 0, [3], []]]


def _session(clock):
    bus = FakeBus()
    bus.answer(wire.join_key(RUN), wire.encode(
        "join_reply", seq=1, time=0.0, ok=True, error="", id=3, pos=[1.0, 1.0], t=0, m=1,
        cell_size=CFG.robot.sensing_range * (1 + 1e-6), config=CFG.to_dict(), pose_deadline=1.0, steps=100,
        clock="realtime", rate=10.0, expire=0.5, relay=True))
    session = AgentSession(AgentOptions(run=RUN, world_grace=GRACE), bus, clock)
    asyncio.run(session.join())
    return session


def _tick(t):
    return Sample(wire.tick_key(RUN), wire.encode("tick", seq=t + 1, time=0.0, t=t, end=False, cells=CELLS,
                                                  respawns=[]))


def test_a_realtime_robot_stays_while_the_ticks_come_and_leaves_once_they_stop_too():
    clock = ManualClock()
    session = _session(clock)
    loop = RealtimeLoop(session)
    seen: dict[str, float] = {}

    async def go():
        task = asyncio.create_task(loop.run())
        session.inbox.offer(_tick(0))
        await clock.advance(0.0)
        session.inbox.offer(Sample(wire.alive_key(RUN, "world", 0), b"", "delete"))  # its token lapses
        for t in range(1, 31):  # three seconds of ticks, three times the grace: the world is there
            session.inbox.offer(_tick(t))
            await clock.advance(0.1)
        seen["ticks_stopped"] = clock.now()
        assert not task.done()
        for _ in range(20):  # no tick any more: gone once the grace has passed since the last one
            await clock.advance(0.1)
            if task.done():
                break
        seen["gave_up"] = clock.now()
        return await asyncio.wait_for(task, 5)

    with pytest.raises(WorldGone):
        asyncio.run(go())
    assert GRACE < seen["gave_up"] - seen["ticks_stopped"] + 0.1 <= GRACE + 0.3

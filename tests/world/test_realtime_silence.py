"""The realtime world's silence rule on a clock the test moves: a robot is lost as `silent`
only after `silent_timeout` seconds of the world's own on-time periods; the seconds the
world itself was stalled (starved of CPU, blocked) are not its robots' silence
(world/realtime.py, docs/protocol.md section 12)."""

import asyncio

from foresight import wire
from foresight.bus import Sample
from foresight.core.nodeopts import WorldOptions
from foresight.core.params import Config
from tests.fakes import FakeBus, ManualClock
from world.realtime import RealtimeWorld
from world.session import WorldSession

RUN = "w1"
CFG = Config().replace(run__method="naive", run__robots=4, obstacles__count=2, run__steps=40)
STALL = 5.0  # s the world gets no CPU at all, from its period 16 on (0.1 s of it its own wait)
SILENT = 1.05  # s: between 10 and 11 periods at 10 Hz


def _pose(rid, pos, seq, time):
    cx, cy = wire.cell_of(pos, CFG.robot.sensing_range * (1 + 1e-6))
    return Sample(wire.pose_key(RUN, (cx, cy), rid),
                  wire.encode("pose", seq=seq, time=time, t=seq, id=rid, pos=[float(pos[0]), float(pos[1])], life=1))


def test_the_world_s_own_stall_is_no_robot_s_silence_and_a_truly_silent_robot_is_still_lost():
    """Robots 0 and 1 report every period; robot 2 never does (lost once SILENT has passed
    from the start); robot 3 stops after period 14, shortly before the world stalls for
    STALL s: its silence counts the periods around the stall, not the stall, so it is lost
    ten periods after the stall rather than at the first one; 0 and 1, whose poses of the
    stall never reached the world, are never lost (on the session's clock alone they would
    be, at the first period after the stall)."""
    clock = ManualClock()
    bus = FakeBus()
    session = WorldSession(WorldOptions(run=RUN, clock="realtime", rate=10.0, silent_timeout=SILENT), bus, CFG, clock)
    world = RealtimeWorld(session)
    sim = session.sim
    for _ in range(4):
        rid, _ = sim.join()
        session.dispatch(Sample(wire.alive_key(RUN, "robot", rid), b"", "put"))
    sim.start()

    async def go():
        task = asyncio.create_task(world.run())
        for k in range(40):
            if k == 16:  # the world's process is not run for STALL s (it waits in its pump);
                clock.t += STALL  # what the robots sent meanwhile was dropped on the way
            else:
                for rid in (0, 1, 3) if k < 15 else (0, 1):
                    session.inbox.push(_pose(rid, sim.pos[rid], k + 1, clock.now()), urgent=False)
            await clock.advance(0.1)
        return await asyncio.wait_for(task, 5)

    asyncio.run(go())
    lost = {e["robot"]: e for e in session.record.events if e["event"] == "lost"}
    assert set(lost) == {2, 3} and {e["reason"] for e in lost.values()} == {"silent"}
    starts = session.record.tick_starts
    # robot 2: heard of at the start only, lost at the first period more than SILENT later
    assert lost[2]["tick"] == 11 and SILENT < starts[11] - starts[0] <= SILENT + 0.1
    # robot 3: last heard at period 15 (its pose of period 14, drained at 15's deadline);
    # the stall between periods 16 and 17 counts one period, so SILENT passes at 26, not 17
    assert lost[3]["tick"] == 26
    over = STALL - 0.1  # what period 16 ran over its length
    assert abs(starts[17] - starts[16] - STALL) < 1e-6
    assert SILENT < starts[26] - starts[15] - over <= SILENT + 0.1
    extra = world.summary_extra()
    assert abs(extra["world_stalled_seconds"] - over) < 1e-3
    assert extra["world_lateness_ms"]["max"] >= 1e3 * over - 1  # period 17 started that late
    assert extra["world_lateness_ms"]["p50"] < 1.0 and extra["silent_timeout"] == SILENT
    assert extra["poses_taken_hz"]["min"] > 0  # robots 0 and 1, per second of the run
    assert set(sim.pos) == {0, 1}


def test_a_vanished_token_costs_a_robot_only_once_it_has_been_gone_alive_grace():
    """Robots 1 and 2's tokens vanish at period 5 (robot 1's lease lapsed, say; robot 2
    died); robot 1's is back at period 12, within alive_grace (1 s): not lost. Robot 2's
    never comes back: lost (`liveliness`) at the first period more than 1 s later."""
    clock = ManualClock()
    bus = FakeBus()
    session = WorldSession(WorldOptions(run=RUN, clock="realtime", rate=10.0, alive_grace=1.05), bus, CFG, clock)
    world = RealtimeWorld(session)
    sim = session.sim
    for _ in range(4):
        rid, _ = sim.join()
        session.dispatch(Sample(wire.alive_key(RUN, "robot", rid), b"", "put"))
    sim.start()

    async def go():
        task = asyncio.create_task(world.run())
        for k in range(40):
            for rid in (0, 1, 3):  # robot 1 talks all along (its token is what lapsed)
                session.inbox.push(_pose(rid, sim.pos[rid], k + 1, clock.now()), urgent=False)
            if k == 5:
                for rid in (1, 2):
                    session.inbox.push(Sample(wire.alive_key(RUN, "robot", rid), b"", "delete"))
            if k == 12:
                session.inbox.push(Sample(wire.alive_key(RUN, "robot", 1), b"", "put"))
                session.inbox.push(Sample(wire.alive_key(RUN, "robot", 0), b"", "put"))  # our link came back
            await clock.advance(0.1)
        return await asyncio.wait_for(task, 5)

    asyncio.run(go())
    lost = [(e["robot"], e["reason"], e["tick"]) for e in session.record.events if e["event"] == "lost"]
    assert lost == [(2, "liveliness", 16)]  # gone from period 5's time on; 1.1 s > 1.05 at period 16
    assert set(sim.pos) == {0, 1, 3} and not session.roster.token_gone
    extra = world.summary_extra()
    assert extra["tokens_returned"] == 1 and extra["tokens_again"] == 1  # robot 1's; robot 0's

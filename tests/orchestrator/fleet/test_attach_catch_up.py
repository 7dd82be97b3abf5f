"""attach's reading of the world's event log (docs/protocol.md section 15), against a world
log served in-process: paging to the end, the position kept in events.sqlite across a
restart, a position from another log, no answer, and a hostile answer."""

import asyncio

from foresight import wire
from foresight.bus import BusConfig, Sample
from foresight.core.nodeopts import AttachOptions
from orchestrator.fleet.attach import Attach
from orchestrator.fleet.events import EventStore
from orchestrator.fleet.monitor import RunMonitor

RUN = "cu"
KEY = wire.event_log_key(RUN)


def _collision(tick, robot):
    return ["collision", wire.encode("collision", seq=tick, time=1.0, tick=tick, robot=robot, obstacle=0,
                                     pos=[1.0, 2.0])]


class LogBus:
    """Answers gets on the event log as the world does (world/session.py), or not at all."""

    def __init__(self, log, answer=True, junk=None):
        self.log, self.answer, self.junk, self.asked = log, answer, junk, []

    async def get(self, selector, payload=None, timeout=5.0):
        assert selector == KEY
        q = wire.decode("event_query", payload)
        self.asked.append(q["since"])
        if not self.answer:
            return []
        out = [Sample(KEY, b) for b in self.junk or []]
        page = self.log[q["since"]:q["since"] + q["limit"]]
        return [*out, Sample(KEY, wire.encode("event_page", seq=1, time=1.0, since=q["since"], total=len(self.log),
                                              events=page))]


def _attach(tmp_path):
    a = Attach(BusConfig(mode="client", connect=("tcp/127.0.0.1:1",)), AttachOptions(run=RUN, out=tmp_path))
    a.store = EventStore(tmp_path / "e.sqlite")
    a.mon = RunMonitor(RUN, store=a.store)
    return a


def test_the_log_is_read_page_by_page_to_its_end_and_not_again(tmp_path):
    log = [_collision(t, t % 7) for t in range(600)]  # three pages of at most 256
    a = _attach(tmp_path)
    bus = LogBus(log)
    asyncio.run(a.mon.catch_up(bus))
    assert bus.asked == [0, 256, 512] and a.store.log_position() == 600 and len(a.store.events()) == 600
    a.store.close()
    # started again: from the stored position, with what was added meanwhile
    log += [_collision(600 + t, 1) for t in range(5)]
    again = _attach(tmp_path)
    bus = LogBus(log)
    asyncio.run(again.mon.catch_up(bus))
    assert bus.asked == [600] and again.store.log_position() == 605 and again.mon.restored == 600
    assert again.mon.from_log == 5 and len(again.store.events()) == 605
    again.store.close()


def test_no_answer_a_shorter_log_and_a_hostile_answer(tmp_path):
    a = _attach(tmp_path)
    a.store.set_log_position(50)
    asyncio.run(a.mon.catch_up(LogBus([], answer=False)))  # no world yet: nothing read, the position kept
    assert a.store.log_position() == 50
    log = [_collision(t, 0) for t in range(10)]
    bus = LogBus(log, junk=[b"\xc1", wire.encode("event_page", seq=1, time=1.0, since=3, total=9, events=[])])
    asyncio.run(a.mon.catch_up(bus))  # 10 < 50: another world's log, read from 0; the junk replies counted
    assert bus.asked == [50, 0] and a.store.log_position() == 10 and len(a.store.events()) == 10
    assert a.mon.malformed == 4  # two junk replies, each asked twice
    a.store.close()


def _lost(tick, robot):
    return ["lost", wire.encode("lost", seq=tick, time=1.0, tick=tick, robot=robot, reason="liveliness")]


def test_the_launcher_s_monitor_reads_the_same_log_keeping_its_position_in_memory():
    """launch has no events.sqlite: its monitor keeps the position itself, and tells
    on_event of every event it had not heard, once (a loss: a replacement, once)."""
    told = []
    mon = RunMonitor(RUN, on_event=lambda kind, rec: told.append((kind, rec["robot"])))
    mon.handle(Sample(wire.event_key(RUN, "lost"), _lost(5, 1)[1]))  # heard live before the blink
    log = [_collision(3, 0), _lost(5, 1), _lost(5, 2)]
    bus = LogBus(log)
    asyncio.run(mon.catch_up(bus))
    # robot 1 live, then what the log adds: each once
    assert told == [("lost", 1), ("collision", 0), ("lost", 2)] and mon.log_position == 3
    assert mon.from_log == 2 and mon.log_known == 1 and sorted(mon.lost) == [1, 2]
    log.append(_lost(9, 0))
    asyncio.run(mon.catch_up(bus))  # the token blinked again: from where it had got to
    assert bus.asked == [0, 3] and told[3:] == [("lost", 0)] and mon.log_position == 4

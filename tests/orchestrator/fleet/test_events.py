"""The durable event record: SQLite in WAL mode, keyed by each event's natural id."""

import os
import signal
import subprocess
import sys
import textwrap

from hypothesis import given, settings
from hypothesis import strategies as st

from foresight import wire
from foresight.bus import Sample
from orchestrator.fleet.events import EventStore
from orchestrator.fleet.monitor import RunMonitor

RUN = "ev"


def _collision(tick, robot, seq=1):
    return Sample(wire.event_key(RUN, "collision"),
                  wire.encode("collision", seq=seq, time=1.0, tick=tick, robot=robot, obstacle=0, pos=[1.0, 2.0]))


def _lost(tick, robot, seq=1):
    return Sample(wire.event_key(RUN, "lost"), wire.encode("lost", seq=seq, time=1.0, tick=tick, robot=robot,
                                                           reason="deadline"))


def test_an_event_is_stored_once_by_its_natural_id(tmp_path):
    with EventStore(tmp_path / "e.sqlite") as s:
        assert s.add("collision", {"tick": 5, "robot": 2, "obstacle": 0})
        assert not s.add("collision", {"tick": 5, "robot": 2, "obstacle": 1})  # the same hit, heard again
        assert s.add("collision", {"tick": 5, "robot": 3, "obstacle": 0})
        assert s.add("lost", {"tick": 9, "robot": 2, "reason": "x"})
        assert not s.add("lost", {"tick": 11, "robot": 2, "reason": "y"})  # lost once
        assert [(e["tick"], e["robot"]) for e in s.events("collision")] == [(5, 2), (5, 3)]
        assert len(s.events()) == 3


def test_rows_committed_before_a_sigkill_survive_it(tmp_path):
    db = tmp_path / "e.sqlite"
    code = textwrap.dedent(f"""
        import os, signal, sys
        from orchestrator.fleet.events import EventStore
        s = EventStore({str(db)!r})
        for t in range(200):
            s.add("collision", {{"tick": t, "robot": 1, "obstacle": 0}})
        print("stored", flush=True)
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.returncode == -signal.SIGKILL and p.stdout.strip() == "stored", p.stderr
    assert os.path.exists(db)
    with EventStore(db) as s:
        assert [e["tick"] for e in s.events()] == list(range(200))


def test_a_monitor_started_again_carries_on_the_same_record(tmp_path):
    db = tmp_path / "e.sqlite"
    with EventStore(db) as store:
        first = RunMonitor(RUN, store=store)
        for item in (_collision(3, 1), _collision(3, 1, seq=2), _collision(4, 2), _lost(6, 5)):
            first.handle(item)
        assert len(first.collisions) == 2 and first.duplicates == 1
    # killed and started again: what it hears again is not stored twice, what is new is added
    with EventStore(db) as store:
        again = RunMonitor(RUN, store=store)
        assert again.restored == 3 and len(again.collisions) == 2 and len(again.lost) == 1
        for item in (_collision(4, 2, seq=9), _lost(6, 5, seq=9), _collision(7, 0, seq=10)):
            again.handle(item)
        assert again.duplicates == 2
        assert [(e["tick"], e["robot"]) for e in store.events("collision")] == [(3, 1), (4, 2), (7, 0)]
        assert [(e["tick"], e["robot"]) for e in again.sorted_events("collision")] == [(3, 1), (4, 2), (7, 0)]


def test_malformed_events_are_counted_and_never_stored(tmp_path):
    with EventStore(tmp_path / "e.sqlite") as store:
        mon = RunMonitor(RUN, store=store)
        mon.handle(Sample(wire.event_key(RUN, "collision"), b"\xc1 junk"))
        mon.handle(Sample(f"swarm/{RUN}/event/nope", b""))
        assert mon.malformed == 2 and store.events() == []


def _page(since, total, entries):
    return wire.encode("event_page", seq=1, time=1.0, since=since, total=total, events=entries)


def _entry(sample):
    return [sample.key.rsplit("/", 1)[1], sample.payload]


def test_a_page_of_the_event_log_is_stored_once_with_what_was_heard_live(tmp_path):
    """The world's event log read after the live stream: what was heard is not stored
    again (nor counted as a live duplicate), what was missed is added."""
    with EventStore(tmp_path / "e.sqlite") as store:
        mon = RunMonitor(RUN, store=store)
        mon.handle(_collision(3, 1))  # heard live
        got = mon.log_page(_page(0, 3, [_entry(_collision(3, 1)), _entry(_collision(4, 2)), _entry(_lost(6, 5))]), 0)
        assert got == (3, 3)
        assert (mon.from_log, mon.log_known, mon.duplicates, mon.collision_messages) == (2, 1, 0, 1)
        assert sorted(store.ids()) == ["collision/3/1", "collision/4/2", "lost/5"]
        store.set_log_position(3)
        # heard live after reading it from the log: the two paths overlap (the subscription is
        # made before the log is read, and a reply may overtake a put), so the first live copy
        # is no repeat; a second one is
        mon.handle(_collision(4, 2))
        assert (mon.live_after_log, mon.duplicates) == (1, 0)
        mon.handle(_collision(4, 2))
        assert (mon.live_after_log, mon.duplicates) == (1, 1)
    with EventStore(tmp_path / "e.sqlite") as store:
        assert store.log_position() == 3 and len(store.events()) == 3


def test_hostile_pages_and_entries_are_counted_and_dropped(tmp_path):
    """A malformed page, a page from another position, and malformed entries inside a valid
    page (junk bytes, an entry of one kind holding another's payload, a valid payload whose
    fields are out of bounds) are counted; the valid entries of the page still count."""
    import msgpack

    out_of_bounds = msgpack.packb({"v": 2, "seq": 1, "time": 1.0, "tick": -1, "robot": 0, "reason": "x"})
    with EventStore(tmp_path / "e.sqlite") as store:
        mon = RunMonitor(RUN, store=store)
        for junk in (b"", b"\xc1", _page(0, 1, [])[:-1], _page(5, 9, [])):  # the last: asked from 0
            assert mon.log_page(junk, 0) is None
        assert mon.malformed == 4
        page = _page(0, 5, [["lost", b"\xc1junk"], ["collision", _lost(1, 1).payload], ["lost", out_of_bounds],
                            ["joined", b""], _entry(_collision(8, 3))])
        assert mon.log_page(page, 0) == (5, 5)
        assert mon.malformed == 8 and store.ids() == {"collision/8/3"} and mon.from_log == 1


_KIND = st.sampled_from(["collision", "lost", "joined"])
_ENTRY = st.one_of(st.tuples(_KIND, st.binary(max_size=40)).map(list),
                   st.tuples(_KIND, st.builds(lambda t, r: _collision(t, r).payload, st.integers(0, 9),
                                              st.integers(0, 9))).map(list))


@given(data=st.one_of(st.binary(max_size=200),
                      st.builds(lambda since, entries, extra: _page(since, since + len(entries) + extra, entries),
                                st.integers(0, 3), st.lists(_ENTRY, max_size=6), st.integers(0, 3))),
       since=st.integers(0, 3))
@settings(max_examples=300, deadline=None)
def test_any_page_is_read_or_counted_never_a_crash(data, since):
    mon = RunMonitor(RUN)
    got = mon.log_page(data, since)
    if got is None:  # the page itself is refused: counted once, nothing stored
        assert mon.malformed == 1 and not (mon.collisions or mon.lost or mon.joined)
    else:  # every entry either stored, known, or counted as malformed
        n = got[0] - since
        assert mon.from_log + mon.log_known + mon.malformed == n
        assert len(mon.collisions) + len(mon.lost) + len(mon.joined) == mon.from_log

"""The durable event record: SQLite in WAL mode, keyed by each event's natural id."""

import os
import signal
import subprocess
import sys
import textwrap

from core import wire
from core.bus import Sample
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

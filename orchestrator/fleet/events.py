"""A durable record of a run's events: SQLite in WAL mode, one row per event, keyed by the
event's natural id.

A collision is (tick, robot): a robot collides at most once a tick; a robot is lost once
and joins once (ids are never reused). `add` is an INSERT OR IGNORE on that key and every
row is committed as it comes, so an orchestrator killed with SIGKILL loses nothing it had
stored, and one started again on the same file (`foresight attach` again) carries on the
same record: what it hears twice is stored once.

It also keeps how far the world's event log has been read (`log_position`, docs/protocol.md
section 15), written after the events it covers: a store killed in between only reads some
of the log again, and stores none of it twice.
"""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path
from typing import Any

__all__ = ["EventStore", "natural_id"]

_SCHEMA = """
CREATE TABLE IF NOT EXISTS events (
    id TEXT PRIMARY KEY,          -- the natural id: collision/<tick>/<robot>, lost/<robot>, joined/<robot>
    kind TEXT NOT NULL,
    tick INTEGER NOT NULL,
    robot INTEGER NOT NULL,
    body TEXT NOT NULL            -- the event as JSON
);
CREATE TABLE IF NOT EXISTS progress (
    name TEXT PRIMARY KEY,        -- 'log_position': events of the world's log read and stored
    value INTEGER NOT NULL
);
"""


def natural_id(kind: str, rec: dict[str, Any]) -> str:
    """An event's key in the store: collision/<tick>/<robot>, lost/<robot> or joined/<robot>;
    ValueError for another kind."""
    if kind == "collision":
        return f"collision/{int(rec['tick'])}/{int(rec['robot'])}"
    if kind in ("lost", "joined"):
        return f"{kind}/{int(rec['robot'])}"
    raise ValueError(f"not an event kind with a natural id: {kind!r}")


class EventStore:
    """`with EventStore(path) as store:` add() events, read them back with events()."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # autocommit (isolation_level=None): every INSERT is its own committed transaction
        self._db = sqlite3.connect(self.path, isolation_level=None, check_same_thread=False)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=NORMAL")  # WAL + NORMAL: durable across a process kill
        self._db.executescript(_SCHEMA)

    def __enter__(self) -> EventStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the database (everything is committed already)."""
        self._db.close()

    def add(self, kind: str, rec: dict[str, Any]) -> bool:
        """Store one event; False if its natural id was already there."""
        cur = self._db.execute("INSERT OR IGNORE INTO events (id, kind, tick, robot, body) VALUES (?, ?, ?, ?, ?)",
                               (natural_id(kind, rec), kind, int(rec["tick"]), int(rec["robot"]),
                                json.dumps(rec, default=str)))
        return cur.rowcount == 1

    def events(self, kind: str | None = None) -> list[dict[str, Any]]:
        """Every stored event (of one kind), in (tick, robot) order."""
        q = "SELECT body FROM events" + (" WHERE kind = ?" if kind else "") + " ORDER BY tick, robot, kind"
        return [json.loads(b) for (b,) in self._db.execute(q, (kind,) if kind else ())]

    def log_position(self) -> int:
        """How many events of the world's event log are read and stored (0: none)."""
        row = self._db.execute("SELECT value FROM progress WHERE name = 'log_position'").fetchone()
        return int(row[0]) if row else 0

    def set_log_position(self, n: int) -> None:
        """Record that the first n events of the world's log are read and stored."""
        self._db.execute("INSERT INTO progress (name, value) VALUES ('log_position', ?) "
                         "ON CONFLICT (name) DO UPDATE SET value = excluded.value", (int(n),))

    def ids(self) -> set[str]:
        """The natural ids of every stored event."""
        return {i for (i,) in self._db.execute("SELECT id FROM events")}

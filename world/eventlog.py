"""The world's event log: every event it published, in order, as the exact payload it put
(position 0 is its first), served a page at a time to whoever missed some
(``swarm/<run>/events/log``, docs/protocol.md section 15). In memory only: the run's own
record of its events is events.jsonl (world/record.py)."""

from __future__ import annotations

from typing import Any

from foresight import wire

__all__ = ["EventLog"]


class EventLog:
    """Appended to by the session as it publishes events; read by `page`."""

    def __init__(self) -> None:
        self.entries: list[wire.LogEntry] = []

    def __len__(self) -> int:
        return len(self.entries)

    def append(self, kind: wire.EventKind, payload: bytes) -> None:
        """Log one published event: its kind and its payload as put."""
        self.entries.append(wire.LogEntry(kind, payload))

    def page(self, query: wire.EventQueryMsg) -> dict[str, Any]:
        """The `event_page` fields answering `query`: the entries since, since + 1, ... (at
        most its limit) and how many the log holds now."""
        since = query["since"]
        return {"since": since, "total": len(self.entries), "events": self.entries[since:since + query["limit"]]}

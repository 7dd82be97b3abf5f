"""A run directory: the one module that knows its file names, and reads and writes them.

`runs/<run-id>/` of a fleet run holds:

| file | written by | what |
|---|---|---|
| config.json | the launcher (or attach) | the resolved `Config.to_dict()` |
| provenance.json | the launcher (or attach) | code revision, versions, machine, command |
| options/<node>.json | the launcher | each node's options (foresight.core.nodeopts), handed over with --options-json |
| events.jsonl | the world (attach: its own record) | one JSON object a line, as things happen |
| trajectory.npz | the world | robots (T + 1, n, 2), obstacles (T + 1, m, 2), ... |
| world.json | the world | the world's own summary |
| agents/agent-<id>.json | each agent, on exit | its counters |
| logs/<name>.log | the launcher | every child's stdout and stderr |
| events.sqlite | attach | its durable record of the events, by natural id (orchestrator/fleet/events.py) |
| summary.json | the launcher (or attach), last | the run's summary, `status` "complete" or "failed" (with `reason`, `last_tick`); the launcher writes it first with status "running", so a launcher killed outright (SIGKILL) leaves "running": the run did not finish |

JSON files and trajectory.npz are written atomically (a temporary file beside them, then
a rename): a reader never sees half a file, even when the writer is killed. events.jsonl
is append-only, one line a record, flushed as it is written: a writer killed mid-line
leaves a torn last line, which `read_events` drops (every earlier line is whole).

Run ids come from `new_run_id` (the launcher's, and the CLI's when it needs one first).
"""

from __future__ import annotations

import json
import os
import secrets
import time
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np

from foresight.core.errors import ForesightError

__all__ = ["EventsFile", "RunDir", "RunDirError", "new_run_id"]


class RunDirError(ForesightError, ValueError):
    """A file of a run directory that cannot be read as what it should be."""


def new_run_id(method: str, robots: int) -> str:
    """A fresh run id: `<YYYYmmdd-HHMMSS>-<method>-n<robots>-<4 hex>`, e.g.
    20250101-120000-pred-n80-1a2b; it matches the wire's run id pattern (foresight.wire)."""
    return f"{time.strftime('%Y%m%d-%H%M%S')}-{method}-n{robots}-{secrets.token_hex(2)}"


def _replace_atomically(path: Path, write: Callable[[Path], object]) -> Path:
    """write(tmp) into a temporary file beside path, then rename it over path: a reader
    sees the old file or the new one, never a part. The temporary name is hidden (no glob
    of the directory's files matches it) and carries the pid (two writers never share one)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


class EventsFile:
    """events.jsonl open for writing: `write(record)` appends one JSON line and flushes it,
    so a reader (or a process killed next) has every record written so far; `with` it, or
    `close()` it."""

    def __init__(self, path: Path, append: bool = False) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._file: IO[str] | None = open(path, "a" if append else "w", encoding="utf-8")

    def write(self, record: dict[str, Any]) -> None:
        """Append one record as a line, flushed."""
        if self._file is None:
            raise ValueError(f"{self.path}: written after it was closed")
        self._file.write(json.dumps(record) + "\n")
        self._file.flush()

    def close(self) -> None:
        """Close the file (idempotent); a later write raises ValueError."""
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> EventsFile:
        return self

    def __exit__(self, typ: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None) -> None:
        self.close()


class RunDir:
    """The paths and the readers / writers of one run directory."""

    CONFIG, PROVENANCE, EVENTS = "config.json", "provenance.json", "events.jsonl"
    TRAJECTORY, WORLD, SUMMARY = "trajectory.npz", "world.json", "summary.json"
    EVENTS_DB = "events.sqlite"
    new_id = staticmethod(new_run_id)

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path).resolve()  # absolute: children may start elsewhere

    def __repr__(self) -> str:
        return f"RunDir({str(self.path)!r})"

    def __truediv__(self, name: str) -> Path:
        return self.path / name

    # -- paths -----------------------------------------------------------------------
    @property
    def agents(self) -> Path:
        """agents/: one counters file per robot."""
        return self.path / "agents"

    @property
    def logs(self) -> Path:
        """logs/: every child's stdout and stderr."""
        return self.path / "logs"

    @staticmethod
    def agent_name(rid: int) -> str:
        """agent-<id>.json: the file name of robot rid's counters."""
        return f"agent-{rid}.json"

    def agent_file(self, rid: int) -> Path:
        """agents/agent-<rid>.json."""
        return self.agents / self.agent_name(rid)

    def log_file(self, name: str) -> Path:
        """logs/<name>.log."""
        return self.logs / f"{name}.log"

    def options_file(self, name: str) -> Path:
        """options/<name>.json: node `name`'s options."""
        return self.path / "options" / f"{name}.json"

    # -- writers ---------------------------------------------------------------------
    def create(self, exist_ok: bool = False) -> RunDir:
        """Make the directory (and its parents); FileExistsError if it exists, unless exist_ok."""
        self.path.mkdir(parents=True, exist_ok=exist_ok)
        return self

    def write_json(self, name: str | Path, obj: Any, indent: int | None = 1) -> Path:
        """name (relative to the run directory, or absolute) as JSON, atomically."""
        text = json.dumps(obj, indent=indent, default=str)
        return _replace_atomically(self.path / name, lambda tmp: tmp.write_text(text))

    @staticmethod
    def write_agent(agents_dir: str | Path, rid: int, counters: dict[str, Any]) -> Path:
        """Robot rid's counters, agent-<id>.json in agents_dir (an agent is told that
        directory, --stats-dir, not the run's), as one line of JSON, atomically."""
        text = json.dumps(counters)
        return _replace_atomically(Path(agents_dir) / RunDir.agent_name(rid), lambda tmp: tmp.write_text(text))

    def write_trajectory(self, **arrays: np.ndarray) -> Path:
        """trajectory.npz (uncompressed, the arrays as given), atomically."""
        def write(tmp: Path) -> None:
            with open(tmp, "wb") as f:  # a file, not a name: np.savez would add ".npz" to the name
                np.savez(f, **arrays)  # type: ignore[arg-type]  # numpy's stub types **kwds as allow_pickle

        return _replace_atomically(self.path / self.TRAJECTORY, write)

    def open_events(self, append: bool = False) -> EventsFile:
        """events.jsonl for writing: new (the world), or appended to (attach started again)."""
        return EventsFile(self.path / self.EVENTS, append=append)

    def open_log(self, name: str) -> IO[bytes]:
        """logs/<name>.log, new, for a child's stdout and stderr (the caller closes it)."""
        path = self.log_file(name)
        path.parent.mkdir(parents=True, exist_ok=True)
        return open(path, "wb")

    # -- readers ---------------------------------------------------------------------
    def read_json(self, name: str | Path) -> Any:
        """The JSON file `name` (relative, or absolute); RunDirError if it is not JSON."""
        path = self.path / name
        try:
            return json.loads(path.read_text())
        except ValueError as e:
            raise RunDirError(f"{path}: not JSON ({e})") from None

    def read_summary(self) -> dict[str, Any]:
        """summary.json."""
        return dict(self.read_json(self.SUMMARY))

    def read_world(self) -> dict[str, Any]:
        """world.json: the world's own summary."""
        return dict(self.read_json(self.WORLD))

    def read_events(self) -> list[dict[str, Any]]:
        """Every record of events.jsonl, in order. A torn last line (its writer killed, or
        still writing it) is left out; a bad line before it is an error naming the line."""
        path = self.path / self.EVENTS
        lines = path.read_text().split("\n")
        last = lines.pop()  # after the last newline: "" when the file ends whole
        out = []
        for k, line in enumerate(lines, 1):
            if line.strip():
                try:
                    out.append(json.loads(line))
                except ValueError as e:
                    raise RunDirError(f"{path}, line {k}: not JSON ({e})") from None
        if last.strip():
            try:
                out.append(json.loads(last))  # whole, its newline not yet written
            except ValueError:
                pass  # torn
        return out

    def read_agents(self) -> list[dict[str, Any]]:
        """Every agents/agent-*.json, in file-name order."""
        return [json.loads(p.read_text()) for p in sorted(self.agents.glob("agent-*.json"))]

    def read_trajectory(self) -> dict[str, np.ndarray]:
        """trajectory.npz as name -> array, loaded into memory."""
        with np.load(self.path / self.TRAJECTORY) as z:
            return {k: z[k] for k in z.files}

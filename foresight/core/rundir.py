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
| summary.json | the launcher (or attach), last | the run's summary, `status` "complete" or "failed" (with `reason`, `last_tick`); the launcher writes it first with status "running", so a launcher killed outright (SIGKILL) leaves "running": the run did not finish |

JSON files are written atomically (a temporary file, then a rename): a reader never sees
half a file, even when the writer is killed.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["RunDir"]


class RunDir:
    """The paths and the readers / writers of one run directory."""

    CONFIG, PROVENANCE, EVENTS = "config.json", "provenance.json", "events.jsonl"
    TRAJECTORY, WORLD, SUMMARY = "trajectory.npz", "world.json", "summary.json"

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path).resolve()  # absolute: children may start elsewhere

    def __repr__(self) -> str:
        return f"RunDir({str(self.path)!r})"

    def __truediv__(self, name: str) -> Path:
        return self.path / name

    # -- paths -----------------------------------------------------------------------
    @property
    def agents(self) -> Path:
        return self.path / "agents"

    @property
    def logs(self) -> Path:
        return self.path / "logs"

    def agent_file(self, rid: int) -> Path:
        return self.agents / f"agent-{rid}.json"

    def log_file(self, name: str) -> Path:
        return self.logs / f"{name}.log"

    def options_file(self, name: str) -> Path:
        return self.path / "options" / f"{name}.json"

    # -- writers ---------------------------------------------------------------------
    def create(self, exist_ok: bool = False) -> RunDir:
        self.path.mkdir(parents=True, exist_ok=exist_ok)
        return self

    def write_json(self, name: str | Path, obj: Any) -> Path:
        path = self.path / name
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(obj, indent=1, default=str))
        os.replace(tmp, path)
        return path

    def write_trajectory(self, **arrays: np.ndarray) -> Path:
        tmp = self.path / (self.TRAJECTORY + ".tmp.npz")
        np.savez(tmp, **arrays)  # type: ignore[arg-type]  # numpy's stub types **kwds as allow_pickle
        os.replace(tmp, self.path / self.TRAJECTORY)
        return self.path / self.TRAJECTORY

    # -- readers ---------------------------------------------------------------------
    def read_json(self, name: str | Path) -> Any:
        return json.loads((self.path / name).read_text())

    def read_events(self) -> list[dict[str, Any]]:
        text = (self.path / self.EVENTS).read_text()
        return [json.loads(line) for line in text.splitlines() if line.strip()]

    def read_agents(self) -> list[dict[str, Any]]:
        return [json.loads(p.read_text()) for p in sorted(self.agents.glob("agent-*.json"))]

    def read_trajectory(self) -> dict[str, np.ndarray]:
        with np.load(self.path / self.TRAJECTORY) as z:
            return {k: z[k] for k in z.files}

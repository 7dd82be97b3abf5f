"""The live view of a running lockstep fleet: what the world publishes, as `StepState`s.

The launcher's monitor (orchestrator/fleet/launch.py) owns a `FleetView` when it runs with
`--live`. Per tick t the world puts one `cell` message per occupied cell — the robots and
the obstacles in it, cells holding only obstacles included — and then the `tick` t that
lists those cells and the robots respawned at t; a collision judged at the end of t - 1
is an `event/collision` for tick t, sent before the cells of t (docs/protocol.md,
section 7). So the cells carry every position and nothing has to be recomputed from the
seed.

- Cell states go into a Zenoh ring channel (`Bus.ring`): no Python runs on Zenoh's
  receive thread for them and a full ring drops its oldest samples, so the view can never
  hold up the router, hence the world. The monitor hands over ticks and collision events
  from its inbox; the ring is drained on the loop, when a tick arrives and when the
  monitor is idle.
- Tick t is assembled once every cell it lists has arrived, or when tick t + 1 (or the end)
  comes: then with what is there (`incomplete`). Robots that are not in any arrived cell
  (lost, not joined yet, or in a cell state that did not come) are NaN: not drawn, they
  sense nothing. An obstacle whose cell did not come is drawn where it was last seen but
  sensed by nobody at t.
- Every assembled tick updates the robots' obstacle records (`PredictionTracker`, the
  agents' memory semantics, shared with the replay of a run directory), so the traces
  stay right when frames are dropped.
- A frame (predictions, V, the observer's call) is made only when the monitor has nothing
  else queued (`flush`): a frame that a newer tick replaces first is dropped and counted,
  unless it carries collisions or respawns (those are always shown). Nothing queues
  without bound, and the fleet's clock rules.
- A message that does not validate is counted (`malformed`) and dropped; a cell state for a
  tick already assembled is `stale`, a second one for the same (tick, cell) a `duplicate`.

The realtime clock is not supported: its robots publish their own poses and time their
obstacle records by their own irregular sample times, which an observer cannot
reproduce; the launcher refuses `--live` with `--mode realtime`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from foresight import wire
from foresight.core.geometry import make_arena
from foresight.core.metrics import potential_terms
from foresight.core.params import Config
from foresight.core.scene import StepState

from .replay import PredictionTracker

if TYPE_CHECKING:  # the view itself never opens a session (no zenoh imported for it)
    from foresight.bus import BusLike, RingLike, Sample

__all__ = ["FleetView"]

Cell = tuple[int, int]
# The cell ring holds about RING_TICKS ticks of cell states: the slack the view has when the
# launcher falls behind for a moment; cell states are kept for as many ticks ahead.
RING_TICKS = AHEAD = 64
EXTRA_IDS = 4096  # robot ids up to robots + this (replacements get n, n + 1, ...); beyond: malformed


@dataclass
class _Tick:
    t: int
    cells: set[Cell]  # the occupied cells the tick lists
    respawned: list[int]


@dataclass
class _Frame:
    step: int
    robots: np.ndarray  # (n, 2), NaN: not known
    obstacles: np.ndarray  # (m, 2)
    complete: bool
    collisions: list[tuple[int, int, int]] = field(default_factory=list)
    respawned: list[tuple[int, int]] = field(default_factory=list)


class FleetView:
    """Cell states, ticks and collisions of run `run` in; StepStates to `observer` out.

    observer(step, state) is called from `flush` / `finish` only, steps ascending.
    """

    def __init__(self, cfg: Config, observer: Callable[[int, StepState], Any], run: str) -> None:
        self.cfg, self.observer, self.run = cfg, observer, run
        self.m = cfg.obstacles.count
        self.max_id = cfg.run.robots + EXTRA_IDS - 1
        self.tracker = PredictionTracker(cfg, cfg.run.robots) if cfg.run.method == "pred" else None
        self._arena = make_arena(cfg.arena)
        self._keys = wire.KeyCache(run)
        self._ring: RingLike | None = None
        # tick -> cell -> (robot ids, xy, obstacle ids, xy)
        self._cells: dict[int, dict[Cell, tuple[list[int], list[float], list[int], list[float]]]] = {}
        self._hits: dict[int, list[tuple[int, int, int]]] = {}
        self._open: _Tick | None = None
        self._done: int | None = None  # the last tick assembled
        self._first: int | None = None  # the first tick seen
        self._last_tick: int | None = None  # the last tick seen
        self._width = cfg.run.robots
        self._seen_obstacles = np.full((self.m, 2), np.nan)
        self._pending: _Frame | None = None
        self.frames = 0  # handed to the observer
        self.dropped = 0  # assembled, replaced by a newer tick before it could be shown
        self.missed = 0  # ticks whose tick message never came (after the first one seen)
        self.incomplete = 0  # assembled without all their cell states
        self.malformed = 0
        self.stale = 0
        self.duplicate = 0
        self._warm_up()

    def _warm_up(self) -> None:
        """Load the numba kernels of the predictor and of V now, before the fleet starts:
        the first call costs about half a second, which the running fleet would not wait for."""
        if self.tracker is not None:
            probe = PredictionTracker(self.cfg, 1)
            probe.update(0, np.zeros((1, 1, 2)), np.zeros((1, self.m, 2)))
            probe.predictions()
        potential_terms(np.zeros((1, 1, 2)), np.zeros((1, self.m, 2)), self._arena, self.cfg.potential,
                        self.cfg.robot.sensing_range)

    def attach(self, bus: BusLike) -> None:
        """Subscribe to every cell state of the run, into a ring (see the module doc)."""
        capacity = RING_TICKS * (self.cfg.run.robots + self.m + 8)
        self._ring = bus.ring(wire.cell_all(self.run), capacity)

    # -- input ---------------------------------------------------------------------------
    def take_cells(self, samples: Iterable[Sample]) -> None:
        """Cell-state samples (key, payload), in arrival order."""
        for s in samples:
            try:
                key = self._keys.parse(s.key)
                if key.kind != "cell":
                    raise wire.WireError(f"not a cell key: {s.key!r}")
                msg = wire.decode("cell", s.payload)
                if (msg["cx"], msg["cy"]) != key.args:
                    raise wire.WireError("cell: the payload's cell is not its key's")
                rob, obs = msg["robots"], msg["obstacles"]
                if (rob and rob[-1] > self.max_id) or (obs and obs[-1] >= self.m):
                    raise wire.WireError("cell: robot or obstacle id out of range")
            except wire.WireError:
                self.malformed += 1
                continue
            t = msg["t"]
            if (self._done is not None and (t <= self._done or t > self._done + AHEAD)) or (
                    self._open is not None and t < self._open.t):
                self.stale += 1
                continue
            cells = self._cells.setdefault(t, {})
            if key.args in cells:
                self.duplicate += 1
                continue
            cells[key.args] = (rob, msg["robot_xy"], obs, msg["obstacle_xy"])
            while len(self._cells) > AHEAD:  # before any tick was seen: keep the newest
                self.stale += len(self._cells.pop(min(self._cells)))

    def on_collision(self, msg: dict[str, Any]) -> None:
        """A decoded `collision` event (tick = the step the hit is shown at)."""
        if msg["obstacle"] >= self.m or msg["robot"] > self.max_id:
            self.malformed += 1
        elif self._done is not None and msg["tick"] <= self._done:
            self.stale += 1
        else:
            self._hits.setdefault(msg["tick"], []).append((0, msg["robot"], msg["obstacle"]))

    def on_tick(self, msg: wire.TickMsg) -> None:
        """A decoded `tick`: assemble what is due."""
        self._drain()
        t = msg["t"]
        if msg["end"]:
            self._close_open()
            return
        if self._last_tick is not None and t <= self._last_tick:
            self.stale += 1
            return
        self._close_open()
        if self._last_tick is not None:
            self.missed += t - self._last_tick - 1
        self._first = t if self._first is None else self._first
        self._last_tick = t
        respawned = [r.id for r in msg["respawns"]]
        if any(r > self.max_id for r in respawned):
            self.malformed += 1
            return
        self._open = _Tick(t, {(c.cx, c.cy) for c in msg["cells"]}, respawned)
        self._assemble_if_complete()

    # -- output --------------------------------------------------------------------------
    def flush(self) -> None:
        """Show the newest assembled tick (the monitor calls this when it is idle)."""
        self._drain()
        self._assemble_if_complete()
        if self._pending is not None:
            frame, self._pending = self._pending, None
            self._show(frame)

    def finish(self) -> None:
        """The run is over: assemble what is left and show it."""
        self._drain()
        self._close_open()
        self.flush()

    def report(self) -> dict[str, Any]:
        """The live view's counters for the summary: frames shown and dropped, ticks missed or
        incomplete, malformed, stale and duplicate samples, the first and last tick."""
        return {"frames": self.frames, "dropped": self.dropped, "missed": self.missed,
                "incomplete": self.incomplete, "malformed": self.malformed, "stale": self.stale,
                "duplicate": self.duplicate, "first_tick": self._first, "last_tick": self._done}

    # -- assembly ------------------------------------------------------------------------
    def _drain(self) -> None:
        if self._ring is not None:
            self.take_cells(self._ring.drain())

    def _assemble_if_complete(self) -> None:
        tk = self._open
        if tk is not None and tk.cells <= self._cells.get(tk.t, {}).keys():
            self._open = None
            self._assemble(tk)

    def _close_open(self) -> None:
        if self._open is not None:
            tk, self._open = self._open, None
            self._assemble(tk)

    def _assemble(self, tk: _Tick) -> None:
        t = tk.t
        cells = self._cells.pop(t, {})
        for old in [k for k in self._cells if k < t]:
            self.stale += len(self._cells.pop(old))
        complete = tk.cells <= cells.keys()
        self.incomplete += not complete
        top = max((r[-1] for r, _, _, _ in cells.values() if r), default=-1)
        top = max([top, *tk.respawned])
        self._width = max(self._width, top + 1)
        robots = np.full((self._width, 2), np.nan)
        obstacles = np.full((self.m, 2), np.nan)
        for rob, rxy, obs, oxy in cells.values():
            if rob:
                robots[rob] = np.reshape(rxy, (-1, 2))
            if obs:
                obstacles[obs] = np.reshape(oxy, (-1, 2))
        if self._pending is not None:  # replaced before it was shown
            if self._pending.collisions or self._pending.respawned:
                self._show(self._pending)  # events are never dropped
            else:
                self.dropped += 1
            self._pending = None
        if self.tracker is not None:  # every tick, shown or not: the records need each one
            self.tracker.grow(self._width)
            self.tracker.reset(tk.respawned)
            self.tracker.update(t, robots[None], obstacles[None])
        self._seen_obstacles = np.where(np.isnan(obstacles), self._seen_obstacles, obstacles)
        self._pending = _Frame(t, robots, self._seen_obstacles.copy(), complete,
                               self._hits.pop(t, []), [(0, r) for r in tk.respawned])
        for old in [k for k in self._hits if k < t]:
            self.stale += len(self._hits.pop(old))
        self._done = t

    def _show(self, frame: _Frame) -> None:
        preds = None
        if self.tracker is not None:
            assert self.tracker.now == frame.step  # a frame is shown before the next tick's update
            preds = self.tracker.predictions()
        v = None
        present = frame.robots[np.isfinite(frame.robots).all(axis=-1)]
        # V as the world samples it (all robots it counts, in id order), when every cell came
        if frame.complete and frame.step % self.cfg.run.metric_every == 0 and len(present):
            v = potential_terms(present[None], frame.obstacles[None], self._arena, self.cfg.potential,
                                self.cfg.robot.sensing_range)["V"]
        state = StepState.build(frame.step, np.array([0]), frame.robots[None], frame.obstacles[None],
                                frame.collisions, v, preds, frame.respawned)
        self.observer(frame.step, state)
        self.frames += 1

"""One robot's decision, pure: what it sensed at tick t -> where it goes next.

No I/O, no clock, no network: the loops (agent/lockstep.py, agent/realtime.py) feed it
what arrived on the wire.
It calls the controller exactly like orchestrator/sim/batch.py does for one row of the batch:
the same Perception layout, `velocity` + `displacement` unchanged, then `project_inside`.
For bit-level agreement with the batch simulator the summation order must match, so
neighbours are sorted by robot id and obstacles sit at their obstacle-id index (the batch
sums robots and obstacles in index order and skips masked entries).

naive and pred decide through compiled calls for one robot (foresight.core.onestep: the
same arithmetic in the same order, a few calls instead of some fifty numpy calls on tiny
arrays); `compiled=False` keeps the generic path, which voro and safe always take.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from foresight.core.control import displacement, velocity
from foresight.core.geometry import make_arena
from foresight.core.memory import ObstacleMemory, newest_records
from foresight.core.onestep import COMPILED_METHODS, gather_one, law_args, move_one, select_one, update_memory
from foresight.core.params import BATCH_ONLY_METHODS, Config, ConfigError
from foresight.core.perception import Perception

__all__ = ["Robot", "warm_up"]


class Robot:
    """State of one robot: id, position (2,) in arena units, its own obstacle records."""

    def __init__(self, rid: int, pos, cfg: Config, m: int, compiled: bool = True) -> None:
        self.id = int(rid)
        self.cfg = cfg
        self.method = cfg.run.method
        self.m = int(m)
        self.arena = make_arena(cfg.arena)
        self.pos = np.array(pos, dtype=float).reshape(2)
        self.sensing2 = cfg.robot.sensing_range**2
        if self.method in BATCH_ONLY_METHODS or cfg.delay.steps:
            raise ConfigError(f"run.method {self.method!r} / delay.steps {cfg.delay.steps}: batch simulator only")
        with_memory = self.method in ("pred", "safe")
        self.memory = ObstacleMemory.empty((), self.m, cfg.prediction) if with_memory else None
        self.lives = 1
        self.last_pos = self.pos  # position at the last decided tick (before its move)
        self.last_sensed: list[int] = []  # ids of the robots within range at that tick
        # realtime: the last obstacle sample (`observe`): which ones are in range, where, when
        self.seen = np.zeros(self.m, dtype=bool)
        self.seen_pos = np.zeros((self.m, 2))
        self.seen_t: float | None = None
        self.compiled = compiled and self.method in COMPILED_METHODS
        if self.compiled:
            self._law = law_args(cfg)
            b = min(3, self.memory.capacity) if self.memory is not None and (
                cfg.prediction.record_spacing == 1 or self.memory.capacity <= 3) else 3
            self._rec = (np.zeros((self.m, b, 2)), np.zeros((self.m, b)), np.zeros(self.m, dtype=np.int64))
            self._max_age = float(cfg.prediction.record_max_age * cfg.prediction.record_spacing)

    def respawn(self, pos) -> None:
        """A new life at `pos`: the records of the old one are forgotten."""
        self.pos = np.array(pos, dtype=float).reshape(2)
        self.seen = np.zeros(self.m, dtype=bool)
        if self.memory is not None:
            self.memory.reset(np.ones((), dtype=bool))
        self.lives += 1

    def place(self, pos) -> None:
        """The world says where we are (our last move was not accepted); records are kept."""
        self.pos = np.array(pos, dtype=float).reshape(2)

    def perceive(self, t: int, robots: Mapping[int, np.ndarray],
                 obstacles: Mapping[int, np.ndarray]) -> Perception:
        """Perception at tick t from the poses/obstacle states received for t.

        robots: id -> (2,) positions of other robots (any superset of those in range; self
        is ignored). obstacles: obstacle id (0..m-1) -> (2,) positions at t. The exact range
        test is applied here, as in the batch simulator (<= sensing range).
        """
        ids = sorted(k for k in robots if k != self.id)
        nbr = np.array([robots[k] for k in ids], dtype=float).reshape(len(ids), 2)
        return self._perceive(t, ids, nbr, *self.obstacle_arrays(obstacles))

    def obstacle_arrays(self, obstacles: Mapping[int, Sequence[float] | np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """id -> (2,) position into (m, 2) positions at their id index and (m,) present;
        ids outside 0..m-1 are ignored."""
        obs = np.zeros((self.m, 2))
        present = np.zeros(self.m, dtype=bool)
        for j, p in obstacles.items():
            if 0 <= j < self.m:
                obs[j] = p
                present[j] = True
        return obs, present

    def perceive_flat(self, t: int, ids: Sequence[int], xy: Sequence[float], obs_ids: Sequence[int],
                      obs_xy: Sequence[float]) -> Perception:
        """The same from flat lists, as the world's cell states carry them: robot ids (any
        order, unique) with positions [x0, y0, x1, y1, ...], and obstacles alike (self and
        obstacle ids outside 0..m-1 are ignored). Only the robots within range go into the
        perception (a view holds about three times as many): every law skips the others, so
        the numbers are those of the whole list with its mask."""
        pos = np.array(xy, dtype=float).reshape(len(ids), 2)
        dx, dy = self.pos[0] - pos[:, 0], self.pos[1] - pos[:, 1]  # _perceive's test, the same bits
        order = sorted((i, k) for k in np.flatnonzero(dx * dx + dy * dy <= self.sensing2).tolist()
                       if (i := ids[k]) != self.id)
        nbr = pos[[k for _, k in order]].reshape(len(order), 2)
        return self._perceive(t, [i for i, _ in order], nbr, *self._flat_obstacles(obs_ids, obs_xy))

    def _flat_obstacles(self, obs_ids: Sequence[int], obs_xy: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """Flat obstacle lists into (m, 2) positions at their id index and (m,) present;
        ids outside 0..m-1 are ignored."""
        obs = np.zeros((self.m, 2))
        present = np.zeros(self.m, dtype=bool)
        for k, j in enumerate(obs_ids):
            if 0 <= j < self.m:
                obs[j] = obs_xy[2 * k:2 * k + 2]
                present[j] = True
        return obs, present

    def _in_range(self, obs: np.ndarray, present: np.ndarray) -> np.ndarray:
        """Which of the present obstacles obs (m, 2) are within sensing range (<=), the
        squared distance written as dx*dx + dy*dy, exactly as the batch's sense kernel."""
        dx, dy = self.pos[0] - obs[:, 0], self.pos[1] - obs[:, 1]
        return present & (dx * dx + dy * dy <= self.sensing2)

    def _perceive(self, t: int, ids: list[int], nbr: np.ndarray, obs: np.ndarray,
                  present: np.ndarray) -> Perception:
        """nbr (K, 2) other robots sorted by id; obs (m, 2) at their id index, present (m,)."""
        # squared distance written as dx*dx + dy*dy, exactly as the batch's sense kernel
        dx, dy = self.pos[0] - nbr[:, 0], self.pos[1] - nbr[:, 1]
        nbr_mask = dx * dx + dy * dy <= self.sensing2
        self.last_sensed = [i for i, ok in zip(ids, nbr_mask.tolist(), strict=True) if ok]
        sensed = self._in_range(obs, present)
        now = float(t)
        if self.memory is not None:
            self._update(sensed, obs, now)
        opos, otime, ocount = self._records(now, obs, now, sensed)
        return Perception(self.pos, np.asarray(now), nbr, nbr_mask, opos, otime, ocount)

    # -- the realtime clock: sensing and deciding happen at different, irregular times ----
    def observe(self, t: float, obs: np.ndarray, present: np.ndarray) -> None:
        """Obstacle states (m, 2) sampled at time t (steps; `present`: which ones came):
        record those within range (a new sample, not a re-read of an old one)."""
        self.seen = self._in_range(obs, present)
        self.seen_pos = obs
        self.seen_t = float(t)
        if self.memory is not None:
            self._update(self.seen, obs, float(t))

    def _update(self, sensed: np.ndarray, obs: np.ndarray, now: float) -> None:
        mem = self.memory
        assert mem is not None
        if self.compiled:
            update_memory(mem.pos, mem.time, mem.count, sensed, np.ascontiguousarray(obs, dtype=float), now,
                          self._max_age)
        else:
            mem.update(sensed, obs, now, self.cfg.prediction)

    def decide(self, now: float, ids: list[int], nbr: np.ndarray) -> np.ndarray:
        """Move at time `now` (steps) from the last `observe` and the neighbours' latest
        poses nbr (K, 2), sorted by id (already moved to the present by the loop when
        compensating). Returns (and adopts) the new position. Only those within range go
        into the perception (the laws skip the others: the same numbers)."""
        dx, dy = self.pos[0] - nbr[:, 0], self.pos[1] - nbr[:, 1]
        keep = np.flatnonzero(dx * dx + dy * dy <= self.sensing2)
        self.last_sensed = [ids[k] for k in keep.tolist()]
        nbr = nbr[keep].reshape(len(keep), 2)
        nbr_mask = np.ones(len(keep), dtype=bool)
        seen_t = now if self.seen_t is None else self.seen_t
        # compensate (foresight.core.latency): the traces at the present; without, the newest obstacle
        # sample is taken for the present, as the batch does with delay.compensate = false
        at = float(now) if self.cfg.delay.compensate else seen_t
        if self.compiled:
            return self._move_compiled(nbr, at, self.seen_pos, seen_t, self.seen)
        opos, otime, ocount = self._records(at, self.seen_pos, seen_t, self.seen)
        return self._move(Perception(self.pos, np.asarray(at), nbr, nbr_mask, opos, otime, ocount))

    def _move_compiled(self, nbr: np.ndarray, at: float, obs: np.ndarray, obs_t: float,
                       sensed: np.ndarray) -> np.ndarray:
        """`_move(Perception(...))` through foresight.core.onestep: nbr (K, 2) within range,
        sorted by id; the records as `_records` gives them; the same bits."""
        if self.memory is not None:
            mem = self.memory
            opos, otime, ocount = self._rec
            select_one(mem.pos, mem.time, mem.count, sensed, self.cfg.prediction.record_spacing, opos, otime, ocount)
        else:
            opos, otime, ocount = newest_records(np.ascontiguousarray(obs, dtype=float), obs_t, sensed)
            opos = np.ascontiguousarray(opos)
        x, y, near = move_one(float(self.pos[0]), float(self.pos[1]), np.ascontiguousarray(nbr, dtype=float), opos,
                              otime, ocount, float(at), *self._law)
        self.last_pos = self.pos
        new = np.array([x, y])
        self.pos = self.arena.project_inside(new) if near else new
        return self.pos

    def _records(self, at: float, obs: np.ndarray, obs_t: float, sensed: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The obstacle records the controller gets at time `at`: the memory's, or without
        one the newest sample only (obs (m, 2) taken at obs_t, `sensed` of them)."""
        if self.memory is not None:
            return self.memory.records(at, self.cfg.prediction, sensed)
        return newest_records(obs, obs_t, sensed)

    def _move(self, perc: Perception) -> np.ndarray:
        v = velocity(perc, self.cfg, self.method)
        self.last_pos = self.pos
        self.pos = self.arena.project_inside(self.pos + displacement(v, self.cfg, self.method))
        return self.pos

    def step(self, t: int, robots: Mapping[int, np.ndarray],
             obstacles: Mapping[int, np.ndarray]) -> np.ndarray:
        """Decide and move: returns (and adopts) the position for tick t + 1."""
        return self._move(self.perceive(t, robots, obstacles))

    def step_flat(self, t: int, ids: Sequence[int], xy: Sequence[float], obs_ids: Sequence[int],
                  obs_xy: Sequence[float]) -> np.ndarray:
        """`step` from flat lists (see `perceive_flat`)."""
        if not self.compiled:
            return self._move(self.perceive_flat(t, ids, xy, obs_ids, obs_xy))
        nids, nbr = gather_one(float(self.pos[0]), float(self.pos[1]), self.id, np.array(ids, dtype=np.int64),
                               np.array(xy, dtype=float), self.sensing2)
        self.last_sensed = nids.tolist()
        obs, present = self._flat_obstacles(obs_ids, obs_xy)
        sensed = self._in_range(obs, present)
        now = float(t)
        if self.memory is not None:
            self._update(sensed, obs, now)
        return self._move_compiled(nbr, now, obs, now, sensed)


def warm_up(cfg: Config) -> None:
    """Call the method's compiled kernels once so tick 0 does not pay for loading them."""
    r = Robot(0, [0.5, 0.25], cfg, 1)
    for t in range(3):
        r.perceive(t, {1: np.array([1.5, 0.5])}, {0: np.array([2.0 - 0.3 * t, 1.0])})
    r.step(3, {1: np.array([1.5, 0.5])}, {0: np.array([1.1, 1.0])})
    r.step_flat(4, [1, 0], [1.5, 0.5, 0.0, 0.0], [0], [1.0, 1.0])  # the compiled path (naive, pred)
    r.observe(5.0, np.array([[0.9, 1.0]]), np.array([True]))
    r.decide(5.5, [1], np.array([[1.5, 0.5]]))

"""The world's lockstep state machine, pure: obstacles, robots' positions, the collision
judge, respawns and joins. No I/O, no clock: world/lockstep.py and world/realtime.py
drive it from the wire.

It reproduces orchestrator/sim/batch.py's `simulate` for run 0 of a base seed: the same three
random streams (re-derived here, the world never imports the orchestrator), the obstacles
stepped online with one `rng.random((m, DRAWS_PER_STEP))` per step, `initial_robots` for
ids 0..n-1, the batch's swept judge (`foresight.core.grid.swept_hits`, cell lists: linear in the
robots), and `respawn_point` drawn in ascending robot id for the robots hit in one step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from foresight.core.geometry import make_arena
from foresight.core.grid import swept_hits
from foresight.core.metrics import potential_terms
from foresight.core.obstacles import DRAWS_PER_STEP, init_obstacles, step_obstacles
from foresight.core.params import Config
from foresight.core.seeds import STREAMS, run_rngs
from foresight.core.spawn import corner_clearance, initial_robots, respawn_point

__all__ = ["Collision", "WorldSim"]


@dataclass(frozen=True)
class Collision:
    """A robot's hit, judged at the end of a step, and where its new life starts."""

    tick: int  # the step at whose end the hit is judged (t + 1), as in the batch events
    robot: int
    obstacle: int  # the nearest obstacle along the step (argmin of the swept distance)
    respawn: tuple[float, float]  # where the robot's new life starts


class WorldSim:
    """Lockstep world. Positions are float64 arena units; time is in ticks (steps).

    Robots 0..n-1 have reserved initial positions; `join` hands them out (or a requested
    one), then new ids n, n+1, ... with a fresh spawn pose once the run has started.
    """

    def __init__(self, cfg: Config, seed: int | None = None, run: int = 0) -> None:
        self.cfg = cfg
        self.arena = make_arena(cfg.arena)
        self.rng = run_rngs(cfg.run.seed if seed is None else seed, run, tuple(STREAMS))
        self.m = cfg.obstacles.count
        self.n = cfg.run.robots
        self.obstacles = init_obstacles(self.rng["obstacles"], self.m, self.arena)
        self.initial = initial_robots(self.rng["robots"], self.n, self.arena, self.obstacles.pos, cfg.spawn)
        self.t = 0
        self.pos: dict[int, np.ndarray] = {}  # active robots at tick t
        self.reserved: dict[int, np.ndarray] = {}  # joined, not yet active
        self.next_id = self.n
        self.started = False
        self.potential: list[tuple[int, float]] = []  # (tick, V) every metric_every ticks

    # -- joining -------------------------------------------------------------------------
    def join(self, want: int | None = None) -> tuple[int, np.ndarray]:
        """Assign an id and a spawn pose (2,). Raises ValueError if `want` is not free."""
        taken = self.pos.keys() | self.reserved.keys()
        if want is not None:
            if want in taken:
                raise ValueError(f"robot id {want} is already taken")
            if want < self.n and not self.started:
                rid, p = want, self.initial[want]
            elif want >= self.n and self.started:  # a replacement its launcher named: a fresh pose
                rid, self.next_id = want, max(self.next_id, want + 1)
                p = initial_robots(self.rng["join"], 1, self.arena, self.obstacles.pos, self.cfg.spawn)[0]
            else:
                raise ValueError(f"robot id {want} is not available (initial ids 0..{self.n - 1} before the start, "
                                 f"ids from {self.n} on after it)")
        elif not self.started and (free := [i for i in range(self.n) if i not in taken]):
            rid, p = free[0], self.initial[free[0]]
        else:
            rid, self.next_id = self.next_id, self.next_id + 1
            p = initial_robots(self.rng["join"], 1, self.arena, self.obstacles.pos, self.cfg.spawn)[0]
        self.reserved[rid] = np.array(p, dtype=float)
        return rid, self.reserved[rid]

    def activate(self, rid: int) -> bool:
        """A joined robot takes part from the current tick on (its token was seen)."""
        p = self.reserved.pop(rid, None)
        if p is None:
            return False
        self.pos[rid] = p
        return True

    def remove(self, rid: int) -> bool:
        """A lost robot leaves the run (its position and any reservation are dropped)."""
        return self.pos.pop(rid, None) is not None or self.reserved.pop(rid, None) is not None

    def start(self) -> None:
        """The run starts: later joins get new ids; V at tick 0 is recorded (if a robot is there)."""
        self.started = True
        self._record_potential()

    # -- one tick ------------------------------------------------------------------------
    @property
    def obstacle_pos(self) -> np.ndarray:
        """(m, 2) obstacle positions at tick t."""
        return self.obstacles.pos

    def advance(self, moves: dict[int, np.ndarray]) -> list[Collision]:
        """End tick t: every active robot moves to moves[id] (or stays if absent), the
        obstacles step, hits along the step are judged and the hit robots respawn.
        Returns the collisions (ascending robot id); afterwards self.t == t + 1.
        """
        ids = sorted(self.pos)
        cur = np.array([self.pos[i] for i in ids], dtype=float).reshape(len(ids), 2)
        new = np.array([moves.get(i, self.pos[i]) for i in ids], dtype=float).reshape(len(ids), 2)
        obs = self.obstacles.pos
        hits: list[Collision] = []
        if self.m:
            u = self.rng["obstacles"].random((self.m, DRAWS_PER_STEP))
            self.obstacles, _ = step_obstacles(self.obstacles, u, self.cfg.obstacles,
                                               self.cfg.obstacle_speed, self.arena)
            nxt = self.obstacles.pos
            # The batch simulator's judge with R = 1 (cell lists: linear in the robots).
            found = swept_hits(cur[None], new[None], obs[None], nxt[None], self.cfg.robot.collision_radius)
            clear = corner_clearance(self.arena, nxt, self.cfg.spawn) if len(found) else None
            for _, k, j in found.tolist():
                p = respawn_point(self.rng["respawn"], self.arena, nxt, self.cfg.spawn, clear)
                new[k] = p
                hits.append(Collision(self.t + 1, ids[k], j, (float(p[0]), float(p[1]))))
        self.pos = {i: new[k].copy() for k, i in enumerate(ids)}
        self.t += 1
        if self.t % self.cfg.run.metric_every == 0:
            self._record_potential()
        return hits

    # -- the realtime clock ----------------------------------------------------------------
    def step_obstacles(self) -> tuple[np.ndarray, np.ndarray]:
        """One world period without robots' moves (realtime: robots move on their own clock).
        Returns the obstacles' (m, 2) positions before and after; self.t advances."""
        before = self.obstacles.pos.copy()
        if self.m:
            u = self.rng["obstacles"].random((self.m, DRAWS_PER_STEP))
            self.obstacles, _ = step_obstacles(self.obstacles, u, self.cfg.obstacles, self.cfg.obstacle_speed,
                                               self.arena)
        self.t += 1
        if self.t % self.cfg.run.metric_every == 0:
            self._record_potential()
        return before, self.obstacles.pos

    def judge(self, rids: list[int], a: np.ndarray, b: np.ndarray, before: np.ndarray,
              after: np.ndarray) -> list[Collision]:
        """Which of the robots rids, going a -> b ((k, 2) each) while the obstacles went
        before -> after, came within the collision radius? They respawn, in the order of
        rids (the respawn stream is drawn in that order), and each Collision carries the
        new position. One cell-list pass for all of them (linear in the robots)."""
        if not self.m or not len(rids):
            return []
        found = swept_hits(np.asarray(a, dtype=float).reshape(1, -1, 2), np.asarray(b, dtype=float).reshape(1, -1, 2),
                           before[None], after[None], self.cfg.robot.collision_radius)
        clear = corner_clearance(self.arena, after, self.cfg.spawn) if len(found) else None
        out = []
        for _, k, j in found.tolist():
            p = respawn_point(self.rng["respawn"], self.arena, after, self.cfg.spawn, clear)
            self.pos[rids[k]] = np.array(p, dtype=float)
            out.append(Collision(self.t, rids[k], j, (float(p[0]), float(p[1]))))
        return out

    def _record_potential(self) -> None:
        if not self.pos:
            return
        ids = sorted(self.pos)
        rob = np.array([self.pos[i] for i in ids])[None]
        terms = potential_terms(rob, self.obstacles.pos[None], self.arena, self.cfg.potential,
                                self.cfg.robot.sensing_range, full=self.cfg.run.full_potential)
        self.potential.append((self.t, float(terms["V"][0])))

    def positions(self, size: int | None = None) -> np.ndarray:
        """(size, 2) positions by robot id at tick t, NaN for robots not taking part."""
        size = max(self.next_id, self.n) if size is None else size
        out = np.full((size, 2), np.nan)
        for i, p in self.pos.items():
            if i < size:
                out[i] = p
        return out

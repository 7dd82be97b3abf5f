"""What a batch run returns, and the bookkeeping of a batch of runs that both steppers
(orchestrator/sim/batch.py and dense.py) share."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from foresight.core.geometry import make_arena
from foresight.core.metrics import potential_terms
from foresight.core.obstacles import batch_trajectories
from foresight.core.params import Config
from foresight.core.scene import Predictions, StepState
from foresight.core.seeds import run_rngs
from foresight.core.spawn import initial_robots

__all__ = ["BatchResult", "Runs"]


@dataclass
class BatchResult:
    """What `simulate` returns: R runs of T steps of one method.

    collisions[r] counts run r's collisions; events lists each one, in step order, as a
    row (run id, step, robot, obstacle), the step being the one the move ended in.
    potential["V"] (and its terms "V_eq5", "V_sensed", "rr", "ro", "rb", see
    `foresight.core.metrics.potential_terms`) is sampled at metric_steps (every
    run.metric_every steps, 0..T). seconds: the wall time of the batch.
    """

    method: str
    run_ids: np.ndarray  # (R,) run indices within the base seed
    collisions: np.ndarray  # (R,) collisions per run
    events: np.ndarray  # (E, 4) int: run index, step, robot, obstacle
    metric_steps: np.ndarray  # (S,) steps at which V was sampled
    potential: dict[str, np.ndarray] = field(default_factory=dict)  # name -> (R, S)
    final_positions: np.ndarray | None = None  # (R, n, 2)
    seconds: float = 0.0

    @staticmethod
    def concat(parts: list[BatchResult]) -> BatchResult:
        """One result of the parts' runs, in the parts' order (their seconds summed)."""
        p0 = parts[0]
        return BatchResult(
            method=p0.method,
            run_ids=np.concatenate([p.run_ids for p in parts]),
            collisions=np.concatenate([p.collisions for p in parts]),
            events=np.concatenate([p.events for p in parts]),
            metric_steps=p0.metric_steps,
            potential={k: np.concatenate([p.potential[k] for p in parts]) for k in p0.potential},
            final_positions=np.concatenate([p.final_positions for p in parts]),
            seconds=sum(p.seconds for p in parts),
        )


class Runs:
    """The bookkeeping both steppers share (batch.py's cell lists, dense.py's all pairs):
    every run's seed streams, obstacle trajectories and starting positions, the collision
    record, the potential samples and the caller's hooks. A stepper owns only how robots
    sense, decide and are judged; it calls `collided` for each hit, `stepped` after each
    step and `result` at the end."""

    def __init__(self, cfg: Config, run_ids: list[int] | np.ndarray | None,
                 progress: Callable[[int], None] | None,
                 trajectory_hook: Callable[[int, np.ndarray, np.ndarray], None] | None,
                 observer: Callable[[int, StepState], None] | None, full_potential: bool) -> None:
        self.t_start = time.perf_counter()
        self.cfg, rp = cfg, cfg.run
        self.method = rp.method
        self.run_ids = np.arange(rp.runs) if run_ids is None else np.asarray(run_ids, dtype=np.int64)
        self.R, self.n, self.m, self.T = len(self.run_ids), rp.robots, cfg.obstacles.count, rp.steps
        self.arena = arena = make_arena(cfg.arena)
        rngs = [run_rngs(rp.seed, int(r)) for r in self.run_ids]
        rng_obs, rng_rob, self.rng_resp = ([g[k] for g in rngs] for k in ("obstacles", "robots", "respawn"))
        self.traj = batch_trajectories(list(rng_obs), self.m, self.T, cfg.obstacles, cfg.obstacle_speed, arena)
        self.pos0 = np.stack([initial_robots(g, self.n, arena, self.traj[i, 0], cfg.spawn)
                              for i, g in enumerate(rng_rob)])
        self.collisions = np.zeros(self.R, dtype=np.int64)
        self.events: list[tuple[int, int, int, int]] = []
        self.metric_every = rp.metric_every
        self.metric_steps = np.arange(0, self.T + 1, rp.metric_every)
        self.pot = {k: np.empty((self.R, len(self.metric_steps))) for k in ("V", "V_eq5", "V_sensed", "rr", "ro", "rb")}
        self.hits: list[tuple[int, int, int]] = []  # (run index, robot, obstacle) of the last move
        self._full = full_potential
        self.progress, self.trajectory_hook, self.observer = progress, trajectory_hook, observer
        self._record_potential(0, self.pos0, self.traj[:, 0])
        if trajectory_hook:
            trajectory_hook(0, self.pos0, self.traj[:, 0])

    def _record_potential(self, k: int, p: np.ndarray, o: np.ndarray) -> None:
        cfg = self.cfg
        terms = potential_terms(p, o, self.arena, cfg.potential, cfg.robot.sensing_range, full=self._full)
        for name in self.pot:
            self.pot[name][:, k] = terms[name]

    def observe(self, k: int, p: np.ndarray, o: np.ndarray, preds: Predictions | None = None) -> None:
        """Hand the observer step k (call only when there is one)."""
        assert self.observer is not None
        v = self.pot["V"][:, k // self.metric_every] if k % self.metric_every == 0 else None
        self.observer(k, StepState.build(k, self.run_ids, p, o, self.hits, v, preds))
        self.hits.clear()

    def collided(self, t: int, r: int, i: int, j: int) -> None:
        """Robot i of run index r met obstacle j during the move from step t to t + 1."""
        self.events.append((int(self.run_ids[r]), t + 1, i, j))
        if self.observer is not None:
            self.hits.append((r, i, j))
        self.collisions[r] += 1

    def stepped(self, t: int, pos: np.ndarray) -> None:
        """Step t + 1 is reached with positions pos (R, n, 2)."""
        if (t + 1) % self.metric_every == 0:
            self._record_potential((t + 1) // self.metric_every, pos, self.traj[:, t + 1])
        if self.trajectory_hook:
            self.trajectory_hook(t + 1, pos, self.traj[:, t + 1])
        if self.progress:
            self.progress(1)

    def result(self, pos: np.ndarray) -> BatchResult:
        """The batch's BatchResult, final positions `pos` (R, n, 2); shows the last step to the observer."""
        if self.observer is not None:
            self.observe(self.T, pos, self.traj[:, self.T])  # no decision at the last step: no predictions
        return BatchResult(
            method=self.method, run_ids=self.run_ids, collisions=self.collisions,
            events=np.array(self.events, dtype=np.int64).reshape(-1, 4),
            metric_steps=self.metric_steps, potential=self.pot, final_positions=pos,
            seconds=time.perf_counter() - self.t_start,
        )

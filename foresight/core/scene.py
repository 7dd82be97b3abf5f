"""What an observer sees at one step of a run, whoever produced it.

The observer contract: every step the producer (the batch simulator, a fleet's live view,
the replay of a run directory) builds one `StepState` and calls `observer(step, state)`,
steps in order from 0. Recorders and viewers (orchestrator/view) consume it; the producers
never import them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .params import PredictionParams
from .prediction import fit_trace, scaling_weights, trace_scaling

__all__ = ["DT", "Predictions", "StepState", "predict_traces", "sample_traces"]

DT = 0.1  # seconds of log time per simulation step (the paper's steps have no duration)


def _readonly(a: np.ndarray) -> np.ndarray:
    v = a.view()
    v.flags.writeable = False
    return v


@dataclass(frozen=True)
class Predictions:
    """The traces the predictive controller fits at one step, one row per sensed pair.

    index: (P, 3) int, (run index, robot, obstacle).  p(t) = c0 + c1 t + c2 t^2, each (P, 2),
    t in steps from now (Sec. III).  tau: (P,) int horizon of Eq. (15), steps.
    rho: (P,) the poly scaling's rho = vhat^2 / (3 eta^2 d^2) (Eq. 12); the weights are
    `foresight.core.prediction.scaling_weights(params, t, rho)`.
    """

    index: np.ndarray
    c0: np.ndarray
    c1: np.ndarray
    c2: np.ndarray
    tau: np.ndarray
    rho: np.ndarray

    def select(self, rows: np.ndarray) -> Predictions:
        """The rows `rows` (an index or a mask over P) of every array."""
        return Predictions(*(a[rows] for a in (self.index, self.c0, self.c1, self.c2, self.tau, self.rho)))


@dataclass(frozen=True)
class StepState:
    """What an observer sees at one step; arrays are read-only and valid during the call.

    step: the step (0..T).  run_ids: (R,) run indices within the base seed.
    robots: (R, n, 2) and obstacles: (R, m, 2) positions at `step` (NaN: not known at this
    step, e.g. a robot a live fleet view has not heard of; such rows are not drawn).
    collisions: (C, 3) int, (run index 0..R-1, robot, obstacle) of the hits during the move
    into `step` (BatchResult.events with step == `step`).  respawned: (C', 2) int, (run
    index, robot) of the robots respawned at `step` (their new positions are in `robots`).
    potential: (R,) the potential V when sampled at this step, else None.
    predictions: the traces fitted at this step (method "pred"), else None.
    """

    step: int
    run_ids: np.ndarray
    robots: np.ndarray
    obstacles: np.ndarray
    collisions: np.ndarray
    respawned: np.ndarray
    potential: np.ndarray | None = None
    predictions: Predictions | None = None

    @classmethod
    def build(cls, step: int, run_ids: ArrayLike, robots: ArrayLike, obstacles: ArrayLike,
              collisions: ArrayLike = (), potential: ArrayLike | None = None,
              predictions: Predictions | None = None, respawned: ArrayLike | None = None) -> StepState:
        """From arrays and (run, robot, obstacle) tuples; respawned defaults to the collided robots."""
        hits = np.array(collisions, dtype=np.int64).reshape(-1, 3)
        resp = hits[:, :2] if respawned is None else np.array(respawned, dtype=np.int64).reshape(-1, 2)
        return cls(int(step), _readonly(np.asarray(run_ids)), _readonly(np.asarray(robots)),
                   _readonly(np.asarray(obstacles)), _readonly(hits), _readonly(resp),
                   None if potential is None else _readonly(np.asarray(potential)), predictions)


def predict_traces(pos: np.ndarray, obs_pos: np.ndarray, obs_time: np.ndarray, obs_count: np.ndarray,
                   now: float, params: PredictionParams, obs_ids: np.ndarray | None = None) -> Predictions:
    """The sensed pairs' traces as `foresight.core.control.predictive_velocity` fits them.

    pos (R, n, 2); obs_pos (R, n, m, H, 2), obs_time (R, n, m, H), obs_count (R, n, m): the
    records the controller gets (`ObstacleMemory.records`); now: the step. With obs_ids
    (R, n, m), the third axis holds slots (`SparseMemory.records`) and obs_ids their
    obstacles, sorted by id within each robot.
    """
    idx = np.nonzero(obs_count >= 1)  # the controller's obs_mask
    c0, c1, c2 = fit_trace(obs_pos[idx], obs_time[idx], obs_count[idx], np.full(idx[0].size, float(now)))
    tau, rho = trace_scaling(pos[idx[:-1]], c0, c1, params)  # as the controller derives them
    pairs = np.stack(idx, axis=-1).astype(np.int64)
    if obs_ids is not None:
        pairs[:, 2] = obs_ids[idx]
    return Predictions(pairs, c0, c1, c2, tau, rho)


def sample_traces(pred: Predictions, params: PredictionParams, points: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """`points` samples of each trace over t = 0..tau: positions (P, points, 2), weights (P, points).

    The samples are spaced quadratically, t_k = tau (k / (points - 1))^2: dense near t = 0,
    where the weights are large (a uniform grid spends most points where zeta is small).
    """
    t = pred.tau[:, None] * np.linspace(0.0, 1.0, points) ** 2  # (P, points), steps
    xy = pred.c0[:, None] + pred.c1[:, None] * t[..., None] + pred.c2[:, None] * t[..., None] ** 2
    return xy, scaling_weights(params, t, pred.rho)

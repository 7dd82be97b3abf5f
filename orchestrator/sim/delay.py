"""Sensing delay for the batch simulator (config [delay]; not in the paper).

Every robot senses the others and the obstacles as they were d steps ago; its own position
is current. The delayed sample time is max(t - d, 0). Without compensation the robot acts
on the old sample as if it were the present (the controller's "now" is the sample time);
with it, the traces are evaluated at the present (now = t) and each neighbour's pose is
moved forward by its last sensed displacement (capped at one step length) times the age.
"""

from __future__ import annotations

from collections import deque

import numba
import numpy as np

from foresight.core.latency import extrapolate
from foresight.core.params import Config

__all__ = ["DelayedSensing", "sense_kernel"]


@numba.njit(cache=True)
def sense_kernel(pos, obs, rng2, nbr_mask, sensed):
    """Who senses whom, for a batch: pos (R,n,2), obs (R,m,2) -> nbr_mask (R,n,n) (self
    excluded), sensed (R,n,m); within range means squared distance <= rng2."""
    for b in range(pos.shape[0]):
        n = pos.shape[1]
        for i in range(n):
            for j in range(n):
                dx = pos[b, i, 0] - pos[b, j, 0]
                dy = pos[b, i, 1] - pos[b, j, 1]
                nbr_mask[b, i, j] = (i != j) and (dx * dx + dy * dy <= rng2)
            for j in range(obs.shape[1]):
                dx = pos[b, i, 0] - obs[b, j, 0]
                dy = pos[b, i, 1] - obs[b, j, 1]
                sensed[b, i, j] = dx * dx + dy * dy <= rng2



class DelayedSensing:
    """The robots' pose history (the last d + 2 steps) and what a robot senses late."""

    def __init__(self, cfg: Config, pos: np.ndarray) -> None:
        self.d = cfg.delay.steps
        self.compensate = cfg.delay.compensate
        self.step = cfg.robot.step
        self.rng2 = cfg.robot.sensing_range**2
        self.hist: deque[np.ndarray] = deque([pos.copy()], maxlen=self.d + 2)  # newest last

    def push(self, pos: np.ndarray) -> None:
        """Record the robots' poses (R, n, 2) reached at the next step."""
        self.hist.append(pos.copy())

    def sample_time(self, t: int) -> int:
        """The step whose data a robot senses at step t: t - d (not before 0)."""
        return max(t - self.d, 0)

    def sense(self, t: int, pos: np.ndarray, traj: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
        """At step t: neighbour poses (R, n, n, 2) as used, their mask (R, n, n), the
        obstacles sensed at the sample time (R, m, 2), sensed (R, n, m), and the
        controller's "now"."""
        ts = self.sample_time(t)
        k = len(self.hist) - 1 - (t - ts)  # index of the pose sample at ts
        nbr = self.hist[k]
        if self.compensate and t > ts:
            prev = self.hist[k - 1] if k >= 1 else nbr
            nbr = extrapolate(nbr, prev, 1.0, float(t - ts), self.step)
        obs = np.ascontiguousarray(traj[:, ts])
        R, n_rob, m = pos.shape[0], pos.shape[1], obs.shape[1]
        sensed = np.empty((R, n_rob, m), dtype=bool)
        sense_kernel(pos, obs, self.rng2, np.empty((R, n_rob, n_rob), dtype=bool), sensed)
        diff = pos[:, :, None, :] - nbr[:, None, :, :]
        mask = np.sum(diff * diff, axis=-1) <= self.rng2
        mask[:, np.arange(n_rob), np.arange(n_rob)] = False
        nbr_b = np.broadcast_to(nbr[:, None], (R, n_rob, n_rob, 2))
        return nbr_b, mask, obs, sensed, float(t if self.compensate else ts)

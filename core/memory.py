"""A robot's own records of the obstacles it senses (histories belong to the observer).

One semantics for the batch simulator and the agent processes: a ring of the last B
sensed samples per obstacle, newest first. A gap longer than `record_max_age` spacings
makes the records stale: the history restarts from the new sample. Arrays have any leading
shape: (runs, robots, M, B) in the simulator, (M, B) in an agent.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import PredictionParams

__all__ = ["NEVER", "ObstacleMemory", "select_records"]

NEVER = -1e12  # time of an empty slot: finite, so arithmetic on it stays quiet


@dataclass
class ObstacleMemory:
    pos: np.ndarray  # (..., M, B, 2)
    time: np.ndarray  # (..., M, B)
    count: np.ndarray  # (..., M) valid samples in the ring

    @classmethod
    def empty(cls, lead: tuple[int, ...], m: int, params: PredictionParams) -> ObstacleMemory:
        b = 2 * params.record_spacing + 1
        return cls(np.zeros((*lead, m, b, 2)), np.full((*lead, m, b), NEVER),
                   np.zeros((*lead, m), dtype=np.int64))

    @property
    def capacity(self) -> int:
        return self.time.shape[-1]

    def update(self, sensed: np.ndarray, obs_pos: np.ndarray, now: float,
               params: PredictionParams) -> None:
        """Record `obs_pos` (..., M, 2) where `sensed` (..., M) at time `now` (in place)."""
        stale = (now - self.time[..., 0]) > params.record_max_age * params.record_spacing
        cnt = np.where(stale, 0, self.count)
        s = sensed
        if not s.any():
            self.count = cnt
            return
        # shift the ring by one where sensed, then write the new sample at slot 0
        pos, time = self.pos[s], self.time[s]  # copies (k, B, 2), (k, B)
        pos[:, 1:] = pos[:, :-1].copy()
        pos[:, 0] = obs_pos[s]
        time[:, 1:] = time[:, :-1].copy()
        time[:, 0] = now
        self.pos[s] = pos
        self.time[s] = time
        cnt = np.where(s, np.minimum(cnt + 1, self.capacity), cnt)
        self.count = cnt

    def reset(self, where: np.ndarray) -> None:
        """Forget everything for the rows in `where` (...): a respawned robot."""
        self.count[where] = 0
        self.time[where] = NEVER

    def records(self, now: float, params: PredictionParams, sensed_now: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The three records for the predictor, see `select_records`."""
        cnt = np.where(sensed_now, self.count, 0)
        return select_records(self.pos, self.time, cnt, params.record_spacing)


def select_records(pos: np.ndarray, time: np.ndarray, count: np.ndarray, spacing: int
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pick p(0), p(-k), p(-2k) from a ring (newest first): the samples whose times are
    closest to t0 - k and t0 - 2k (exactly those when sampling is regular). With fewer
    samples than needed, the oldest ones available stand in (non-successive records).

    pos (..., M, B, 2), time (..., M, B), count (..., M) ->
    (pos (..., M, 3, 2), time (..., M, 3), count (..., M) in 0..3).
    """
    b = time.shape[-1]
    if spacing == 1 or b <= 3:
        n = min(3, b)
        return pos[..., :n, :], time[..., :n], np.minimum(count, n)
    slots = np.arange(b)
    ok = slots < count[..., None]  # (..., M, B)
    t0 = time[..., :1]
    big = np.inf
    # leave room for a third record when there are at least three samples
    last1 = np.maximum(count - 2, 1)[..., None]
    c1 = np.where(ok & (slots >= 1) & (slots <= last1), np.abs(time - (t0 - spacing)), big)
    i1 = np.argmin(c1, axis=-1)
    c2 = np.where(ok & (slots > i1[..., None]), np.abs(time - (t0 - 2 * spacing)), big)
    i2 = np.argmin(c2, axis=-1)
    idx = np.stack([np.zeros_like(i1), i1, i2], axis=-1)  # (..., M, 3)
    out_pos = np.take_along_axis(pos, idx[..., None], axis=-2)
    out_time = np.take_along_axis(time, idx, axis=-1)
    return out_pos, out_time, np.minimum(count, 3)

"""A robot's own records of the obstacles it senses (histories belong to the observer).

One semantics for the batch simulator and the agent processes: a ring of the last B
sensed samples per obstacle, newest first. A gap longer than `record_max_age` spacings
makes the records stale: the history restarts from the new sample. Arrays have any leading
shape: (runs, robots, M, B) in the simulator, (M, B) in an agent.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from .params import PredictionParams

__all__ = ["NEVER", "ObstacleMemory", "SparseMemory", "newest_records", "select_records"]

NEVER = -1e12  # time of an empty slot: finite, so arithmetic on it stays quiet


@dataclass
class ObstacleMemory:
    """Rings of sensed obstacle samples, newest first: pos (..., M, B, 2), time (..., M, B) in
    steps, count (..., M) valid slots; B = 2 record_spacing + 1."""

    pos: np.ndarray  # (..., M, B, 2)
    time: np.ndarray  # (..., M, B)
    count: np.ndarray  # (..., M) valid samples in the ring

    @classmethod
    def empty(cls, lead: tuple[int, ...], m: int, params: PredictionParams) -> ObstacleMemory:
        """A memory with nothing recorded for leading shape `lead` and `m` obstacles."""
        b = 2 * params.record_spacing + 1
        return cls(np.zeros((*lead, m, b, 2)), np.full((*lead, m, b), NEVER),
                   np.zeros((*lead, m), dtype=np.int64))

    @property
    def capacity(self) -> int:
        """B, the slots per obstacle."""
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


def newest_records(pos: np.ndarray, now: float, sensed: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The records of a robot that keeps none (every controller but "pred" and "safe"): each
    obstacle sensed now is known by its one sample, taken at `now`. pos (..., M, 2),
    sensed (..., M) -> (pos (..., M, 1, 2) a view, time (..., M, 1), count (..., M) in 0..1),
    shaped as `select_records` gives them."""
    return pos[..., None, :], np.full((*sensed.shape, 1), now), sensed.astype(np.int64)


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


@numba.njit(cache=True)
def _sparse_update(ids, pos, time, count, offsets, idx, obs, per_run, now, max_age, first):  # type: ignore[no-untyped-def]  # a numba kernel
    """`ObstacleMemory.update` on the slots of rows first.. (see SparseMemory). Returns the
    row whose slots would overflow (left untouched), or -1 when every row is done."""
    rows, cap, b = pos.shape[0], pos.shape[1], pos.shape[2]
    kmax = 0
    for r in range(first, rows):
        kmax = max(kmax, offsets[r + 1] - offsets[r])
    tid = np.empty(cap + kmax, dtype=np.int64)
    tpos = np.empty((cap + kmax, b, 2))
    ttime = np.empty((cap + kmax, b))
    tcnt = np.empty(cap + kmax, dtype=np.int64)
    for r in range(first, rows):
        run = r // per_run
        u, a, a_end, k = 0, offsets[r], offsets[r + 1], 0
        while (u < cap and ids[r, u] >= 0) or a < a_end:
            have = u < cap and ids[r, u] >= 0
            j = idx[a] if a < a_end else -1
            if have and (j < 0 or ids[r, u] < j):  # recorded, not sensed now: kept while fresh
                if not now - time[r, u, 0] > max_age:
                    tid[k] = ids[r, u]
                    tpos[k] = pos[r, u]
                    ttime[k] = time[r, u]
                    tcnt[k] = count[r, u]
                    k += 1
                u += 1
                continue
            tid[k] = j
            if have and ids[r, u] == j:  # sensed again: shift the ring, newest first
                cnt = 0 if now - time[r, u, 0] > max_age else count[r, u]
                for s in range(b - 1, 0, -1):
                    tpos[k, s] = pos[r, u, s - 1]
                    ttime[k, s] = time[r, u, s - 1]
                u += 1
            else:  # first sample (or the first after the records went stale and were dropped)
                cnt = 0
                for s in range(1, b):
                    tpos[k, s] = 0.0
                    ttime[k, s] = NEVER
            tpos[k, 0, 0] = obs[run, j, 0]
            tpos[k, 0, 1] = obs[run, j, 1]
            ttime[k, 0] = now
            tcnt[k] = min(cnt + 1, b)
            k += 1
            a += 1
        if k > cap:
            return r
        for s in range(k):
            ids[r, s] = tid[s]
            pos[r, s] = tpos[s]
            time[r, s] = ttime[s]
            count[r, s] = tcnt[s]
        for s in range(k, cap):
            ids[r, s] = -1
    return -1


class SparseMemory:
    """`ObstacleMemory` for many robots and many obstacles: per robot only the obstacles it
    has sensed recently (records not yet stale), in slots sorted by obstacle id, instead of
    a ring for every (robot, obstacle) pair (issue 11: that is quadratic in the swarm at
    constant density). Rows are robots of shape `lead` (runs, robots); the records the
    controller gets are those of `ObstacleMemory` for the obstacles sensed now, at their
    slots instead of at their obstacle index (tested equal).

    A record is dropped once it is stale (older than record_max_age spacings): the dense
    memory would restart its history from the next sample, and so does a new slot.
    """

    def __init__(self, lead: tuple[int, int], params: PredictionParams, capacity: int = 4) -> None:
        self.lead = lead
        self.params = params
        self.b = 2 * params.record_spacing + 1
        rows = lead[0] * lead[1]
        self.ids = np.full((rows, capacity), -1, dtype=np.int64)
        self.pos = np.zeros((rows, capacity, self.b, 2))
        self.time = np.full((rows, capacity, self.b), NEVER)
        self.count = np.zeros((rows, capacity), dtype=np.int64)

    def _grow(self) -> None:
        extra = self.ids.shape[1]
        self.ids = np.concatenate([self.ids, np.full_like(self.ids, -1)], axis=1)
        self.pos = np.concatenate([self.pos, np.zeros_like(self.pos)], axis=1)
        self.time = np.concatenate([self.time, np.full((self.time.shape[0], extra, self.b), NEVER)], axis=1)
        self.count = np.concatenate([self.count, np.zeros_like(self.count)], axis=1)

    def update(self, offsets: np.ndarray, idx: np.ndarray, obs_pos: np.ndarray, now: float) -> None:
        """Record the sensed obstacles: row r (robot lead-flattened) senses idx[offsets[r]:
        offsets[r + 1]] (ascending ids, e.g. `foresight.core.grid.near`) at positions obs_pos (runs, m, 2)."""
        p = self.params
        first = 0
        obs = np.ascontiguousarray(obs_pos, dtype=np.float64)
        while (first := _sparse_update(self.ids, self.pos, self.time, self.count, offsets, idx, obs,
                                       self.lead[1], float(now), p.record_max_age * p.record_spacing, first)) >= 0:
            self._grow()

    def reset(self, where: np.ndarray) -> None:
        """Forget every record of the robots in `where` (lead) bool: respawned robots."""
        self.ids[np.asarray(where).reshape(-1)] = -1

    def records(self, now: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(pos (*lead, S, 3, 2), time (*lead, S, 3), count (*lead, S), ids (*lead, S)): the
        records of the obstacles sensed at `now`, ascending id, S the most of any robot
        (count 0 and id -1 in the slots left over)."""
        ids, pos, time, cnt = _sensed_now(self.ids, self.pos, self.time, self.count, float(now))
        pos, time, cnt = select_records(pos, time, cnt, self.params.record_spacing)
        s, lead = ids.shape[1], self.lead
        return (pos.reshape(*lead, s, 3, 2), time.reshape(*lead, s, 3), cnt.reshape(*lead, s),
                ids.reshape(*lead, s))


@numba.njit(cache=True)
def _sensed_now(ids, pos, time, count, now):  # type: ignore[no-untyped-def]  # a numba kernel
    """The slots sensed at `now` (newest record at now), packed to the front of each row."""
    rows, cap = ids.shape
    width = 1
    for r in range(rows):
        k = 0
        for u in range(cap):
            if ids[r, u] >= 0 and time[r, u, 0] == now:
                k += 1
        width = max(width, k)
    b = pos.shape[2]
    out_ids = np.full((rows, width), -1, dtype=np.int64)
    out_pos = np.zeros((rows, width, b, 2))
    out_time = np.full((rows, width, b), NEVER)
    out_cnt = np.zeros((rows, width), dtype=np.int64)
    for r in range(rows):
        k = 0
        for u in range(cap):
            if ids[r, u] >= 0 and time[r, u, 0] == now:
                out_ids[r, k] = ids[r, u]
                out_pos[r, k] = pos[r, u]
                out_time[r, k] = time[r, u]
                out_cnt[r, k] = count[r, u]
                k += 1
    return out_ids, out_pos, out_time, out_cnt

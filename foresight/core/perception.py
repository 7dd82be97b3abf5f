"""What a robot knows when it decides: the controllers' only input.

Ragged sets (neighbours, obstacles) are padded arrays plus masks, with any leading shape:
() for one agent process, (runs, robots) for the batch simulator. Shapes are validated
here, once, not inside every kernel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from foresight.core.errors import ForesightError

__all__ = ["Perception", "PerceptionError"]


class PerceptionError(ForesightError, ValueError):
    """Arrays whose shapes do not fit together (the message names the field)."""
    pass


@dataclass(frozen=True)
class Perception:
    """One snapshot, per robot.

    pos: (..., 2) own position.  now: scalar or (...) current time, steps.
    nbr_pos: (..., K, 2) sensed robots; nbr_mask: (..., K).
    obs_pos: (..., M, H, 2) records of each sensed obstacle, newest first (H >= 1);
    obs_time: (..., M, H) their times, steps; obs_count: (..., M) valid records, 0 = not
    sensed now. An obstacle enters the controller only if it is sensed now (count >= 1).
    """

    pos: np.ndarray
    now: np.ndarray
    nbr_pos: np.ndarray  # may broadcast over the leading shape (a run's robots, shared)
    nbr_mask: np.ndarray
    obs_pos: np.ndarray
    obs_time: np.ndarray
    obs_count: np.ndarray

    def __post_init__(self) -> None:
        lead = self.pos.shape[:-1]
        if self.pos.shape[-1:] != (2,):
            raise PerceptionError(f"pos must be (..., 2), got {self.pos.shape}")
        if (self.nbr_pos.ndim != len(lead) + 2 or self.nbr_pos.shape[-1] != 2
                or not _broadcasts(self.nbr_pos.shape[:-2], lead)):
            raise PerceptionError(f"nbr_pos must be (..., K, 2) with ... = {lead} (or broadcastable to it), "
                                  f"got {self.nbr_pos.shape}")
        if self.nbr_mask.shape != (*lead, self.nbr_pos.shape[-2]):
            raise PerceptionError(f"nbr_mask must be {(*lead, self.nbr_pos.shape[-2])}, got {self.nbr_mask.shape}")
        if self.obs_pos.ndim != len(lead) + 3 or self.obs_pos.shape[-1] != 2:
            raise PerceptionError(f"obs_pos must be (..., M, H, 2) with ... = {lead}, got {self.obs_pos.shape}")
        if self.obs_time.shape != self.obs_pos.shape[:-1]:
            raise PerceptionError(f"obs_time must be {self.obs_pos.shape[:-1]}, got {self.obs_time.shape}")
        if self.obs_count.shape != self.obs_pos.shape[:-2]:
            raise PerceptionError(f"obs_count must be {self.obs_pos.shape[:-2]}, got {self.obs_count.shape}")

    @classmethod
    def build(cls, pos: ArrayLike, nbr_pos: ArrayLike | None = None, nbr_mask: ArrayLike | None = None,
              obs_pos: ArrayLike | None = None, obs_time: ArrayLike | None = None,
              obs_count: ArrayLike | None = None, now: ArrayLike = 0.0) -> Perception:
        """Convenience constructor: missing sets become empty (K = 0 or M = 0)."""
        pos = np.asarray(pos, dtype=float)
        lead = pos.shape[:-1]
        if nbr_pos is None:
            nbr_pos = np.zeros((*lead, 0, 2))
        nbr_pos = np.asarray(nbr_pos, dtype=float)
        if nbr_mask is None:
            nbr_mask = np.ones(nbr_pos.shape[:-1], dtype=bool)
        if obs_pos is None:
            obs_pos = np.zeros((*lead, 0, 3, 2))
        obs_pos = np.asarray(obs_pos, dtype=float)
        if obs_time is None:
            obs_time = np.zeros(obs_pos.shape[:-1])
        if obs_count is None:
            obs_count = np.full(obs_pos.shape[:-2], obs_pos.shape[-2], dtype=np.int64)
        return cls(pos, np.asarray(now, dtype=float), nbr_pos, np.asarray(nbr_mask, dtype=bool),
                   obs_pos, np.asarray(obs_time, dtype=float), np.asarray(obs_count, dtype=np.int64))

    @property
    def obs_mask(self) -> np.ndarray:
        """Which obstacles are sensed now (count >= 1): (..., M) bool."""
        return self.obs_count >= 1

    @property
    def obs_now(self) -> np.ndarray:
        """Newest record of each obstacle, (..., M, 2)."""
        return self.obs_pos[..., 0, :]


def _broadcasts(shape: tuple[int, ...], target: tuple[int, ...]) -> bool:
    return len(shape) == len(target) and all(a in (1, b) for a, b in zip(shape, target))

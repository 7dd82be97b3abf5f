"""What a batch run returns (orchestrator/sim/batch.py and dense.py)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["BatchResult"]


@dataclass
class BatchResult:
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

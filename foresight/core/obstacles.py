"""Obstacle motion: straight lines, random circular episodes, specular reflection at walls.

The paper: "Each obstacle moves along a straight line and randomly starts a circular
movement for a randomly chosen time, then it resumes a straight line movement."
Obstacles ignore robots, so a run's whole trajectory depends only on its own generator:
every method sees the same obstacles for the same seed (common random numbers).

Each step consumes exactly `DRAWS_PER_STEP` uniforms per obstacle, whatever the state, so
stepping online (the world process) and in bulk (the simulator) use one random stream.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import Arena
from .params import ObstacleParams

__all__ = ["DRAWS_PER_STEP", "ObstacleState", "init_obstacles", "step_obstacles", "trajectories"]

DRAWS_PER_STEP = 4  # start?, radius, direction, duration


@dataclass
class ObstacleState:
    """The obstacles' motion state; `step_obstacles` returns a new one."""

    pos: np.ndarray  # (..., m, 2)
    heading: np.ndarray  # (..., m) radians
    omega: np.ndarray  # (..., m) rad/step while turning, 0 otherwise
    turn_left: np.ndarray  # (..., m) steps of the current episode left

    def copy(self) -> ObstacleState:
        """A deep copy (every array copied)."""
        return ObstacleState(self.pos.copy(), self.heading.copy(), self.omega.copy(),
                             self.turn_left.copy())


def init_obstacles(rng: np.random.Generator, m: int, arena: Arena, margin: float = 1.0) -> ObstacleState:
    """`m` obstacles at uniform positions `margin` inside the arena with uniform headings,
    none turning (draws the positions, then the headings, from `rng`)."""
    pos = arena.sample_uniform(rng, (m,), margin=margin)
    heading = rng.uniform(0.0, 2 * np.pi, size=m)
    return ObstacleState(pos, heading, np.zeros(m), np.zeros(m, dtype=np.int64))


def step_obstacles(state: ObstacleState, u: np.ndarray, params: ObstacleParams, speed: float,
                   arena: Arena) -> tuple[ObstacleState, np.ndarray]:
    """Advance one step. u: (..., m, DRAWS_PER_STEP) uniforms in [0, 1).

    Returns the new state and the obstacles' displacement this step (..., m, 2) as moved
    before reflection, for reference.
    """
    heading, omega, left = state.heading.copy(), state.omega.copy(), state.turn_left.copy()
    start = (left <= 0) & (u[..., 0] < params.turn_rate)
    radius = params.turn_radius_min + u[..., 1] * (params.turn_radius_max - params.turn_radius_min)
    sign = np.where(u[..., 2] < 0.5, -1.0, 1.0)
    dur = params.turn_steps_min + np.floor(
        u[..., 3] * (params.turn_steps_max - params.turn_steps_min + 1)).astype(np.int64)
    omega = np.where(start, sign * speed / radius, omega)
    left = np.where(start, dur, left)
    turning = left > 0
    heading = heading + np.where(turning, omega, 0.0)
    left = np.where(turning, left - 1, 0)
    omega = np.where(left > 0, omega, 0.0)

    d = speed * np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    new = state.pos + d
    # Reflect off the walls: mirror the point and the heading across the violated edge.
    for _ in range(3):
        mirrored = arena.mirror_once(new)
        if mirrored is None:
            break
        new, out, n = mirrored
        vx, vy = np.cos(heading), np.sin(heading)
        vdot = vx * n[..., 0] + vy * n[..., 1]
        vx, vy = vx - 2 * vdot * n[..., 0], vy - 2 * vdot * n[..., 1]
        heading = np.where(out, np.arctan2(vy, vx), heading)
    new = arena.project_inside(new)
    return ObstacleState(new, np.mod(heading, 2 * np.pi), omega, left), d


def trajectories(rng: np.random.Generator, m: int, steps: int, params: ObstacleParams,
                 speed: float, arena: Arena) -> np.ndarray:
    """Positions at t = 0..steps for one run: (steps + 1, m, 2). Same stream as online use."""
    return batch_trajectories([rng], m, steps, params, speed, arena)[0]


def batch_trajectories(rngs: list[np.random.Generator], m: int, steps: int,
                       params: ObstacleParams, speed: float, arena: Arena) -> np.ndarray:
    """`trajectories` for many runs at once, vectorized over runs: (R, steps + 1, m, 2)."""
    states = [init_obstacles(r, m, arena) for r in rngs]
    u = np.stack([r.random((steps, m, DRAWS_PER_STEP)) for r in rngs])  # (R, steps, m, 4)
    st = ObstacleState(np.stack([s.pos for s in states]), np.stack([s.heading for s in states]),
                       np.stack([s.omega for s in states]), np.stack([s.turn_left for s in states]))
    out = np.empty((len(rngs), steps + 1, m, 2))
    out[:, 0] = st.pos
    if m == 0:
        return out
    for t in range(steps):
        st, _ = step_obstacles(st, u[:, t], params, speed, arena)
        out[:, t + 1] = st.pos
    return out

"""What the world grants a robot when it joins: `JoinTerms`, built once from the world's
accepted join reply (docs/protocol.md, sections 5 and 6), whole and checked, or refused.

The reply's schema (foresight.wire `JoinReplyMsg`) has already checked every field's type
and bounds; what is checked here is what a robot needs besides: a config it can build its
parameters from, and a geometry and clock it can run on (positive cell size, deadline,
rate and expiry). A reply that fails is malformed (the robot counts it and asks again),
like one that fails its schema.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from foresight import wire
from foresight.core.nodeopts import WorldOptions
from foresight.core.params import Config, config_from_mapping

__all__ = ["JoinTerms"]

_WORLD = WorldOptions()  # the world's defaults (foresight/core/nodeopts.py), for a reply's absent fields


@dataclass(frozen=True, kw_only=True)
class JoinTerms:
    """The run as the world announced it to us: who we are, where we start, its parameters,
    geometry and clock. Frozen: it does not change during a run."""

    id: int  # our robot id
    pos: tuple[float, float]  # the spawn position
    t: int  # the first tick (or period) we take part in
    m: int  # obstacles in the run
    steps: int  # ticks in the run
    cfg: Config  # the run's parameters
    cell_size: float  # side of the spatial cells (arena units)
    pose_deadline: float  # lockstep: how long a tick waits for its cell states (s)
    # a lockstep world leaves out its realtime clock's fields: the world's defaults stand in
    clock: Literal["lockstep", "realtime"] = "lockstep"  # the run's clock (WorldOptions' default)
    rate: float = _WORLD.rate  # realtime: control periods per second
    expire: float = _WORLD.expire  # realtime: a neighbour's pose is used while younger than this (s)
    relay: bool = False  # realtime: the others' poses come in the world's cell states (absent = false: the wire's rule)
    # derived from the above, once
    sensing_range: float = field(init=False)
    focus_radius: float = field(init=False)  # realtime without relay: sensing range + one step
    direct_poses: bool = field(init=False)  # realtime without relay: we read the others' pose keys

    def __post_init__(self) -> None:
        for name in ("cell_size", "pose_deadline", "rate", "expire"):
            if not getattr(self, name) > 0:
                raise wire.WireError(f"join_reply: {name} must be > 0, got {getattr(self, name)!r}")
        robot = self.cfg.robot
        object.__setattr__(self, "sensing_range", robot.sensing_range)
        object.__setattr__(self, "focus_radius", robot.sensing_range + robot.step * (1.0 + 1e-6))
        object.__setattr__(self, "direct_poses", self.clock == "realtime" and not self.relay)

    @classmethod
    def from_reply(cls, rep: wire.JoinReplyMsg) -> JoinTerms:
        """The terms of an accepted (`ok`) reply, decoded; raises WireError (unusable terms)
        or ConfigError (a config we cannot build parameters from)."""
        if not rep["ok"]:
            raise wire.WireError("join_reply: a refusal grants no terms")
        cfg = config_from_mapping(rep["config"], "join reply")
        x, y = rep["pos"]
        return cls(id=rep["id"], pos=(x, y), t=rep["t"], m=rep["m"], steps=rep["steps"], cfg=cfg,
                   cell_size=rep["cell_size"], pose_deadline=rep["pose_deadline"],
                   clock=rep.get("clock", "lockstep"), rate=rep.get("rate", _WORLD.rate),
                   expire=rep.get("expire", _WORLD.expire), relay=rep.get("relay", False))

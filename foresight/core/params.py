"""Parameters: frozen, keyword-only dataclasses, loaded strictly from one TOML file.

Units: lengths in arena units (the octagon has circumradius 18), time in simulation steps.
Defaults are the calibrated paper setup (see docs/reproduction.md for how each open value
was chosen; the calibrated ones were fitted on the two baselines only).

The strict reading (unknown keys, types, errors naming the key and the file, TOML files,
--set items) is foresight.core.config_io's; `config_from_mapping`, `apply_overrides` and
`load_config` here apply it to Config. A bad value raises ConfigError (defined there).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, get_args

from foresight.core.config_io import ConfigError, nest_dotted, read_toml, replace_sections

__all__ = [
    "BATCH_ONLY_METHODS", "FLEET_METHODS", "METHODS", "ArenaParams", "Config", "ConfigError", "DelayParams",
    "DensityParams", "ObstacleParams", "PotentialParams", "PredictionParams", "RobotParams", "RunParams",
    "SafetyParams", "SpawnParams", "apply_overrides", "config_from_mapping", "load_config",
]

# "safe": the paper's field plus the evasive layer over the predicted traces (foresight.core.safety);
# "bound": the same layer fed the obstacles' true future (batch simulator only).
Method = Literal["voro", "naive", "pred", "safe", "bound"]
METHODS: tuple[str, ...] = get_args(Method)
BATCH_ONLY_METHODS: tuple[str, ...] = ("bound",)
FLEET_METHODS: tuple[str, ...] = tuple(m for m in METHODS if m not in BATCH_ONLY_METHODS)
Scaling = Literal["poly", "exp"]
SpeedMode = Literal["constant", "saturate"]
Trace = Literal["parabola", "circle"]
FirstSight = Literal["static", "disc"]


def _check(cond: bool, key: str, msg: str) -> None:
    if not cond:
        raise ConfigError(f"{key}: {msg}")


@dataclass(frozen=True, kw_only=True)
class ArenaParams:
    """The regular polygon the swarm covers (paper: an octagon of radius 18)."""

    radius: float = 18.0  # circumradius, length units
    sides: int = 8
    rotation_deg: float = 22.5  # 22.5 puts flat edges on the axes for an octagon

    def __post_init__(self) -> None:
        _check(self.radius > 0, "arena.radius", "must be > 0")
        _check(self.sides >= 3, "arena.sides", "must be >= 3")


@dataclass(frozen=True, kw_only=True)
class RobotParams:
    """A robot: sensing range, step length per step and collision radius (arena units)."""

    sensing_range: float = 8.0  # paper: 8
    step: float = 0.44  # length a robot moves per step (open in the paper; calibrated)
    collision_radius: float = 0.40  # robot-obstacle distance that counts as a hit (calibrated)
    speed_mode: SpeedMode = "constant"  # "constant": always move `step`; "saturate": min(|v|, step)

    def __post_init__(self) -> None:
        _check(self.sensing_range > 0, "robot.sensing_range", "must be > 0")
        _check(self.step > 0, "robot.step", "must be > 0")
        _check(self.collision_radius > 0, "robot.collision_radius", "must be > 0")
        _check(self.speed_mode in get_args(SpeedMode), "robot.speed_mode",
               f"must be one of {get_args(SpeedMode)}, got {self.speed_mode!r}")


@dataclass(frozen=True, kw_only=True)
class PotentialParams:
    """Weights of Eq. (3)-(6): w_ij = w_j, per kind of object j."""

    h: float = 1.0  # exponent of Eq. (3); paper uses 1 (force ~ 1/r^2)
    w_robot: float = 1.0  # paper: 1
    w_obstacle: float = 6.0  # paper: 6
    w_boundary: float = 0.8  # line density of the boundary (open; calibrated)

    def __post_init__(self) -> None:
        _check(self.h > 0, "potential.h", "must be > 0")
        for k in ("w_robot", "w_obstacle", "w_boundary"):
            _check(getattr(self, k) >= 0, f"potential.{k}", "must be >= 0")


@dataclass(frozen=True, kw_only=True)
class PredictionParams:
    """The paper's method: parabola prediction (Sec. III) and time scaling (Eq. 8-12, 15)."""

    scaling: Scaling = "poly"
    eta: float = 0.8  # Eq. (9); Figs. 6-8 use 0.8
    alpha: float = 0.6  # exponential scaling alpha^(t / exp_time_unit)
    exp_time_unit: float = 1.0  # steps per unit of t in alpha^t
    tau_factor: float = 10.0  # horizon tau = ceil(tau_factor * tau0) (poly), see tau_max
    tau_max: int = 200  # hard cap on the horizon, steps
    exp_tail: float = 1e-3  # exp scaling: horizon where alpha^t falls below this
    record_spacing: int = 1  # steps between the three records p(-2k), p(-k), p(0)
    record_max_age: float = 3.0  # records older than this many spacings are dropped

    def __post_init__(self) -> None:
        _check(self.scaling in get_args(Scaling), "prediction.scaling",
               f"must be one of {get_args(Scaling)}, got {self.scaling!r}")
        _check(self.eta > 0, "prediction.eta", "must be > 0")
        _check(0 < self.alpha < 1, "prediction.alpha", "must be in (0, 1)")
        _check(self.exp_time_unit > 0, "prediction.exp_time_unit", "must be > 0")
        _check(self.tau_factor > 0, "prediction.tau_factor", "must be > 0")
        _check(self.tau_max >= 1, "prediction.tau_max", "must be >= 1")
        _check(0 < self.exp_tail < 1, "prediction.exp_tail", "must be in (0, 1)")
        _check(self.record_spacing >= 1, "prediction.record_spacing", "must be >= 1")
        _check(self.record_max_age >= 1, "prediction.record_max_age", "must be >= 1")


@dataclass(frozen=True, kw_only=True)
class SafetyParams:
    """The evasive layer of methods "safe" and "bound" (foresight.core.safety; not in the paper).

    Each step the robot tries `headings` directions at its constant speed (the field's own
    first, then ever farther from it) and keeps the first whose straight path keeps the
    predicted clearance from every sensed obstacle >= `margin` over the next `horizon`
    steps; if none does, the one with the largest minimum clearance.
    """

    horizon: int = 5  # steps of predicted trace checked
    margin: float = 1.6  # clearance required, length units (collision radius is 0.40; docs/beyond.md)
    margin_growth: float = 0.15  # the margin grows by this much per step of the horizon
    headings: int = 32  # sampled directions, evenly spaced, the field's direction first
    records: int = 3  # at most this many records per trace: 1 static, 2 constant velocity, 3 the curve
    trace: Trace = "circle"  # with 3 records: "parabola" (Sec. III) or "circle" (see foresight.core.safety)
    envelope: bool = False  # circle trace: also the model's straight and tightest turns from now
    reflect: bool = True  # mirror predicted positions that leave the arena back in (walls reflect)
    # seen once, no heading: "static", or "disc": within v (age + k) of its record (v: model speed)
    first_sight: FirstSight = "static"
    age_growth: float = 0.0  # the margin grows by this per step of a record's age (delayed data)

    def __post_init__(self) -> None:
        _check(self.horizon >= 1, "safety.horizon", "must be >= 1")
        for key in ("margin", "margin_growth", "age_growth"):
            _check(getattr(self, key) >= 0, f"safety.{key}", "must be >= 0")
        _check(self.headings >= 1, "safety.headings", "must be >= 1")
        _check(1 <= self.records <= 3, "safety.records", "must be 1, 2 or 3")
        for key, kinds in (("trace", Trace), ("first_sight", FirstSight)):
            value = getattr(self, key)
            _check(value in get_args(kinds), f"safety.{key}", f"must be one of {get_args(kinds)}, got {value!r}")
        _check(not (self.envelope and self.trace != "circle"), "safety.envelope", 'needs trace = "circle"')


@dataclass(frozen=True, kw_only=True)
class DelayParams:
    """Acting on old data (not in the paper; foresight/core/latency.py). `steps` (batch only; a fleet's
    data is as old as the network makes it): robots sense the others and the obstacles as
    they were `steps` ago (own position current). `compensate` (batch and realtime fleet):
    traces evaluated at the present, neighbour poses carried forward by their last
    displacement rate (capped at one step per step); without, the newest sample is taken
    for the present. Data without age (lockstep, steps = 0): no effect."""

    steps: int = 0
    compensate: bool = True

    def __post_init__(self) -> None:
        _check(self.steps >= 0, "delay.steps", "must be >= 0")


@dataclass(frozen=True, kw_only=True)
class ObstacleParams:
    """Obstacles go straight, start random circular episodes, reflect off the boundary."""

    count: int = 3  # m
    speed_ratio: float = 1.5  # obstacle speed / robot speed (paper: 1.5, 3, 4.5)
    turn_rate: float = 0.01  # probability per step of starting a circular episode
    turn_radius_min: float = 2.0
    turn_radius_max: float = 6.0
    turn_steps_min: int = 10
    turn_steps_max: int = 60

    def __post_init__(self) -> None:
        _check(self.count >= 0, "obstacles.count", "must be >= 0")
        _check(self.speed_ratio > 0, "obstacles.speed_ratio", "must be > 0")
        _check(0 <= self.turn_rate <= 1, "obstacles.turn_rate", "must be in [0, 1]")
        _check(0 < self.turn_radius_min <= self.turn_radius_max, "obstacles.turn_radius_min",
               "need 0 < turn_radius_min <= turn_radius_max")
        _check(1 <= self.turn_steps_min <= self.turn_steps_max, "obstacles.turn_steps_min",
               "need 1 <= turn_steps_min <= turn_steps_max")


@dataclass(frozen=True, kw_only=True)
class SpawnParams:
    """Initial placement and the respawn of a collided robot at a corner far from obstacles."""

    corner_inset: float = 1.5  # respawn point: this far from the vertex towards the centre
    corner_jitter: float = 0.5  # uniform disk jitter so two respawns never coincide
    respawn_clearance: float = 8.0  # a corner qualifies if every obstacle is farther than this
    init_clearance: float = 2.0  # initial robots keep this distance from every obstacle

    def __post_init__(self) -> None:
        for k in ("corner_inset", "corner_jitter", "respawn_clearance", "init_clearance"):
            _check(getattr(self, k) >= 0, f"spawn.{k}", "must be >= 0")


@dataclass(frozen=True, kw_only=True)
class RunParams:
    """What to run: method, n robots, T steps, R runs, the base seed, how often V is sampled."""

    method: Method = "pred"
    robots: int = 80  # n
    steps: int = 5000  # T
    runs: int = 20  # R
    seed: int = 0
    metric_every: int = 5  # potential V sampled every this many steps
    # also sample the full-range V (every pair of robots: quadratic in n); V_sensed, over
    # the sensed pairs only, is always sampled and costs time linear in n
    full_potential: bool = True

    def __post_init__(self) -> None:
        _check(self.method in METHODS, "run.method", f"must be one of {METHODS}, got {self.method!r}")
        _check(self.robots >= 1, "run.robots", "must be >= 1")
        _check(self.steps >= 1, "run.steps", "must be >= 1")
        _check(self.runs >= 1, "run.runs", "must be >= 1")
        _check(self.seed >= 0, "run.seed", "must be >= 0")
        _check(self.metric_every >= 1, "run.metric_every", "must be >= 1")


@dataclass(frozen=True, kw_only=True)
class DensityParams:
    """Constant density (issue 11): with `robots` > 0 the arena and the obstacle count
    follow run.robots, so that robots and obstacles per area stay those of `robots` robots
    in an arena of circumradius `radius` with `obstacles` obstacles (the paper: 80, 18, 3):
    arena.radius = radius sqrt(n / robots), obstacles.count = round(obstacles n / robots)
    (halves up). Both are then derived, and setting them as well is an error."""

    robots: int = 0  # the reference swarm size; 0: off (arena.radius, obstacles.count as given)
    radius: float = 18.0
    obstacles: int = 3

    def __post_init__(self) -> None:
        _check(self.robots >= 0, "density.robots", "must be >= 0 (0: off)")
        _check(self.radius > 0, "density.radius", "must be > 0")
        _check(self.obstacles >= 0, "density.obstacles", "must be >= 0")

    def arena_radius(self, n: int) -> float:
        """The arena's circumradius for n robots."""
        return self.radius * math.sqrt(n / self.robots)

    def obstacle_count(self, n: int) -> int:
        """The obstacle count for n robots (rounded, halves up)."""
        return math.floor(self.obstacles * n / self.robots + 0.5)


@dataclass(frozen=True, kw_only=True)
class Config:
    """The whole configuration, frozen: one section per TOML table (arena, robot, potential,
    prediction, obstacles, spawn, safety, delay, run, density). The defaults are the
    calibrated paper set-up. `replace(run__robots=20)` copies with overrides (the command
    line's --set run.robots=20), `to_dict()` is the form written to config.json, and
    `load_config` reads a TOML file; a bad key or value raises ConfigError naming it."""

    arena: ArenaParams = field(default_factory=ArenaParams)
    robot: RobotParams = field(default_factory=RobotParams)
    potential: PotentialParams = field(default_factory=PotentialParams)
    prediction: PredictionParams = field(default_factory=PredictionParams)
    obstacles: ObstacleParams = field(default_factory=ObstacleParams)
    spawn: SpawnParams = field(default_factory=SpawnParams)
    safety: SafetyParams = field(default_factory=SafetyParams)
    delay: DelayParams = field(default_factory=DelayParams)
    run: RunParams = field(default_factory=RunParams)
    density: DensityParams = field(default_factory=DensityParams)

    def __post_init__(self) -> None:
        d, n = self.density, self.run.robots
        if d.robots:  # derived, so every copy (and every process given to_dict()) agrees
            if self.arena.radius != d.arena_radius(n):
                object.__setattr__(self, "arena", dataclasses.replace(self.arena, radius=d.arena_radius(n)))
            if self.obstacles.count != d.obstacle_count(n):
                object.__setattr__(self, "obstacles", dataclasses.replace(self.obstacles, count=d.obstacle_count(n)))

    @property
    def obstacle_speed(self) -> float:
        """Arena units per step: obstacles.speed_ratio x robot.step."""
        return self.obstacles.speed_ratio * self.robot.step

    def replace(self, **dotted: Any) -> Config:
        """Copy with overrides given as ``section__key=value`` or a mapping of dotted keys."""
        return apply_overrides(self, {k.replace("__", "."): v for k, v in dotted.items()})

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """{section: {key: value}}: config.json's form, and the join reply's `config`."""
        return dataclasses.asdict(self)


def config_from_mapping(data: dict[str, Any], source: str = "<mapping>",
                        base: Config | None = None) -> Config:
    """Build a Config from a nested mapping ({section: {key: value}}: a TOML file's tables,
    `Config.to_dict()`) over `base` (default: the calibrated defaults); every unknown section
    or key is an error (config_io.replace_sections). What [density] derives must not be
    given as well, unless it agrees."""
    cfg = replace_sections(base or Config(), data, source)
    if cfg.density.robots:
        for sname, key, alt in (("arena", "radius", "density.radius"), ("obstacles", "count", "density.obstacles")):
            given = data.get(sname, {}).get(key)
            if given is not None and given != getattr(getattr(cfg, sname), key):
                raise ConfigError(f"{sname}.{key} in {source}: derived from [density] when density.robots > 0 "
                                  f"({getattr(getattr(cfg, sname), key):g} for {cfg.run.robots} robots); "
                                  f"set {alt} instead, or density.robots = 0")
    return cfg


def apply_overrides(cfg: Config, dotted: dict[str, Any], source: str = "overrides") -> Config:
    """`cfg` with {"section.key": value} overrides, checked as a file's values are."""
    return config_from_mapping(nest_dotted(dotted, source), source, base=cfg)


def load_config(path: str | Path | None = None, **overrides: Any) -> Config:
    """Load a TOML config (missing keys keep their defaults); unknown keys raise ConfigError."""
    cfg = Config()
    if path is not None:
        cfg = config_from_mapping(read_toml(path), str(path))
    if overrides:
        cfg = cfg.replace(**overrides)
    return cfg

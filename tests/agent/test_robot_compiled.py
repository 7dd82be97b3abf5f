"""The compiled decision (foresight.core.onestep) equals the generic one bit for bit.

Two twins of each robot, one compiled and one not, fed the same random scenes for many
ticks (robots crowding it, obstacles crossing, records going stale, walls): every position
must be equal (==, not close), on the lockstep path (step_flat) and the realtime one
(observe / decide), for each parameter the compiled law reads."""

import numpy as np
import pytest

from agent.robot import Robot
from foresight.core.params import Config

_CASES = {
    "pred": {},
    "naive": {"run__method": "naive"},
    "pred spacing 2": {"prediction__record_spacing": 2},
    "pred spacing 3 age 1": {"prediction__record_spacing": 3, "prediction__record_max_age": 1.0},
    "pred exp": {"prediction__scaling": "exp"},
    "pred h 1.5": {"potential__h": 1.5},
    "naive h 1.5 saturate": {"run__method": "naive", "potential__h": 1.5, "robot__speed_mode": "saturate"},
    "pred hexagon": {"arena__sides": 6, "arena__radius": 9.0},
    "pred weights": {"potential__h": 1.5, "potential__w_robot": 0.7, "potential__w_obstacle": 1.3, "potential__w_boundary": 0.3},
}


def _cfg(case: str) -> Config:
    return Config().replace(**{"run__method": "pred", **_CASES[case]})


def _scene(rng: np.random.Generator, t: int, me: np.ndarray, m: int):
    """Robots around `me` (some within range, some beyond, one on top of it), obstacles
    that come and go (ids with gaps), as flat lists."""
    k = int(rng.integers(0, 12))
    ids = rng.permutation(40)[:k].tolist()
    xy = (me + rng.normal(0.0, 5.0, (k, 2))).ravel().tolist()
    if k and rng.random() < 0.1:
        xy[0:2] = me.tolist()  # coincident: skipped
    oids = [j for j in range(m + 1) if rng.random() < 0.7]  # id m is out of range: ignored
    oxy = []
    for j in oids:
        c = 6.0 * np.array([np.cos(0.05 * t + j), np.sin(0.07 * t + 2 * j)])
        oxy += (c + rng.normal(0.0, 0.05, 2)).tolist()
    return ids, xy, oids, oxy


@pytest.mark.parametrize("case", sorted(_CASES))
def test_lockstep_step_is_bit_identical(case):
    cfg = _cfg(case)
    rng = np.random.default_rng(7)
    m = 3
    fast, slow = (Robot(5, [0.5, -0.3], cfg, m, compiled=c) for c in (True, False))
    assert fast.compiled and not slow.compiled
    for t in range(400):
        if t % 37 == 20:  # at a wall or beyond it, so project_inside acts
            edge = cfg.arena.radius * float(rng.choice([0.97, 0.999, 1.0, 1.01, 1.05]))
            angle = float(rng.uniform(0.0, 2 * np.pi))
            for r in (fast, slow):
                r.place([edge * np.cos(angle), edge * np.sin(angle)])
        if t == 211:
            for r in (fast, slow):
                r.respawn([1.0, 2.0])
        scene = _scene(rng, t if t % 50 < 40 else t + 1000, fast.pos, m)  # gaps: stale records
        a, b = fast.step_flat(t, *scene), slow.step_flat(t, *scene)
        assert np.array_equal(a, b), (t, a, b)
        assert fast.last_sensed == slow.last_sensed


@pytest.mark.parametrize("case", ["pred", "naive", "pred spacing 2"])
@pytest.mark.parametrize("compensate", [True, False])
def test_realtime_decide_is_bit_identical(case, compensate):
    cfg = _cfg(case).replace(delay__compensate=compensate)
    rng = np.random.default_rng(11)
    m = 2
    fast, slow = (Robot(1, [0.0, 0.0], cfg, m, compiled=c) for c in (True, False))
    now = 0.0
    for _ in range(300):
        now += float(rng.uniform(0.3, 1.7))  # irregular clock
        if rng.random() < 0.8:
            obs = 5.0 * np.array([[np.cos(0.04 * now), np.sin(0.04 * now)], [np.sin(0.03 * now), 2.0]])
            present = rng.random(m) < 0.8
            t_obs = now - float(rng.uniform(0.0, 2.0))
            for r in (fast, slow):
                r.observe(t_obs, obs, present)
        k = int(rng.integers(0, 6))
        ids = sorted(rng.permutation(20)[:k].tolist())
        nbr = fast.pos + rng.normal(0.0, 6.0, (k, 2))
        a, b = fast.decide(now, ids, nbr), slow.decide(now, ids, nbr)
        assert np.array_equal(a, b), (now, a, b)
        assert fast.last_sensed == slow.last_sensed


def test_voro_and_safe_keep_the_generic_path():
    for method in ("voro", "safe"):
        assert not Robot(0, [0.0, 0.0], Config().replace(run__method=method), 1).compiled

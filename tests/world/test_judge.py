"""The move judge: every move an honest robot makes passes, lies do not."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from foresight.core.control import displacement
from foresight.core.geometry import make_arena
from foresight.core.params import Config
from world.judge import judge_move

CFG = Config()
ARENA = make_arena(CFG.arena)
STEP = CFG.robot.step
R = float(np.max(np.linalg.norm(ARENA.vertices, axis=-1)))

coord = st.floats(-R, R, allow_nan=False)
angle = st.floats(0.0, 2 * math.pi)
length = st.floats(0.0, 1e6, allow_nan=False)


@settings(max_examples=400, deadline=None)
@given(coord, coord, angle, length, st.sampled_from(["naive", "voro"]))
def test_an_honest_move_always_passes(x, y, a, v, method):
    # the agent's and the batch's move: project_inside(p + displacement(v)), from a pose inside
    last = ARENA.project_inside(np.array([x, y]))
    new = ARENA.project_inside(last + displacement(np.array([v * math.cos(a), v * math.sin(a)]), CFG, method))
    assert judge_move(last, new, STEP, ARENA) is None


@settings(max_examples=200, deadline=None)
@given(coord, coord, angle, st.floats(1.001, 1e6))
def test_a_longer_jump_is_too_far(x, y, a, k):
    last = ARENA.project_inside(np.array([x, y]), margin=0.5 * R)
    new = last + k * STEP * np.array([math.cos(a), math.sin(a)])
    assert judge_move(last, new, STEP, ARENA) in ("too far", "outside the arena")
    assert judge_move(last, last + np.array([0.999 * STEP, 0.0]), STEP, ARENA) is None


def test_lies_are_named():
    last = np.zeros(2)
    assert judge_move(last, [1e300, 1e300], STEP, ARENA) == "outside the arena"
    assert judge_move(last, [100.0, 100.0], STEP, ARENA) == "outside the arena"
    assert judge_move(last, [math.nan, 0.0], STEP, ARENA) == "not finite"
    assert judge_move(last, [math.inf, 0.0], STEP, ARENA) == "not finite"
    assert judge_move(last, [3 * STEP, 0.0], STEP, ARENA) == "too far"
    assert judge_move(last, [3 * STEP, 0.0], STEP, ARENA, steps=3) is None  # realtime: three periods
    assert judge_move(last, [0.0, 0.0], STEP, ARENA) is None  # staying is a move


any_float = st.floats(allow_nan=True, allow_infinity=True)


@settings(max_examples=2000, deadline=None)
@given(coord, coord, st.one_of(any_float, coord), st.one_of(any_float, coord), st.integers(1, 4))
def test_the_float_path_and_the_array_path_give_the_same_verdict(lx, ly, x, y, steps):
    # a pose as the wire gives it (a list of two floats) takes the float path; the same as
    # an array takes numpy's: every verdict must be the same, on the edges, NaN and inf too
    last = np.array([lx, ly])
    near = [lx + (x % 1.0 if math.isfinite(x) else x), ly + (y % 1.0 if math.isfinite(y) else y)]
    for new in ([x, y], near, [R * math.cos(x) if math.isfinite(x) else x, R * math.sin(x) if math.isfinite(x) else y]):
        with np.errstate(over="ignore", invalid="ignore"):  # numpy's path says so for 1e308
            slow = judge_move(last, np.array(new), STEP, ARENA, steps)
        assert judge_move(last, new, STEP, ARENA, steps) == slow, new

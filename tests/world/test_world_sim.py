"""World logic without a network: seeds, joins, and lockstep == batch simulator in-process."""

import numpy as np
import pytest

from agent.robot import Robot
from foresight import wire
from foresight.core.params import Config
from orchestrator.sim.batch import simulate
from world.sim import WorldSim

# A collision radius and obstacle speed that make a few collisions (and so respawns) happen.
CFG = Config().replace(run__runs=1, run__robots=20, obstacles__count=2, run__steps=300, run__seed=2,
                       robot__step=0.44, robot__collision_radius=1.0, obstacles__speed_ratio=3.0)


def test_joins_hand_out_initial_ids_then_new_ones():
    w = WorldSim(CFG.replace(run__robots=3))
    assert w.join(2)[0] == 2
    with pytest.raises(ValueError, match="taken"):
        w.join(2)
    ids = [w.join()[0], w.join()[0]]
    assert ids == [0, 1]
    for i in range(3):
        assert w.activate(i)
    np.testing.assert_array_equal(w.pos[1], w.initial[1])
    w.start()
    rid, p = w.join()
    assert rid == 3 and make_inside(w, p)
    assert w.remove(0) and not w.remove(0)
    assert sorted(w.pos) == [1, 2]
    with pytest.raises(ValueError, match="not available"):
        w.join(0)  # initial ids are handed out before the start only


def make_inside(w, p):
    return bool(w.arena.inside(p))


def _lockstep_in_process(cfg, cell_filter):
    """World + robots driven by direct calls (a perfect bus), optionally delivering each robot
    only the poses and obstacles of its 3x3 cell block, as the agents receive them."""
    w = WorldSim(cfg)
    size = cfg.robot.sensing_range * (1 + 1e-6)
    robots = {}
    for _ in range(cfg.run.robots):
        rid, p = w.join()
        w.activate(rid)
        robots[rid] = Robot(rid, p, cfg, cfg.obstacles.count)
    w.start()
    frames, events = [w.positions()], []
    for t in range(cfg.run.steps):
        obs = {j: w.obstacle_pos[j].copy() for j in range(w.m)}
        moves = {}
        for rid, r in robots.items():
            np.testing.assert_array_equal(r.pos, w.pos[rid])  # the robot's belief is the world's
            block = set(wire.cells_around(wire.cell_of(r.pos, size)))
            near = lambda p, b=block: not cell_filter or wire.cell_of(p, size) in b  # noqa: E731
            moves[rid] = r.step(t, {k: p for k, p in w.pos.items() if near(p)},
                                {j: p for j, p in obs.items() if near(p)}).copy()
        for h in w.advance(moves):
            robots[h.robot].respawn(h.respawn)
            events.append((h.tick, h.robot, h.obstacle))
        frames.append(w.positions())
    return np.stack(frames), events, w


@pytest.mark.parametrize("method", ["naive", "pred", "voro"])
def test_in_process_lockstep_equals_batch_bit_for_bit(method):
    cfg = CFG.replace(run__method=method)
    traj = []
    res = simulate(cfg, trajectory_hook=lambda t, p, o: traj.append(p[0].copy()))
    assert len(res.events) > 0, "the configuration must exercise respawns"
    ours, events, w = _lockstep_in_process(cfg, cell_filter=True)
    np.testing.assert_array_equal(ours, np.stack(traj))
    assert events == [tuple(e[1:]) for e in res.events.tolist()]
    # the potential samples agree too (same kernel on the same shapes)
    np.testing.assert_allclose([v for _, v in w.potential], res.potential["V"][0], rtol=1e-12)


def test_a_robot_that_does_not_move_stays_and_others_go_on():
    cfg = CFG.replace(run__robots=4, run__method="naive")
    w = WorldSim(cfg)
    for _ in range(4):
        w.activate(w.join()[0])
    w.start()
    before = {k: v.copy() for k, v in w.pos.items()}
    w.advance({0: before[0] + 0.1})
    np.testing.assert_array_equal(w.pos[1], before[1])
    assert w.t == 1


def test_the_realtime_judge_of_many_robots_is_the_judge_of_each():
    """One array pass for k robots gives the hits, nearest obstacles and respawns (drawn in
    the order of rids) that judging them one at a time does."""
    cfg = Config().replace(run__robots=40, obstacles__count=4, robot__collision_radius=6.0)
    many, one = WorldSim(cfg), WorldSim(cfg)
    before, after = many.obstacle_pos.copy(), many.obstacle_pos + 0.3
    rng = np.random.default_rng(5)
    rids = sorted(rng.choice(100, 40, replace=False).tolist())
    a = np.asarray(many.initial, dtype=float)
    b = a + rng.normal(0.0, 0.5, a.shape)
    hits = many.judge(rids, a, b, before, after)
    each = [h for k, rid in enumerate(rids) for h in one.judge([rid], a[k:k + 1], b[k:k + 1], before, after)]
    assert hits == each and len(hits) > 2
    assert {r: p.tolist() for r, p in many.pos.items()} == {r: p.tolist() for r, p in one.pos.items()}


def test_realtime_judge_of_many_robots_is_the_per_robot_judge():
    """`WorldSim.judge` takes every robot of a period at once (cell lists); each robot's
    verdict, nearest obstacle and respawn order are those of the all-pairs swept test."""
    from foresight.core.metrics import swept_min_distance
    from foresight.core.spawn import respawn_point

    cfg = CFG.replace(run__robots=60, obstacles__count=12, robot__collision_radius=2.0)
    w = WorldSim(cfg)
    for _ in range(60):
        w.activate(w.join()[0])
    w.start()
    g = np.random.default_rng(4)
    rids = sorted(w.pos)[::2]  # not every robot moves in a period
    a = np.array([w.pos[r] for r in rids])
    b = w.arena.project_inside(a + g.uniform(-0.44, 0.44, a.shape))
    resp = np.random.default_rng(np.random.SeedSequence(0))
    w.rng["respawn"] = np.random.default_rng(np.random.SeedSequence(0))
    before, after = w.step_obstacles()
    hits = w.judge(rids, a, b, before, after)
    want = []
    for k, rid in enumerate(rids):
        dmin = swept_min_distance(a[k][None], b[k][None], before, after)
        if (dmin < cfg.robot.collision_radius).any():
            p = respawn_point(resp, w.arena, after, cfg.spawn)
            want.append((rid, int(np.argmin(dmin)), tuple(p)))
    assert want, "the configuration must make collisions happen"
    assert [(h.robot, h.obstacle, h.respawn) for h in hits] == want
    for rid, _, p in want:
        np.testing.assert_array_equal(w.pos[rid], p)

"""The live fleet view's assembler (orchestrator/view/fleet_view.py), node logic only: cell states,
ticks and collision events as the world puts them (real wire encoding), a fake bus ring,
an observer that keeps what it is shown."""

import numpy as np
import pytest

from foresight import wire
from foresight.bus import Sample
from foresight.core.params import Config
from orchestrator.view.fleet_view import FleetView
from orchestrator.view.replay import PredictionTracker
from tests.fakes import FakeBus

RUN = "r1"
# sensing range 8; cells of size 10 in these tests (any size works: the view never assumes one)
CFG = Config().replace(run__robots=3, obstacles__count=2, run__method="pred", run__runs=1, run__steps=50)


def cell(t, cx, cy, robots=(), obstacles=(), *, key=None, **override):
    """A `cell` sample; robots / obstacles: [(id, x, y)] ascending."""
    fields = dict(t=t, cx=cx, cy=cy, robots=[r[0] for r in robots], robot_xy=[v for r in robots for v in r[1:]],
                  obstacles=[o[0] for o in obstacles], obstacle_xy=[v for o in obstacles for v in o[1:]])
    fields.update(override)
    return Sample(key or wire.cell_key(RUN, (cx, cy)), wire.encode("cell", seq=1, time=0.0, **fields))


def tick(t, cells, respawns=(), end=False):
    """The decoded `tick` the monitor hands over; cells: [(cx, cy, robot ids, obstacle ids)]."""
    return wire.decode("tick", wire.encode("tick", seq=1, time=0.0, t=t, end=end,
                                           cells=[[cx, cy, list(r), list(o)] for cx, cy, r, o in cells],
                                           respawns=[list(r) for r in respawns]))


def collision(t, robot, obstacle):
    return wire.decode("collision", wire.encode("collision", seq=1, time=0.0, tick=t, robot=robot,
                                                obstacle=obstacle, pos=[0.0, 0.0]))


class Shown:
    """The observer: a copy of every state (a StepState is valid during the call only)."""

    def __init__(self):
        self.states = []

    def __call__(self, step, st):
        self.states.append({"step": step, "robots": st.robots[0].copy(), "obstacles": st.obstacles[0].copy(),
                            "collisions": st.collisions.tolist(), "respawned": st.respawned.tolist(),
                            "potential": None if st.potential is None else st.potential.copy(),
                            "predictions": st.predictions})

    @property
    def steps(self):
        return [s["step"] for s in self.states]


@pytest.fixture
def view():
    shown = Shown()
    v = FleetView(CFG, shown, RUN)
    bus = FakeBus()
    v.attach(bus)
    v.shown, v.bus = shown, bus
    return v


def deliver(view, *samples):
    """As the router would: into the ring whose key expression (cell/**) matches them."""
    view.bus.rings[wire.cell_all(RUN)].queued.extend(samples)


def test_it_subscribes_to_every_cell_state_in_a_ring(view):
    assert view.bus.subs("ring") == [wire.cell_all(RUN)]


def test_a_tick_is_shown_once_all_its_cells_came(view):
    # robots 0, 1 in cell (0, 0) with obstacle 0; robot 2 and obstacle 1 in cell (3, 3)
    deliver(view, cell(0, 0, 0, [(0, 1.0, 1.0), (1, 2.0, 5.0)], [(0, 4.0, 4.0)]))
    view.on_tick(tick(0, [(0, 0, [0, 1], [0]), (3, 3, [2], [1])]))
    view.flush()
    assert view.shown.states == []  # cell (3, 3) is still due
    deliver(view, cell(0, 3, 3, [(2, 33.0, 34.0)], [(1, 35.0, 35.0)]))  # late, but before tick 1
    view.flush()
    (st,) = view.shown.states
    np.testing.assert_array_equal(st["robots"], [[1.0, 1.0], [2.0, 5.0], [33.0, 34.0]])
    np.testing.assert_array_equal(st["obstacles"], [[4.0, 4.0], [35.0, 35.0]])
    # every robot within the sensing range (8) of an obstacle has a trace of it, no other
    assert st["predictions"].index.tolist() == [[0, 0, 0], [0, 1, 0], [0, 2, 1]]
    assert view.report()["incomplete"] == 0 and view.frames == 1


def test_a_missing_cell_is_assembled_without_it_when_the_next_tick_comes(view):
    deliver(view, cell(0, 0, 0, [(0, 1.0, 1.0), (1, 2.0, 5.0)], [(0, 4.0, 4.0)]))
    view.on_tick(tick(0, [(0, 0, [0, 1], [0]), (3, 3, [2], [1])]))  # (3, 3) never comes
    view.flush()
    assert view.shown.states == []
    deliver(view, cell(1, 0, 0, [(0, 1.5, 1.0)], [(0, 4.5, 4.0)]), cell(1, 3, 3, [(1, 31.0, 31.0), (2, 33.0, 34.0)],
                                                                        [(1, 35.0, 35.0)]))
    view.on_tick(tick(1, [(0, 0, [0], [0]), (3, 3, [1, 2], [1])]))
    # tick 0 is assembled without (3, 3) when tick 1 comes; tick 1, complete at once, replaces
    # it before the launcher is idle again
    view.flush()
    assert view.shown.steps == [1]
    rep = view.report()
    assert rep["incomplete"] == 1 and rep["dropped"] == 1 and rep["missed"] == 0
    # and the end of the run assembles an incomplete last tick and shows it
    deliver(view, cell(2, 0, 0, [(0, 2.0, 1.0)], [(0, 5.0, 4.0)]))
    view.on_tick(tick(2, [(0, 0, [0], [0]), (3, 3, [1, 2], [1])]))
    view.on_tick(tick(3, [], end=True))
    view.finish()
    last = view.shown.states[-1]
    assert last["step"] == 2 and view.report()["incomplete"] == 2
    np.testing.assert_array_equal(last["robots"][0], [2.0, 1.0])
    assert np.isnan(last["robots"][1:]).all()  # their cell did not come: not known, not drawn
    np.testing.assert_array_equal(last["obstacles"][1], [35.0, 35.0])  # drawn where last seen
    assert 2 not in last["predictions"].index[:, 1]  # an unknown robot senses nothing


def test_v_is_sampled_like_the_world_does_and_only_from_complete_ticks(view):
    deliver(view, cell(0, 0, 0, [(0, 1.0, 1.0), (1, 2.0, 5.0)], [(0, 4.0, 4.0)]),
            cell(0, 3, 3, [(2, 33.0, 34.0)], [(1, 35.0, 35.0)]))
    view.on_tick(tick(0, [(0, 0, [0, 1], [0]), (3, 3, [2], [1])]))
    view.flush()
    from foresight.core.geometry import make_arena
    from foresight.core.metrics import potential_terms

    v = potential_terms(np.array([[[1.0, 1.0], [2.0, 5.0], [33.0, 34.0]]]), np.array([[[4.0, 4.0], [35.0, 35.0]]]),
                        make_arena(CFG.arena), CFG.potential, CFG.robot.sensing_range)["V"]
    np.testing.assert_array_equal(view.shown.states[0]["potential"], v)
    for t in range(1, 6):  # tick 5 is the next sample, but its cell (3, 3) never comes
        deliver(view, cell(t, 0, 0, [(0, 1.0, 1.0), (1, 2.0, 5.0)], [(0, 4.0, 4.0)]),
                *([cell(t, 3, 3, [(2, 33.0, 34.0)], [(1, 35.0, 35.0)])] if t < 5 else []))
        view.on_tick(tick(t, [(0, 0, [0, 1], [0]), (3, 3, [2], [1])]))
        view.flush()
    view.finish()
    assert [s["potential"] is not None for s in view.shown.states] == [True, False, False, False, False, False]


def test_malformed_messages_are_counted_and_dropped(view):
    good = cell(0, 0, 0, [(0, 1.0, 1.0)], [(0, 4.0, 4.0), (1, 6.0, 6.0)])
    deliver(view,
            Sample(wire.cell_key(RUN, (0, 0)), b"\xc1 not msgpack"),
            cell(0, 1, 0, [(1, 11.0, 1.0)], key=wire.cell_key(RUN, (5, 5))),  # payload's cell is not the key's
            cell(0, 2, 0, [(CFG.run.robots + 10_000, 21.0, 1.0)]),  # a robot id no fleet of 3 hands out
            cell(0, 2, 0, [], [(7, 21.0, 1.0)]),  # obstacle 7 of 2
            good)
    deliver(view, Sample(f"swarm/{RUN}/cell/x/0", b""))  # a key that does not parse
    view.on_collision(collision(0, 0, 9))  # obstacle 9 of 2
    view.on_tick(tick(0, [(0, 0, [0], [0, 1])]))
    view.flush()
    assert view.report()["malformed"] == 6
    (st,) = view.shown.states  # the good cell still makes its tick
    np.testing.assert_array_equal(st["robots"][0], [1.0, 1.0])
    assert st["collisions"] == []


def test_duplicates_and_stale_cells_are_dropped(view):
    deliver(view, cell(0, 0, 0, [(0, 1.0, 1.0)], [(0, 4.0, 4.0), (1, 6.0, 6.0)]),
            cell(0, 0, 0, [(0, 9.0, 9.0)], [(0, 9.0, 9.0), (1, 9.0, 9.0)]))  # the first one counts
    view.on_tick(tick(0, [(0, 0, [0], [0, 1])]))
    view.flush()
    deliver(view, cell(0, 0, 0, [(0, 9.0, 9.0)], [(0, 9.0, 9.0), (1, 9.0, 9.0)]))  # tick 0 is done
    view.flush()
    rep = view.report()
    assert rep["duplicate"] == 1 and rep["stale"] == 1
    np.testing.assert_array_equal(view.shown.states[0]["robots"][0], [1.0, 1.0])


def _run_ticks(view, ticks, hits=None):
    """ticks: [(robot positions by id, obstacle positions by id)], one cell (0, 0) holding all."""
    for t, (rob, obs) in enumerate(ticks):
        for r, o in (hits or {}).get(t, ()):
            view.on_collision(collision(t, r, o))
        deliver(view, cell(t, 0, 0, [(i, *p) for i, p in sorted(rob.items())], [(j, *p) for j, p in sorted(obs.items())]))
        respawns = [(r, *rob[r]) for r, _ in (hits or {}).get(t, ())]
        view.on_tick(tick(t, [(0, 0, sorted(rob), sorted(obs))], respawns))


def test_frames_the_launcher_cannot_show_in_time_are_dropped_but_never_collisions(view):
    moves = [({0: (1.0 + t, 1.0), 1: (2.0, 2.0), 2: (3.0, 3.0)}, {0: (5.0, 5.0), 1: (30.0, 30.0)}) for t in range(6)]
    _run_ticks(view, moves, hits={2: [(1, 0)]})  # no flush in between: the launcher is behind
    view.flush()
    assert view.shown.steps == [2, 5]  # the newest, and the one with a collision
    assert view.shown.states[0]["collisions"] == [[0, 1, 0]] and view.shown.states[0]["respawned"] == [[0, 1]]
    assert view.report()["dropped"] == 4 and view.frames == 2


def test_a_respawn_resets_the_robots_records(view):
    # robots 0 and 1 both watch obstacle 0 move along x; robot 0 is hit at tick 4 and
    # respawns next to it: its new life has one record, robot 1 keeps its history
    obs = [{0: (4.0 + t, 4.0), 1: (40.0, 40.0)} for t in range(5)]
    rob = [{0: (2.0, 2.0), 1: (3.0, 6.0), 2: (40.0, 2.0)} for _ in range(5)]
    rob[4] = {**rob[4], 0: (6.0, 1.0)}
    _run_ticks(view, list(zip(rob, obs, strict=True)), hits={4: [(0, 0)]})
    view.flush()
    st = view.shown.states[-1]
    assert st["step"] == 4 and st["respawned"] == [[0, 0]] and st["collisions"] == [[0, 0, 0]]
    pred = st["predictions"]
    rows = {(r, o): k for k, (_, r, o) in enumerate(pred.index.tolist())}
    fresh = PredictionTracker(CFG, 3)  # a robot that saw nothing before tick 4
    fresh.update(4, np.array([[rob[4][i] for i in range(3)]]), np.array([[obs[4][j] for j in range(2)]]))
    ref = fresh.predictions()
    k0, r0 = rows[(0, 0)], [tuple(i) for i in ref.index.tolist()].index((0, 0, 0))
    for name in ("c0", "c1", "c2"):
        np.testing.assert_array_equal(getattr(pred, name)[k0], getattr(ref, name)[r0])
    np.testing.assert_array_equal(pred.c1[k0], [0.0, 0.0])  # one record: a static trace
    np.testing.assert_allclose(pred.c1[rows[(1, 0)]], [1.0, 0.0], atol=1e-9)  # robot 1 still sees it move


def test_robots_joining_later_widen_the_view(view):
    deliver(view, cell(0, 0, 0, [(0, 1.0, 1.0), (5, 2.0, 2.0)], [(0, 4.0, 4.0), (1, 6.0, 6.0)]))
    view.on_tick(tick(0, [(0, 0, [0, 5], [0, 1])]))
    view.flush()
    (st,) = view.shown.states
    assert st["robots"].shape == (6, 2)
    assert np.isnan(st["robots"][[1, 2, 3, 4]]).all()  # robots 1-4 are in no cell: not known
    assert {r for _, r, _ in st["predictions"].index.tolist()} == {0, 5}


def test_ticks_that_never_came_are_counted(view):
    for t in (0, 3):
        deliver(view, cell(t, 0, 0, [(0, 1.0, 1.0)], [(0, 4.0, 4.0), (1, 6.0, 6.0)]))
        view.on_tick(tick(t, [(0, 0, [0], [0, 1])]))
        view.flush()
    assert view.shown.steps == [0, 3] and view.report()["missed"] == 2


def test_live_is_refused_for_the_realtime_clock_before_anything_starts(tmp_path, capsys):
    from foresight.core.nodeopts import WorldOptions
    from orchestrator.cli import main
    from orchestrator.fleet.launch import LaunchError, LaunchOptions, launch

    code = main(["launch", "-n", "2", "-m", "1", "--steps", "5", "--mode", "realtime", "--live", "--port", "0",
                 "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2 and "--mode lockstep" in err and "live view on" not in err
    assert list(tmp_path.iterdir()) == []  # no run directory: nothing was started
    with pytest.raises(LaunchError, match="lockstep"):
        launch(CFG, LaunchOptions(world=WorldOptions(clock="realtime"), out_root=tmp_path, live=lambda step, state: None))
    assert list(tmp_path.iterdir()) == []

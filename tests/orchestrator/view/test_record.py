"""The observer hook and the MCAP recordings, read back with `mcap` and checked against the run."""

import itertools
import json

import numpy as np
import pytest
from mcap.decoder import DecoderFactory as McapDecoderFactory
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from foresight.core.params import Config
from foresight.core.prediction import horizon
from foresight.core.scene import DT, StepState, sample_traces
from orchestrator.sim.batch import simulate
from orchestrator.view.record import McapRecorder
from orchestrator.view.render import load

# a big collision radius makes collisions (and respawns) certain in a short run
SMALL = Config().replace(run__robots=12, obstacles__count=2, run__steps=50, run__runs=2, run__seed=0,
                         run__method="pred", robot__collision_radius=2.0, obstacles__speed_ratio=3.0,
                         run__metric_every=5)


def _observed(cfg):
    states = []
    res = simulate(cfg, observer=lambda k, s: states.append((k, s)))
    return res, states


@pytest.fixture(scope="module")
def observed():
    return _observed(SMALL)


@pytest.mark.parametrize("method", ["pred", "naive", "voro"])
def test_observing_never_changes_the_result(method):
    cfg = SMALL.replace(run__method=method, run__steps=30)
    plain = simulate(cfg)
    seen = simulate(cfg, observer=lambda k, s: None)
    np.testing.assert_array_equal(plain.events, seen.events)
    np.testing.assert_array_equal(plain.final_positions, seen.final_positions)
    for k in plain.potential:
        np.testing.assert_array_equal(plain.potential[k], seen.potential[k])


def test_observer_sees_every_step_in_order_with_the_runs_events(observed):
    res, states = observed
    T = SMALL.run.steps
    assert [k for k, _ in states] == list(range(T + 1))
    assert all(s.step == k for k, s in states)
    assert len(res.events) > 0
    rows = [(int(s.run_ids[r]), k, i, j) for k, s in states for r, i, j in s.collisions]
    np.testing.assert_array_equal(np.array(rows).reshape(-1, 4), res.events)
    for k, s in states:
        np.testing.assert_array_equal(s.respawned, s.collisions[:, :2])
        assert (s.potential is not None) == (k % SMALL.run.metric_every == 0)
        if s.potential is not None:
            np.testing.assert_array_equal(s.potential, res.potential["V"][:, k // SMALL.run.metric_every])
        assert not s.robots.flags.writeable
    np.testing.assert_array_equal(states[-1][1].robots, res.final_positions)


def test_observer_positions_equal_the_trajectory_hook():
    cfg = SMALL.replace(run__steps=20)
    hooked, seen = [], []
    simulate(cfg, trajectory_hook=lambda t, p, o: hooked.append((p.copy(), o.copy())),
             observer=lambda k, s: seen.append((s.robots.copy(), s.obstacles.copy())))
    for (p, o), (sp, so) in zip(hooked, seen, strict=True):
        np.testing.assert_array_equal(p, sp)
        np.testing.assert_array_equal(o, so)


def test_predictions_cover_exactly_the_sensed_pairs_and_start_at_the_obstacle(observed):
    _, states = observed
    rng2 = SMALL.robot.sensing_range**2
    for _, s in states[:-1]:
        p = s.predictions
        d2 = np.sum((s.robots[:, :, None] - s.obstacles[:, None]) ** 2, axis=-1)  # (R, n, m)
        np.testing.assert_array_equal(np.sort(np.ravel_multi_index(p.index.T, d2.shape)),
                                      np.flatnonzero(d2 <= rng2))
        # p(0) is the newest record, the obstacle where it is now (Newton form at t0 = 0)
        np.testing.assert_array_equal(p.c0, s.obstacles[p.index[:, 0], p.index[:, 2]])
        d = np.linalg.norm(s.robots[p.index[:, 0], p.index[:, 1]] - p.c0, axis=-1)
        vhat = np.linalg.norm(p.c1, axis=-1)
        with np.errstate(divide="ignore"):
            np.testing.assert_array_equal(p.tau, horizon(SMALL.prediction, SMALL.prediction.eta * d / vhat))
    assert states[-1][1].predictions is None  # no decision at the last step
    assert all(s.predictions is None for _, s in _observed(SMALL.replace(run__method="naive", run__steps=5))[1])


def test_the_parabola_predicts_the_next_obstacle_position(observed):
    # obstacles mostly go straight: the quadratic through three timed records is exact there
    _, states = observed
    errs = []
    for (_, s), (_, nxt) in itertools.pairwise(states):
        p = s.predictions
        full = np.linalg.norm(p.c1, axis=-1) > 0  # three or two records, not a static fallback
        pred1 = (p.c0 + p.c1 + p.c2)[full]
        errs.append(np.linalg.norm(pred1 - nxt.obstacles[p.index[full, 0], p.index[full, 2]], axis=-1))
    assert np.median(np.concatenate(errs)) < 1e-9


class _Json(McapDecoderFactory):
    def decoder_for(self, message_encoding, schema):
        return json.loads if message_encoding == "json" else None


def _messages(path):
    """(summary, metadata, [(topic, log_time, decoded)]) of a recording, read with `mcap`."""
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory(), _Json()])
        summary = reader.get_summary()
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        msgs = [(ch.topic, m.log_time, dec) for _, ch, m, dec in reader.iter_decoded_messages()]
    return summary, meta, msgs


@pytest.fixture(scope="module")
def recording(tmp_path_factory, observed):
    res, states = observed
    path = tmp_path_factory.mktemp("rec") / "run.mcap"
    with McapRecorder(path, SMALL, run=1) as rec:
        for k, s in states:
            rec(k, s)
    return path, res, states


def test_recording_holds_every_channel_with_foxglove_schemas(recording):
    path, _, _ = recording
    summary, meta, msgs = _messages(path)
    schemas = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
    assert schemas == {"/arena": "foxglove.SceneUpdate", "/robots": "foxglove.SceneUpdate",
                       "/obstacles": "foxglove.SceneUpdate", "/predictions": "foxglove.SceneUpdate",
                       "/collisions": "foxglove.SceneUpdate", "/log": "foxglove.Log",
                       "/events": "foresight.Event", "/metrics": "foresight.Metrics"}
    cfg = json.loads(meta["foresight"]["config"])
    assert cfg["run"]["robots"] == 12 and float(meta["foresight"]["dt"]) == DT
    assert all(t % round(DT * 1e9) == 0 for _, t, _ in msgs)  # log time = step * DT


def test_recording_frames_equal_what_the_observer_saw(recording):
    path, _, states = recording
    _, _, msgs = _messages(path)
    by_topic = {}
    for topic, t, dec in msgs:
        by_topic.setdefault(topic, []).append((round(t / (DT * 1e9)), dec))
    assert [k for k, _ in by_topic["/robots"]] == list(range(SMALL.run.steps + 1))
    for (_, msg), (_, s) in zip(by_topic["/robots"], states, strict=True):
        (ent,) = msg.entities
        xy = np.array([(sp.pose.position.x, sp.pose.position.y) for sp in ent.spheres])
        np.testing.assert_array_equal(xy, s.robots[1].astype(np.float32))  # run index 1, float32
    for (_, msg), (_, s) in zip(by_topic["/obstacles"], states, strict=True):
        xy = np.array([(sp.pose.position.x, sp.pose.position.y) for sp in msg.entities[0].spheres])
        assert xy.shape == (SMALL.obstacles.count, 2)
        np.testing.assert_array_equal(xy, s.obstacles[1].astype(np.float32))
    for (_, msg), (_, s) in zip(by_topic["/predictions"], states, strict=True):
        lines = msg.entities[0].lines
        if s.predictions is None:
            assert len(lines) == 0
            continue
        mine = s.predictions.select(s.predictions.index[:, 0] == 1)
        assert len(lines) == len(mine.tau)
        xy, w = sample_traces(mine, SMALL.prediction, 16)
        got = np.array([[(p.x, p.y) for p in ln.points] for ln in lines]).reshape(xy.shape)
        np.testing.assert_array_equal(got, xy.astype(np.float32))
        alpha = np.array([[c.a for c in ln.colors] for ln in lines]).reshape(w.shape)
        np.testing.assert_allclose(alpha, w, atol=1 / 128 + 1e-12)


def test_recorded_events_equal_the_batch_events(recording):
    path, res, states = recording
    _, _, msgs = _messages(path)
    events = [dec for topic, _, dec in msgs if topic == "/events"]
    hits = [(e["run"], e["step"], e["robot"], e["obstacle"]) for e in events if e["kind"] == "collision"]
    mine = res.events[res.events[:, 0] == 1]
    assert len(mine) > 0
    np.testing.assert_array_equal(np.array(hits).reshape(-1, 4), mine)
    respawns = [e for e in events if e["kind"] == "respawn"]
    assert [(e["step"], e["robot"]) for e in respawns] == [(int(s), int(i)) for _, s, i, _ in mine]
    for e in respawns:
        np.testing.assert_array_equal([e["x"], e["y"]], states[e["step"]][1].robots[1, e["robot"]].astype(np.float32))
    markers = [dec for topic, _, dec in msgs if topic == "/collisions"]
    assert len(markers) == len(mine) and all(m.entities[0].lifetime.seconds >= 1 for m in markers)
    logs = [dec for topic, _, dec in msgs if topic == "/log"]
    assert len(logs) == 2 * len(mine)
    metrics = [dec for topic, _, dec in msgs if topic == "/metrics"]
    np.testing.assert_array_equal([m["V"] for m in metrics], res.potential["V"][1])
    assert [m["step"] for m in metrics] == res.metric_steps.tolist()


def test_load_reads_the_recording_back(recording):
    path, res, states = recording
    rec = load(path)
    assert rec.steps.tolist() == list(range(SMALL.run.steps + 1))
    for f, (_, s) in enumerate(states):
        np.testing.assert_array_equal(rec.robots[f], s.robots[1].astype(np.float32))
        np.testing.assert_array_equal(rec.obstacles[f], s.obstacles[1].astype(np.float32))
    assert len(rec.collisions) == int((res.events[:, 0] == 1).sum())
    assert rec.arena.shape == (SMALL.arena.sides, 2)
    assert load(path, every=10).steps.tolist() == [0, 10, 20, 30, 40, 50]


def test_every_thins_the_scene_but_keeps_events_and_metrics(tmp_path, observed):
    res, states = observed
    path = tmp_path / "thin.mcap"
    with McapRecorder(path, SMALL, every=10, sensing_disks=True, predictions=False) as rec:
        for k, s in states:
            rec(k, s)
    _, _, msgs = _messages(path)
    count = {}
    for topic, _, _ in msgs:
        count[topic] = count.get(topic, 0) + 1
    assert count["/robots"] == count["/sensing"] == 6 and "/predictions" not in count
    assert sum(1 for t, _, d in msgs if t == "/events" and d["kind"] == "collision") == int((res.events[:, 0] == 0).sum())
    assert count["/metrics"] == len(res.metric_steps)


def test_fast_encoding_is_byte_identical_to_the_sdk(tmp_path, observed):
    """The recorder's tiled protobuf encoding of /robots, /sensing and /predictions, read back
    raw from the file, equals what the foxglove SDK encodes for the same SceneUpdate."""
    from foxglove import messages as m

    _, states = observed
    path = tmp_path / "x.mcap"
    with McapRecorder(path, SMALL, run=1, sensing_disks=True) as rec:
        for k, s in states[:8]:
            rec(k, s)
        trace_values = rec.scene.trace_values  # the (float32 points, 1/64 weights) the file holds
    with open(path, "rb") as f:
        raw = {(ch.topic, msg.log_time): msg.data for _, ch, msg in make_reader(f).iter_messages()}
    ori = m.Quaternion(w=1.0)
    d = 2 * SMALL.robot.sensing_range
    k = 16
    lines = 0
    for step, s in states[:8]:
        ns = round(step * DT * 1e9)

        def update(eid, ns=ns, **primitives):
            return m.SceneUpdate(entities=[m.SceneEntity(timestamp=m.Timestamp(ns // 1_000_000_000, ns % 1_000_000_000),
                                                         frame_id="arena", id=eid, **primitives)]).encode()

        xy = s.robots[1].astype(np.float32).tolist()
        spheres = [m.SpherePrimitive(pose=m.Pose(position=m.Vector3(x=x, y=y), orientation=ori),
                                     size=m.Vector3(x=0.3, y=0.3, z=0.3), color=m.Color(r=0.15, g=0.45, b=0.95, a=1.0))
                   for x, y in xy]
        disks = [m.CylinderPrimitive(pose=m.Pose(position=m.Vector3(x=x, y=y), orientation=ori),
                                     size=m.Vector3(x=d, y=d, z=0.01), color=m.Color(r=0.3, g=0.6, b=1.0, a=0.05))
                 for x, y in xy]
        vals = ([] if s.predictions is None else
                trace_values(s.predictions.select(s.predictions.index[:, 0] == 1)).tolist())
        traces = [m.LinePrimitive(type=m.LinePrimitiveLineType.LineStrip, thickness=0.06,
                                  points=[m.Point3(x=v[2 * i], y=v[2 * i + 1]) for i in range(k)],
                                  colors=[m.Color(r=1.0, g=0.55, a=v[2 * k + i]) for i in range(k)]) for v in vals]
        lines += len(traces)
        assert raw["/robots", ns] == update("robots", spheres=spheres)
        assert raw["/sensing", ns] == update("sensing", cylinders=disks)
        assert raw["/predictions", ns] == update("predictions", lines=traces)
    assert lines > 0  # some traces were compared, not only empty entities


def test_a_launcher_can_feed_hand_built_states(tmp_path):
    cfg = SMALL.replace(run__method="naive", run__runs=1, obstacles__count=1, run__robots=3)
    path = tmp_path / "hand.mcap"
    with McapRecorder(path, cfg) as rec:
        for k in range(3):
            rec(k, StepState.build(k, [7], np.full((1, 3, 2), float(k)), np.zeros((1, 1, 2)),
                                   collisions=[(0, 2, 0)] if k == 2 else [], potential=[10.0 + k]))
    got = load(path)
    assert got.steps.tolist() == [0, 1, 2]
    np.testing.assert_array_equal(got.robots[2], np.full((3, 2), 2.0, dtype=np.float32))
    assert [(e["run"], e["step"], e["kind"]) for e in got.events] == [(7, 2, "collision"), (7, 2, "respawn")]
    np.testing.assert_array_equal(got.V, [10.0, 11.0, 12.0])


@pytest.mark.parametrize("over", [dict(obstacles__count=0), dict(robot__sensing_range=0.01)])
def test_nothing_sensed_records_empty_predictions(tmp_path, over):
    cfg = SMALL.replace(run__steps=6, run__runs=1, **over)
    path = tmp_path / "empty.mcap"
    with McapRecorder(path, cfg) as rec:
        simulate(cfg, observer=rec)
    got = load(path)
    assert got.steps.tolist() == list(range(7))
    assert all(t.shape[0] == 0 for t in got.traces)
    assert all(o.shape == (cfg.obstacles.count, 2) for o in got.obstacles)

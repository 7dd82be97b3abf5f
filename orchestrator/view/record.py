"""Recordings of a run that Foxglove opens: MCAP files with Foxglove schemas.

A recorder is an observer (`foresight.core.scene`): the batch simulator, a fleet's live view or the
replay of a run directory calls it with one `StepState` per step.

Channels (log time = step * DT seconds, DT = 0.1 s; frame "arena", units of the arena):

| topic | schema | content |
|---|---|---|
| /arena | foxglove.SceneUpdate | the arena outline (with the first state; the live server repeats it to late subscribers) |
| /robots | foxglove.SceneUpdate | entity "robots": one sphere per robot, diameter ROBOT_DIAMETER |
| /obstacles | foxglove.SceneUpdate | entity "obstacles": one sphere per obstacle, its collision disk (diameter 2 x collision radius) |
| /sensing | foxglove.SceneUpdate | entity "sensing": each robot's sensing disk (only with sensing_disks=True) |
| /predictions | foxglove.SceneUpdate | entity "predictions": one line strip per sensed (robot, obstacle) pair, the fitted parabola p(t) at `trace_points` times t_k = tau (k / (K - 1))^2 over the horizon tau of Eq. (15); each point's alpha is its weight zeta(t_k) (Eq. 8) |
| /collisions | foxglove.SceneUpdate | a marker at each collision, alive for FLASH_SECONDS |
| /events | JSON | {"step", "kind": "collision" or "respawn", "run", "robot", "obstacle", "x", "y"}: x, y is the obstacle's position (collision) or the robot's new one (respawn) |
| /log | foxglove.Log | the same events as text |
| /metrics | JSON | {"step", "V", "collisions"} whenever V was sampled |

Scene messages are written every `every` steps; events and metrics at every step. Positions
are rounded to float32 (the schemas hold doubles; float32 values compress well). The MCAP
metadata record "foresight" holds the resolved config, DT, the run, `every` and `trace_points`.
Sizes (80 robots, 3 obstacles, method pred): about 27 MB per 5000 steps, see docs/visualization.md.
"""

from __future__ import annotations

import json
import struct
import time
from pathlib import Path
from typing import Any

import numpy as np

from foresight.core.geometry import make_arena
from foresight.core.params import Config
from foresight.core.scene import DT, Predictions, StepState, sample_traces

__all__ = ["TOPICS", "McapRecorder", "SceneChannels", "log_time_ns"]

FLASH_SECONDS = 1.0  # how long a collision marker stays
ROBOT_DIAMETER = 0.3  # drawing size of a robot, arena units
TOPICS = ("/arena", "/robots", "/obstacles", "/sensing", "/predictions", "/collisions",
          "/events", "/log", "/metrics")
FRAME = "arena"
# protobuf field numbers in the foxglove schemas (tests check the bytes against the SDK's)
_SCENE_UPDATE_ENTITIES = 2
_ENTITY_SPHERES, _ENTITY_CYLINDERS, _ENTITY_LINES = 9, 10, 11

_EVENT_SCHEMA = {
    "type": "object",
    "title": "foresight.Event",
    "properties": {
        "step": {"type": "integer"}, "kind": {"type": "string", "enum": ["collision", "respawn"]},
        "run": {"type": "integer"}, "robot": {"type": "integer"}, "obstacle": {"type": "integer"},
        "x": {"type": "number"}, "y": {"type": "number"},
    },
}
_METRIC_SCHEMA = {
    "type": "object",
    "title": "foresight.Metrics",
    "properties": {"step": {"type": "integer"}, "V": {"type": "number"}, "collisions": {"type": "integer"}},
}


def _fox():
    """foxglove is imported on first use (it registers an atexit hook when imported)."""
    import foxglove
    import foxglove.channels
    import foxglove.messages

    return foxglove


def _check_view(every: int, trace_points: int) -> None:
    if every < 1 or trace_points < 2:
        raise ValueError(f"every must be >= 1 and trace_points >= 2, got {every} and {trace_points}")


def log_time_ns(step: int, dt: float = DT) -> int:
    """The log time of `step`, in ns: step x dt seconds."""
    return round(step * dt * 1e9)


def _varint(v: int) -> bytes:
    out = bytearray()
    while True:
        b, v = v & 0x7F, v >> 7
        out.append(b | (0x80 if v else 0))
        if not v:
            return bytes(out)


def _field(number: int, payload: bytes) -> bytes:
    """A length-delimited protobuf field."""
    return _varint(number << 3 | 2) + _varint(len(payload)) + payload


class _Tiled:
    """Many primitives of one fixed layout, encoded fast and exactly as the SDK encodes them.

    The SDK encodes one template primitive whose variable doubles hold distinct sentinel
    values; `encode` repeats the template once per row and writes each row's values over the
    sentinels (doubles are fixed 8-byte fields in protobuf, so the layout never shifts).
    """

    def __init__(self, field_number: int, make, n_values: int) -> None:
        sentinels = [1.0e6 + 0.125 + 7.0 * k for k in range(n_values)]
        rec = _field(field_number, make(sentinels).encode())
        offsets = []
        for s in sentinels:
            pat = struct.pack("<d", s)
            if rec.count(pat) != 1:
                raise RuntimeError("unexpected foxglove encoding: a template value is not unique")
            offsets.append(rec.index(pat))
        self._rec = np.frombuffer(rec, dtype=np.uint8)
        self._cols = (np.asarray(offsets)[:, None] + np.arange(8)).ravel()

    def encode(self, values: np.ndarray) -> bytes:
        """values: (N, n_values) -> N concatenated primitives."""
        values = np.ascontiguousarray(values, dtype="<f8")
        if not len(values):
            return b""
        out = np.tile(self._rec, (len(values), 1))
        out[:, self._cols] = values.view(np.uint8).reshape(len(values), -1)
        return out.tobytes()


class SceneChannels:
    """The channels above in one foxglove Context, fed with StepStates; the sink is the caller's.

    run: which run index of the state to show.  every: write the scene every this many steps
    (events and metrics are written at every step).  sensing_disks, predictions: optional
    channels.  trace_points: samples per predicted trace.
    """

    def __init__(self, cfg: Config, context, *, run: int = 0, every: int = 1, sensing_disks: bool = False,
                 predictions: bool = True, trace_points: int = 16, dt: float = DT) -> None:
        _check_view(every, trace_points)
        fg = _fox()
        ch, m = fg.channels, fg.messages
        self._m = m
        self.cfg, self.run, self.every, self.dt = cfg, int(run), int(every), float(dt)
        self.trace_points = k = int(trace_points)
        self.with_predictions = predictions and cfg.run.method == "pred"
        self.collisions = 0
        self.frames = 0
        self._arena_due = True  # the outline goes out with the first state (and on request)
        scene = fg.Schema(name="foxglove.SceneUpdate", encoding="protobuf", data=m.SceneUpdate.get_schema().data)

        def raw(topic: str):
            return fg.Channel(topic, schema=scene, message_encoding="protobuf", context=context)

        self.ch_arena = ch.SceneUpdateChannel("/arena", context=context)
        self.ch_robots = raw("/robots")
        self.ch_obstacles = raw("/obstacles")
        self.ch_sensing = raw("/sensing") if sensing_disks else None
        self.ch_pred = raw("/predictions") if self.with_predictions else None
        self.ch_collisions = ch.SceneUpdateChannel("/collisions", context=context)
        self.ch_events = fg.Channel("/events", schema=_EVENT_SCHEMA, context=context)
        self.ch_log = ch.LogChannel("/log", context=context)
        self.ch_metrics = fg.Channel("/metrics", schema=_METRIC_SCHEMA, context=context)

        self._ori = m.Quaternion(w=1.0)
        rc, s = cfg.robot.collision_radius, 2 * cfg.robot.sensing_range

        def at(x, y):
            return m.Pose(position=m.Vector3(x=x, y=y), orientation=self._ori)

        def sphere(d, color):
            return lambda v: m.SpherePrimitive(pose=at(v[0], v[1]), size=m.Vector3(x=d, y=d, z=d), color=color)

        self._robots = _Tiled(_ENTITY_SPHERES, sphere(ROBOT_DIAMETER, m.Color(r=0.15, g=0.45, b=0.95, a=1.0)), 2)
        self._obstacles = _Tiled(_ENTITY_SPHERES, sphere(2 * rc, m.Color(r=0.9, g=0.15, b=0.1, a=0.85)), 2)
        self._disks = _Tiled(_ENTITY_CYLINDERS, lambda v: m.CylinderPrimitive(
            pose=at(v[0], v[1]), size=m.Vector3(x=s, y=s, z=0.01), color=m.Color(r=0.3, g=0.6, b=1.0, a=0.05)), 2)
        # a trace: k points (x, y) then k per-point colours whose alpha is the weight
        self._traces = _Tiled(_ENTITY_LINES, lambda v: m.LinePrimitive(
            type=m.LinePrimitiveLineType.LineStrip, thickness=0.06,
            points=[m.Point3(x=v[2 * i], y=v[2 * i + 1]) for i in range(k)],
            colors=[m.Color(r=1.0, g=0.55, a=v[2 * k + i]) for i in range(k)]), 3 * k)
        self._hit_color = m.Color(r=1.0, g=0.85, b=0.0, a=0.9)
        self._hit_size = m.Vector3(x=1.5, y=1.5, z=0.05)

    # -- messages ------------------------------------------------------------------------
    def _ts(self, step: int):
        ns = log_time_ns(step, self.dt)
        return self._m.Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)

    def _update(self, step: int, eid: str, primitives: bytes) -> bytes:
        """SceneUpdate{entities: [SceneEntity{timestamp, frame_id, id, <primitives>}]} as bytes."""
        head = self._m.SceneEntity(timestamp=self._ts(step), frame_id=FRAME, id=eid).encode()
        return _field(_SCENE_UPDATE_ENTITIES, head + primitives)

    def arena_update(self, step: int = 0):
        """The arena's outline as a SceneUpdate (entity "arena")."""
        m = self._m
        verts = make_arena(self.cfg.arena).vertices
        line = m.LinePrimitive(type=m.LinePrimitiveLineType.LineLoop, thickness=0.08,
                               points=[m.Point3(x=x, y=y, z=0.0) for x, y in verts.astype(np.float32).tolist()],
                               color=m.Color(r=0.5, g=0.5, b=0.5, a=1.0))
        ent = m.SceneEntity(timestamp=self._ts(step), frame_id=FRAME, id="arena", lines=[line])
        return m.SceneUpdate(entities=[ent])

    def publish_arena(self, step: int = 0) -> None:
        """Log the outline on /arena at `step`."""
        self.ch_arena.log(self.arena_update(step), log_time=log_time_ns(step, self.dt))

    def resend_arena(self) -> None:
        """Publish the outline again with the next state (for a viewer that joined late)."""
        self._arena_due = True

    def trace_values(self, pred: Predictions) -> np.ndarray:
        """(P, 3k): k points (x, y) as float32, then k weights rounded to 1/64."""
        xy, w = sample_traces(pred, self.cfg.prediction, self.trace_points)
        alpha = np.clip(np.round(w * 64) / 64, 0.0, 1.0)
        return np.concatenate([xy.astype(np.float32).reshape(len(xy), 2 * self.trace_points), alpha], axis=1)

    def _event(self, step: int, t: int, ev: dict, text: str, level) -> None:
        m = self._m
        self.ch_events.log(ev, log_time=t)
        self.ch_log.log(m.Log(timestamp=self._ts(step), level=level, name="foresight", message=text), log_time=t)

    # -- the observer --------------------------------------------------------------------
    def __call__(self, step: int, state: StepState) -> None:
        r, t, m = self.run, log_time_ns(step, self.dt), self._m
        if not 0 <= r < len(state.run_ids):
            raise ValueError(f"run index {r} asked for, but the state holds {len(state.run_ids)} run(s)")
        run_id = int(state.run_ids[r])
        if self._arena_due:
            self._arena_due = False
            self.publish_arena(step)
        for _, i, j in state.collisions[state.collisions[:, 0] == r].tolist():
            self.collisions += 1
            x, y = np.asarray(state.obstacles[r, j], dtype=np.float32).tolist()
            self._event(step, t, {"step": step, "kind": "collision", "run": run_id, "robot": i, "obstacle": j,
                                  "x": x, "y": y},
                        f"step {step}: robot {i} hit obstacle {j} at ({x:.2f}, {y:.2f})", m.LogLevel.Warning)
            marker = m.CylinderPrimitive(pose=m.Pose(position=m.Vector3(x=x, y=y), orientation=self._ori),
                                         size=self._hit_size, color=self._hit_color)
            ent = m.SceneEntity(timestamp=self._ts(step), frame_id=FRAME, id=f"collision/{step}/{i}",
                                lifetime=m.Duration.from_secs(FLASH_SECONDS), cylinders=[marker])
            self.ch_collisions.log(m.SceneUpdate(entities=[ent]), log_time=t)
        for _, i in state.respawned[state.respawned[:, 0] == r].tolist():
            x, y = np.asarray(state.robots[r, i], dtype=np.float32).tolist()
            self._event(step, t, {"step": step, "kind": "respawn", "run": run_id, "robot": i, "x": x, "y": y},
                        f"step {step}: robot {i} respawned at ({x:.2f}, {y:.2f})", m.LogLevel.Info)
        if state.potential is not None:
            self.ch_metrics.log({"step": step, "V": float(state.potential[r]), "collisions": self.collisions},
                                log_time=t)
        if step % self.every:
            return
        self.frames += 1
        robots, obstacles = (_present(np.asarray(a[r], dtype=np.float32)) for a in (state.robots, state.obstacles))
        self.ch_robots.log(self._update(step, "robots", self._robots.encode(robots)), log_time=t)
        self.ch_obstacles.log(self._update(step, "obstacles", self._obstacles.encode(obstacles)), log_time=t)
        if self.ch_sensing is not None:
            self.ch_sensing.log(self._update(step, "sensing", self._disks.encode(robots)), log_time=t)
        if self.ch_pred is not None:
            pred = state.predictions
            lines = b"" if pred is None else self._traces.encode(
                self.trace_values(pred.select(pred.index[:, 0] == r)))
            self.ch_pred.log(self._update(step, "predictions", lines), log_time=t)


def _present(xy: np.ndarray) -> np.ndarray:
    """The rows with a position: NaN marks a robot or obstacle the producer does not know
    at this step (a fleet's lost robot, or one whose cell state did not arrive)."""
    return xy if np.isfinite(xy).all() else xy[np.isfinite(xy).all(axis=-1)]


class McapRecorder:
    """An observer that writes the channels of `SceneChannels` to an MCAP file.

    path is overwritten.  run: which run index of the states to record; every: the scene every
    this many steps; sensing_disks, predictions: the optional channels; trace_points: samples
    per predicted trace; compression_level: zstd level (0: its default).  Use as a context
    manager (or call close()); `seconds` is the time spent recording, in the observer and closing.
    """

    def __init__(self, path: str | Path, cfg: Config, run: int = 0, every: int = 1,
                 sensing_disks: bool = False, predictions: bool = True, *, trace_points: int = 16,
                 dt: float = DT, compression_level: int = 0) -> None:
        _check_view(every, trace_points)
        fg = _fox()
        from foxglove.mcap import MCAPWriteOptions

        self.path = Path(path)
        self.seconds = 0.0
        self._context = fg.Context()
        opts = MCAPWriteOptions(chunk_size=4 << 20, compression_level=compression_level)
        self._writer = fg.open_mcap(self.path, allow_overwrite=True, context=self._context,
                                    writer_options=opts)
        self.scene = SceneChannels(cfg, self._context, run=run, every=every, sensing_disks=sensing_disks,
                                   predictions=predictions, trace_points=trace_points, dt=dt)
        meta: dict[str, Any] = {"config": json.dumps(cfg.to_dict()), "dt": repr(float(dt)), "run": str(run),
                                "every": str(every), "method": cfg.run.method,
                                "trace_points": str(trace_points)}
        self._writer.write_metadata("foresight", meta)
        self._closed = False

    def __call__(self, step: int, state: StepState) -> None:
        t0 = time.perf_counter()
        self.scene(step, state)
        self.seconds += time.perf_counter() - t0

    def close(self) -> None:
        """Finish and close the MCAP file (idempotent)."""
        if not self._closed:
            self._closed = True
            t0 = time.perf_counter()
            self._writer.close()
            self.seconds += time.perf_counter() - t0

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

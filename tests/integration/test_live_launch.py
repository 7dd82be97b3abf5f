"""`foresight launch --live`: a real fleet (router, world, agent processes) watched by a real
Foxglove WebSocket client while it runs. In lockstep the fleet reproduces the batch
simulator bit for bit, so every frame the client gets must show the batch's state at
its step: robots, obstacles, the predicted traces, V and the collision."""

import json
import os
import re
import signal
import struct
import subprocess
import sys

import numpy as np
import pytest
from foxglove.messages import SceneUpdate
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory

from foresight.core.params import Config
from foresight.core.scene import DT
from orchestrator.sim.batch import simulate
from tests.orchestrator.view.test_live import WsClient, text_ops
from tests.procs import lines, wait_gone

pytestmark = pytest.mark.timeout(180)

N, M, STEPS, SEED = 6, 2, 80, 2
# a big collision disk and fast obstacles: seed 2 then has a collision (at step 15) in 80 steps
SETS = {"robot.collision_radius": 1.0, "obstacles.speed_ratio": 3.0}
CFG = Config().replace(run__robots=N, obstacles__count=M, run__steps=STEPS, run__method="pred", run__seed=SEED,
                       run__runs=1, robot__collision_radius=1.0, obstacles__speed_ratio=3.0)
TOPICS = ("/robots", "/obstacles", "/predictions", "/metrics", "/events")


def _stderr_line(p, pattern: str, timeout: float) -> re.Match:
    """The first stderr line of p matching pattern."""
    for line in lines(p.stderr, timeout):
        if m := re.search(pattern, line):
            return m
    raise AssertionError(f"no stderr line matching {pattern!r} within {timeout} s")


def _receive_until_closed(client, subs: dict[int, str]) -> dict[str, list[tuple[int, bytes]]]:
    """Every message of the subscriptions, (log time, payload), until the server goes away."""
    got: dict[str, list] = {t: [] for t in subs.values()}
    while True:
        try:
            kind, payload = client.recv()
        except ConnectionError:  # the launcher closed the server at the end of the run
            return got
        if kind == 2 and payload[0] == 1:  # message data: subscription id, log time, message
            sid, log_time = struct.unpack("<IQ", payload[1:13])
            got[subs[sid]].append((log_time, payload[13:]))


def test_a_viewer_watches_a_running_fleet(tmp_path):
    batch = {}
    simulate(CFG, observer=lambda k, st: batch.__setitem__(k, st))
    assert any(len(st.collisions) for st in batch.values())  # the run this test is about has a hit

    out = tmp_path / "stdout.jsonl"
    cmd = [sys.executable, "-m", "orchestrator", "launch", "-n", str(N), "-m", str(M), "--steps", str(STEPS),
           "--method", "pred", "--seed", str(SEED), *(a for k, v in SETS.items() for a in ("--set", f"{k}={v}")),
           "--live", "--port", "0", "--wait", "60", "--json", "--out", str(tmp_path), "--run-id", "live"]
    with open(out, "w") as fh:
        p = subprocess.Popen(cmd, cwd=tmp_path, stdout=fh, stderr=subprocess.PIPE, text=True)
    client = None
    try:
        port = int(_stderr_line(p, r"live view on ws://127\.0\.0\.1:(\d+)", 60).group(1))
        client = WsClient(port)
        client.sock.settimeout(60)  # the fleet starts only after the subscription: allow its start-up
        channels = {c["topic"]: c["id"] for msg in text_ops(client, "advertise")["advertise"] for c in msg["channels"]}
        subs = dict(enumerate(TOPICS, start=1))
        # one subscribe op for all: the launcher holds the fleet until it sees a subscription
        client.send_json({"op": "subscribe", "subscriptions": [{"id": i, "channelId": channels[t]}
                                                               for i, t in subs.items()]})
        got = _receive_until_closed(client, subs)
        assert p.wait(60) == 0
    finally:
        if client is not None:
            client.sock.close()
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)  # the launcher ends its children by PID
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(10)
        p.stderr.close()
        lines = [json.loads(ln) for ln in out.read_text().splitlines() if ln.strip()]
        pids = next((list(x["pids"].values()) for x in lines if x["event"] == "started"), [])
        for pid in wait_gone(pids, 30):
            os.kill(pid, signal.SIGKILL)
    assert len(pids) == N + 3  # router, world, spawner and the agents were really started, and are gone

    schema = Schema(id=1, name="foxglove.SceneUpdate", encoding="protobuf", data=SceneUpdate.get_schema().data)
    decode = DecoderFactory().decoder_for("protobuf", schema)

    def step_of(log_time: int) -> int:
        return round(log_time / (DT * 1e9))

    robots = got["/robots"]
    assert robots, "no frame reached the viewer"
    for log_time, data in robots:
        spheres = decode(data).entities[0].spheres
        assert len(spheres) == N
        xy = np.array([(s.pose.position.x, s.pose.position.y) for s in spheres])
        np.testing.assert_array_equal(xy, batch[step_of(log_time)].robots[0].astype(np.float32))
    for log_time, data in got["/obstacles"]:
        xy = np.array([(s.pose.position.x, s.pose.position.y) for s in decode(data).entities[0].spheres])
        np.testing.assert_array_equal(xy, batch[step_of(log_time)].obstacles[0].astype(np.float32))
    traced = 0
    for log_time, data in got["/predictions"]:
        lines = decode(data).entities[0].lines
        pred = batch[step_of(log_time)].predictions
        assert len(lines) == len(pred.index)
        if lines:  # each trace starts at c0, the obstacle's fitted position now
            np.testing.assert_array_equal([(ln.points[0].x, ln.points[0].y) for ln in lines],
                                          pred.c0.astype(np.float32))
            traced += 1
    assert traced  # some frames had traces to compare
    metrics = [json.loads(d) for _, d in got["/metrics"]]
    assert metrics
    for mt in metrics:
        np.testing.assert_allclose(mt["V"], batch[mt["step"]].potential[0], rtol=1e-12)
    events = [json.loads(d) for _, d in got["/events"]]
    hits = [(k, int(r), int(o)) for k, st in batch.items() for _, r, o in st.collisions.tolist()]
    assert [(e["step"], e["robot"], e["obstacle"]) for e in events if e["kind"] == "collision"] == hits
    assert [(e["step"], e["robot"]) for e in events if e["kind"] == "respawn"] == [(k, r) for k, r, _ in hits]

    summary = json.loads((tmp_path / "live" / "summary.json").read_text())
    live = summary["live"]
    assert live["url"] == f"ws://127.0.0.1:{port}"
    assert live["frames"] == len(robots)  # the viewer subscribed before the fleet started: it got every frame
    # every tick from the first the launcher saw (its subscriptions race the fleet's start-up,
    # which takes far longer) was shown or dropped
    assert live["last_tick"] == STEPS - 1
    assert live["frames"] + live["dropped"] == STEPS - live["first_tick"]
    assert live["malformed"] == live["missed"] == live["incomplete"] == 0

"""The live view: a real Foxglove WebSocket server on loopback and a real client.

The client is a minimal RFC 6455 one on the standard library (no extra test dependency):
it speaks the Foxglove WebSocket protocol's JSON ops (serverInfo, advertise, subscribe) and
reads its binary message-data (opcode 1) and time (opcode 2) frames.
"""

import base64
import hashlib
import json
import os
import socket
import struct

import numpy as np
import pytest
from foxglove.messages import SceneUpdate
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory

from foresight.core.params import Config
from foresight.core.scene import DT
from orchestrator.sim.batch import simulate
from orchestrator.view.live import LiveServer

TIMEOUT = 20.0  # seconds any single wait may take on a loaded machine
CFG = Config().replace(run__robots=8, obstacles__count=2, run__steps=6, run__runs=1, run__seed=1,
                       run__method="pred")
_GUID = b"258EAFA5-E914-47DA-95CA-C5AB0DC85B11"


class WsClient:
    def __init__(self, port: int) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=TIMEOUT)
        key = base64.b64encode(os.urandom(16))
        self.sock.sendall(b"GET / HTTP/1.1\r\nHost: 127.0.0.1:%d\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                          b"Sec-WebSocket-Key: %s\r\nSec-WebSocket-Version: 13\r\n"
                          b"Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n" % (port, key))
        self.buf = b""
        while b"\r\n\r\n" not in self.buf:
            self._fill()
        head, self.buf = self.buf.split(b"\r\n\r\n", 1)
        status, *lines = head.decode().split("\r\n")
        assert status.startswith("HTTP/1.1 101"), status
        headers = {k.strip().lower(): v.strip() for k, _, v in (ln.partition(":") for ln in lines)}
        assert headers["sec-websocket-accept"] == base64.b64encode(hashlib.sha1(key + _GUID).digest()).decode()
        assert headers["sec-websocket-protocol"] == "foxglove.sdk.v1"

    def _fill(self) -> None:
        chunk = self.sock.recv(65536)
        if not chunk:
            raise ConnectionError("server closed the connection")
        self.buf += chunk

    def _take(self, n: int) -> bytes:
        while len(self.buf) < n:
            self._fill()
        out, self.buf = self.buf[:n], self.buf[n:]
        return out

    def _send(self, opcode: int, payload: bytes) -> None:
        mask = os.urandom(4)
        n = len(payload)
        head = bytes([0x80 | opcode]) + (bytes([0x80 | n]) if n < 126 else
                                         bytes([0x80 | 126]) + struct.pack(">H", n) if n < 65536 else
                                         bytes([0x80 | 127]) + struct.pack(">Q", n))
        self.sock.sendall(head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(payload)))

    def send_json(self, obj) -> None:
        self._send(0x1, json.dumps(obj).encode())

    def recv(self) -> tuple[int, bytes]:
        """The next data message, (1 text | 2 binary, payload); answers pings."""
        message, kind = b"", None
        while True:
            b0, b1 = self._take(2)
            n = b1 & 0x7F
            if n == 126:
                (n,) = struct.unpack(">H", self._take(2))
            elif n == 127:
                (n,) = struct.unpack(">Q", self._take(8))
            payload = self._take(n)  # server frames are not masked
            op = b0 & 0x0F
            if op == 0x9:
                self._send(0xA, payload)
                continue
            if op == 0x8:
                raise ConnectionError("server sent close")
            if op in (0x1, 0x2):
                kind = op
            message += payload
            if b0 & 0x80:
                return kind, message

    def close(self) -> None:
        try:
            self._send(0x8, struct.pack(">H", 1000))
        finally:
            self.sock.close()


@pytest.fixture
def states():
    out = []
    simulate(CFG, observer=lambda k, s: out.append((k, s)))
    return out


@pytest.fixture
def server():
    srv = LiveServer(CFG, port=0, speed=None)
    try:
        yield srv
    finally:
        srv.close()


@pytest.fixture
def client(server):
    c = WsClient(server.port)
    try:
        yield c
    finally:
        c.close()


def text_ops(client, until: str) -> dict[str, list]:
    """Text ops received up to and including the first `until`."""
    seen: dict[str, list] = {}
    while until not in seen:
        kind, payload = client.recv()
        if kind == 1:
            msg = json.loads(payload)
            seen.setdefault(msg["op"], []).append(msg)
    return seen


def test_live_server_is_on_loopback_and_advertises_the_channels(server, client):
    assert server.url == f"ws://127.0.0.1:{server.port}"
    ops = text_ops(client, "advertise")
    assert "time" in ops["serverInfo"][0]["capabilities"]
    channels = {c["topic"]: c for msg in ops["advertise"] for c in msg["channels"]}
    assert {"/arena", "/robots", "/obstacles", "/predictions", "/collisions", "/events", "/log",
            "/metrics"} <= set(channels)
    assert channels["/robots"]["schemaName"] == "foxglove.SceneUpdate"
    assert channels["/robots"]["encoding"] == "protobuf"


def test_a_client_receives_the_swarm_live(server, client, states):
    ops = text_ops(client, "advertise")
    channels = {c["topic"]: c for msg in ops["advertise"] for c in msg["channels"]}
    subs = {1: "/robots", 2: "/arena", 3: "/metrics"}
    client.send_json({"op": "subscribe", "subscriptions": [
        {"id": sid, "channelId": channels[t]["id"]} for sid, t in subs.items()]})
    assert server.wait_for_client(TIMEOUT, tuple(subs.values())), "the server never saw the subscriptions"
    for k, s in states:
        server(k, s)
    schema = Schema(id=1, name="foxglove.SceneUpdate", encoding="protobuf", data=SceneUpdate.get_schema().data)
    decode = DecoderFactory().decoder_for("protobuf", schema)
    got: dict[str, list] = {}
    times = []
    while len(got.get("/robots", [])) < len(states) or "/arena" not in got or "/metrics" not in got:
        kind, payload = client.recv()
        if kind != 2:
            continue
        if payload[0] == 2:  # time
            times.append(struct.unpack("<Q", payload[1:9])[0])
            continue
        assert payload[0] == 1  # message data: subscription id, log time, message
        sid, log_time = struct.unpack("<IQ", payload[1:13])
        got.setdefault(subs[sid], []).append((log_time, payload[13:]))
    robots = got["/robots"]
    assert [t for t, _ in robots] == [round(k * DT * 1e9) for k, _ in states]
    for (_, data), (_, s) in zip(robots, states, strict=True):
        spheres = decode(data).entities[0].spheres
        xy = np.array([(p.pose.position.x, p.pose.position.y) for p in spheres])
        np.testing.assert_array_equal(xy, s.robots[0].astype(np.float32))
    assert json.loads(got["/metrics"][0][1])["step"] == 0
    assert times and times[0] == 0


def test_late_subscribers_get_the_arena_again(server, client, states):
    for k, s in states[:3]:  # the outline went out at step 0, before anyone listened
        server(k, s)
    ops = text_ops(client, "advertise")
    arena = next(c["id"] for msg in ops["advertise"] for c in msg["channels"] if c["topic"] == "/arena")
    client.send_json({"op": "subscribe", "subscriptions": [{"id": 9, "channelId": arena}]})
    assert server.wait_for_client(TIMEOUT, ("/arena",))
    for k, s in states[3:]:
        server(k, s)
    while True:
        kind, payload = client.recv()
        if kind == 2 and payload[0] == 1:
            sid, log_time = struct.unpack("<IQ", payload[1:13])
            assert sid == 9 and log_time >= round(3 * DT * 1e9)
            break


def test_pacing_is_validated():
    with pytest.raises(ValueError, match="speed"):
        LiveServer(CFG, port=0, speed=0)

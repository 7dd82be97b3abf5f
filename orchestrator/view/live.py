"""A live view: the recording's channels served over the Foxglove WebSocket protocol.

`LiveServer` is an observer like `McapRecorder` (same `StepState` per tick, same channels,
see `orchestrator.view.record`), but its sink is foxglove-sdk's WebSocket server, bound to
127.0.0.1 only. Open Foxglove, "Open connection", Foxglove WebSocket, ws://127.0.0.1:PORT.

The server advertises the Time capability and broadcasts the step's log time, so the
viewer's clock is the simulation's (collision markers expire on it). A client that
subscribes to /arena late gets the outline again at the next tick. `speed` paces the
producer: at most `speed` x real time, one step being DT seconds (None: as fast as it runs).
"""

from __future__ import annotations

import threading
import time

import foxglove
from foxglove.websocket import Capability, ServerListener

from foresight.core.errors import ForesightError
from foresight.core.params import Config
from foresight.core.scene import DT, StepState

from .record import SceneChannels, log_time_ns

__all__ = ["HOST", "LiveError", "LiveServer"]

HOST = "127.0.0.1"  # loopback only: the view is for this machine (or an SSH tunnel)


class _Listener(ServerListener):
    """Server callbacks only hand off: they set events and flags, nothing else.

    (The other callbacks keep ServerListener's do-nothing defaults.)
    """

    def __init__(self) -> None:
        self.changed = threading.Condition()
        self.topics: set[str] = set()  # topics some client subscribed to, ever
        self.arena_wanted = threading.Event()

    def on_subscribe(self, client, channel) -> None:
        if channel.topic == "/arena":
            self.arena_wanted.set()
        with self.changed:
            self.topics.add(channel.topic)
            self.changed.notify_all()


class LiveError(ForesightError):
    """The live view cannot be served (e.g. its port is taken)."""


class LiveServer:
    """An observer serving the scene live on ws://127.0.0.1:port (port 0: any free port)."""

    def __init__(self, cfg: Config, *, port: int = 8765, run: int = 0, every: int = 1,
                 sensing_disks: bool = False, predictions: bool = True, trace_points: int = 16,
                 dt: float = DT, speed: float | None = 1.0, name: str = "foresight") -> None:
        if speed is not None and speed <= 0:
            raise ValueError("speed must be > 0 (or None for no pacing)")
        self.dt, self.speed = float(dt), speed
        self._listener = _Listener()
        self._context = foxglove.Context()
        if not 0 <= port <= 65535:
            raise LiveError(f"--port {port}: a port is 0..65535 (0: any free port)")
        try:
            self._server = foxglove.start_server(name=name, host=HOST, port=port, context=self._context,
                                                 capabilities=[Capability.Time], server_listener=self._listener)
        except RuntimeError as e:  # the SDK's FoxgloveError: in use, or not allowed
            raise LiveError(f"cannot serve the live view on {HOST}:{port} ({e}); "
                            "pick another with --port (0: any free port)") from None
        self.scene = SceneChannels(cfg, self._context, run=run, every=every, sensing_disks=sensing_disks,
                                   predictions=predictions, trace_points=trace_points, dt=dt)
        self.port: int = self._server.port
        self._t0: float | None = None
        self._step0 = 0
        self._closed = False

    @property
    def url(self) -> str:
        """ws://127.0.0.1:<port>, for a Foxglove client."""
        return f"ws://{HOST}:{self.port}"

    def wait_for_client(self, timeout: float, topics: tuple[str, ...] = ()) -> bool:
        """Block until a client subscribed to all of `topics` (to anything, if empty), at most
        timeout seconds; True if it did."""
        lis = self._listener
        with lis.changed:
            return lis.changed.wait_for(lambda: set(topics) <= lis.topics if topics else bool(lis.topics),
                                        timeout)

    def __call__(self, step: int, state: StepState) -> None:
        if self._t0 is None:
            self._t0, self._step0 = time.monotonic(), step
        elif self.speed is not None:  # pacing, not waiting for anything: sleeping is the point
            due = self._t0 + (step - self._step0) * self.dt / self.speed
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        self._server.broadcast_time(log_time_ns(step, self.dt))
        if self._listener.arena_wanted.is_set():
            self._listener.arena_wanted.clear()
            self.scene.resend_arena()
        self.scene(step, state)

    def close(self) -> None:
        """Stop the server (idempotent)."""
        if not self._closed:
            self._closed = True
            self._server.stop()

    def __enter__(self) -> LiveServer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

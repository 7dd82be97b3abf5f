"""One robot as an asyncio process: join, sense through cell keys, decide, move.

Ticks, respawn orders and the world's liveliness land in one inbox and are handled by one
task, so the robot's state needs no locks. The world's cell states wait in one Zenoh ring
channel per subscribed cell and are drained when a tick arrives: they were sent before it
on the same path, so they are already there (docs/protocol.md, section 8) and the robot is
woken once per tick, not once per message. The protocol is in docs/protocol.md; the
decision itself is agent/robot.py.
"""

from __future__ import annotations

import asyncio
import itertools
import json
import logging
import math
import operator
import os
import socket
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from core import wire
from core.bus import Inbox, Sample
from core.params import ConfigError, config_from_mapping

from .robot import Robot, warm_up

__all__ = ["AgentNode", "AgentOptions", "AgentStats", "JoinError", "WorldGone"]

log = logging.getLogger("agent")
_WINDOW = 3  # keep cell states for ticks t .. t + _WINDOW (others are stale)
_POLL = (0.0005, 0.008)  # first and longest re-check interval while a cell state is late


class JoinError(RuntimeError):
    pass


class WorldGone(RuntimeError):
    pass


@dataclass(frozen=True, kw_only=True)
class AgentOptions:
    run: str
    want_id: int | None = None
    join_timeout: float = 60.0  # keep asking this long (the world may start after us)
    idle_timeout: float = 120.0  # no tick for this long: give up
    world_grace: float = 5.0  # the world's token gone this long: give up (debounces router restarts)
    stats_dir: Path | None = None


@dataclass
class AgentStats:
    id: int = -1
    pid: int = 0
    ticks: int = 0  # ticks we moved in
    skipped: int = 0  # ticks abandoned because a newer tick arrived
    pose_timeouts: int = 0  # ticks where some expected cell state never came
    malformed: int = 0
    stale: int = 0
    duplicate: int = 0
    lives: int = 1
    exit: str = ""
    inbox_overflow: int = 0
    deliveries: int = 0  # samples received (ticks, cell states, orders)
    first_tick: int = -1
    last_tick: int = -1
    # robot id -> [first tick, last tick] it was within range (in our perception)
    sensed: dict[str, list[int]] = field(default_factory=dict)
    # CPU seconds: whole process, and the loop thread's share in each phase of a tick
    cpu: dict[str, float] = field(default_factory=dict)
    # the realtime clock: achieved control rate, age of the data decided on (now - sample
    # time), a thinned sample of those ages, neighbours forgotten, and robot id -> the
    # last wall-clock time its pose was used
    control_rate_hz: float | None = None
    data_age_ms: dict[str, float] = field(default_factory=dict)
    data_age_sample: list[float] = field(default_factory=list)
    expired: int = 0
    sensed_time: dict[str, float] = field(default_factory=dict)
    faults: dict[str, int] = field(default_factory=dict)  # injected message faults (core.bus.faults)


class AgentNode:
    def __init__(self, opts: AgentOptions, bus) -> None:
        self.o = opts
        self.bus = bus
        self.run_id = wire.check_run_id(opts.run)
        self.inbox = Inbox()
        self.stats = AgentStats(pid=os.getpid())
        self.seq = 0
        self.robot: Robot | None = None
        self.snaps: dict[int, dict[tuple[int, int], dict[str, Any]]] = {}  # t -> cell -> state
        self.floor_t = 0  # cell states for ticks below this are stale
        self.latest_tick: dict[str, Any] | None = None
        self.respawned_at: int | None = None
        self.world_gone_since: float | None = None
        self.rings: dict[tuple[str, tuple[int, int]], Any] = {}  # ("cell" | "pose", cell) -> ring
        self.was_member = False
        self._logged: set[str] = set()
        self.keys = wire.KeyCache(self.run_id)
        self.faults = None  # counters of a FaultyBus, when faults are injected
        self.clock = "lockstep"
        self.relay = False
        self.realtime = None  # the realtime loop's state (agent/realtime.py)

    # -- helpers ---------------------------------------------------------------------
    def _send(self, key: str, kind: str, drop: bool = False, **fields: Any) -> None:
        self.seq += 1
        self.bus.put(key, wire.encode(kind, seq=self.seq, time=time.time(), **fields), drop)

    def _bad(self, what: str, err: Exception) -> None:
        self.stats.malformed += 1
        if what not in self._logged:
            self._logged.add(what)
            log.warning("dropped a malformed %s message (counting further ones silently): %s", what, err)

    def _focus(self, pos: np.ndarray) -> None:
        """Subscribe to the cells within sensing range + one step of pos, release the others.

        Called before the move (or the ready, or the token) is sent: wherever the world puts
        us next (our move, or where we are if the move is not accepted) is within one step,
        so the next tick's cells within sensing range are all among these, and the router
        handles our declarations before our move, so before the next tick's cell states
        (protocol.md, section 8). New cells are declared before old ones are released.
        """
        cells = wire.cells_covering(pos, self.focus_radius, self.cell_size)
        want = {("cell", c) for c in cells}
        if self.clock == "realtime" and not self.relay:  # read the others' own poses, per cell
            want |= {("pose", c) for c in cells}
        for k in want - self.rings.keys():
            kind, c = k
            key = wire.cell_key(self.run_id, c) if kind == "cell" else wire.pose_sub(self.run_id, c)
            self.rings[k] = self.bus.ring(key)
        gone = [k for k in self.rings if k not in want]
        if gone:
            self.collect()  # keep what already arrived through them
        for k in gone:
            self.rings.pop(k).undeclare()

    def _check_world(self) -> None:
        since = self.world_gone_since
        if since is not None and time.monotonic() - since > self.o.world_grace:
            raise WorldGone(f"the world's liveliness token has been gone for {self.o.world_grace} s")

    # -- joining ---------------------------------------------------------------------
    async def join(self) -> None:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.o.join_timeout
        req = dict(want=self.o.want_id, pid=os.getpid(), host=socket.gethostname()[:128])
        delay = 0.1
        while True:
            self.seq += 1
            replies = await self.bus.get(wire.join_key(self.run_id),
                                         wire.encode("join_request", seq=self.seq, time=time.time(), **req),
                                         timeout=2.0)
            for r in replies:
                if r.kind == "error":
                    continue
                try:
                    rep = wire.decode("join_reply", r.payload)
                    cfg = config_from_mapping(rep["config"], "join reply") if rep["ok"] else None
                except (wire.WireError, ConfigError) as e:
                    self._bad("join_reply", e)
                    continue
                if not rep["ok"]:
                    raise JoinError(f"the world refused us: {rep['error']}")
                self._joined(rep, cfg)
                return
            if loop.time() + delay > deadline:
                raise JoinError(f"no world answered on {wire.join_key(self.run_id)} within {self.o.join_timeout} s")
            await asyncio.sleep(delay)  # the world is not up yet: back off and ask again
            delay = min(2 * delay, 1.0)

    def _joined(self, rep: dict[str, Any], cfg) -> None:
        self.robot = Robot(rep["id"], rep["pos"], cfg, rep["m"])
        self.stats.id = rep["id"]
        self.cell_size = rep["cell_size"]
        self.sensing_range = cfg.robot.sensing_range
        self.focus_radius = cfg.robot.sensing_range + cfg.robot.step * (1.0 + 1e-6)
        self.pose_deadline = rep["pose_deadline"]
        self.floor_t = rep["t"]
        self.clock = rep.get("clock", "lockstep")
        self.rate = rep.get("rate", 10.0)
        self.expire = rep.get("expire", 0.5)
        self.relay = rep.get("relay", False)  # realtime: the others' poses come in the cell states
        log.info("joined as robot %d at %s, method %s, m=%d", rep["id"], rep["pos"], cfg.run.method, rep["m"])
        warm_up(cfg)

    # -- inbound ---------------------------------------------------------------------
    def _dispatch(self, item: Sample) -> None:
        self.stats.deliveries += 1
        try:
            key = self.keys.parse(item.key)
        except wire.WireError as e:
            self._bad("key", e)
            return
        try:
            if key.kind == "alive":
                self._liveliness(key, item.kind == "put")
            elif key.kind == "tick":
                msg = wire.decode("tick", item.payload)
                if self.latest_tick is None or msg["t"] > self.latest_tick["t"] or msg["end"]:
                    self.latest_tick = msg
                else:
                    self.stats.stale += 1
            elif key.kind == "respawn":
                self._respawn_order(wire.decode("respawn", item.payload))
            elif key.kind == "cell":
                self._cell(key.args, wire.decode("cell", item.payload))
        except wire.WireError as e:
            self._bad(key.kind, e)

    def collect(self) -> None:
        """Take every cell state waiting in the rings."""
        for ring in list(self.rings.values()):
            for s in ring.drain():
                self.stats.deliveries += 1
                try:
                    k = self.keys.parse(s.key)
                    if k.kind not in ("cell", "pose") or (k.kind == "pose" and self.realtime is None):
                        raise wire.WireError(f"not a key we subscribed to: {s.key!r}")
                except wire.WireError as e:
                    self._bad("key", e)
                    continue
                try:
                    msg = wire.decode(k.kind, s.payload)
                    if k.kind == "pose":
                        if wire.cell_of(msg["pos"], self.cell_size) != k.args[:2]:
                            raise wire.WireError(f"pose at {msg['pos']} on the key of cell {k.args[:2]}")
                        self.realtime.take("pose", k.args, msg)
                    else:
                        self._cell(k.args, msg)
                except wire.WireError as e:
                    self._bad(k.kind, e)

    def _cell(self, cell: tuple[int, int], msg: dict[str, Any]) -> None:
        cx, cy = cell
        if (msg["cx"], msg["cy"]) != (cx, cy):
            raise wire.WireError(f"cell state for {(msg['cx'], msg['cy'])} on the key of cell {cell}")
        size = itertools.repeat(self.cell_size)
        for xy in (msg["robot_xy"], msg["obstacle_xy"]):
            if xy and (set(map(math.floor, map(operator.truediv, xy[0::2], size))) != {cx}
                       or set(map(math.floor, map(operator.truediv, xy[1::2], size))) != {cy}):
                raise wire.WireError(f"cell {cell}: positions outside the cell in {xy!r:.80}")
        if self.realtime is not None:
            self.realtime.take("cell", cell, msg)
            return
        t = msg["t"]
        if not self.floor_t <= t <= self.floor_t + _WINDOW:
            self.stats.stale += 1
            return
        frame = self.snaps.setdefault(t, {})
        if cell in frame:
            self.stats.duplicate += 1
            return
        frame[cell] = msg

    def _liveliness(self, key: wire.Key, alive: bool) -> None:
        role, _ = key.args
        if role == "world":
            self.world_gone_since = None if alive else time.monotonic()

    def _respawn_order(self, msg: dict[str, Any]) -> None:
        if msg["id"] != self.robot.id:
            raise wire.WireError(f"respawn order for robot {msg['id']} on our key")
        self._apply_respawn(msg["t"], msg["pos"])
        self._send(wire.ready_key(self.run_id, self.robot.id), "ready", t=msg["t"], id=self.robot.id)

    def _apply_respawn(self, t: int, pos) -> None:
        if self.respawned_at == t:
            return  # the order and the tick both carry it: apply once
        self.respawned_at = t
        self.robot.respawn(pos)
        self.stats.lives += 1
        self._focus(self.robot.pos)

    # -- waiting ---------------------------------------------------------------------
    def _newer(self, t: int) -> bool:
        tick = self.latest_tick
        return tick["t"] > t or tick["end"]

    async def _until(self, done, deadline: float, poll: bool) -> bool:
        """Handle inbox items (and, with poll, re-drain the rings with a short backoff)
        until done() or the loop clock passes deadline."""
        loop = asyncio.get_running_loop()
        step = _POLL[0]
        while not done():
            self._check_world()
            now = loop.time()
            if now >= deadline:
                return False
            until = min(deadline, now + (step if poll else 1.0))  # wake up to check the world
            await self.inbox.wait(until)
            for item in self.inbox.drain():
                self._dispatch(item)
            if poll:
                self.collect()
                step = min(2 * step, _POLL[1])
        return True

    # -- the run ---------------------------------------------------------------------
    async def run(self) -> str:
        """Join, then follow the world's ticks until the end. Returns the exit reason."""
        bus, run = self.bus, self.run_id
        bus.watch_liveliness(wire.alive_sub(run, "world"), self.inbox)
        await self.join()
        rid = self.robot.id
        # realtime: only the tick's `end` matters, read once per period (no wake-up per tick)
        bus.subscribe(wire.tick_key(run), self.inbox, urgent=self.clock == "lockstep")
        bus.subscribe(wire.respawn_key(run, rid), self.inbox)
        self._focus(self.robot.pos)
        # Declared last: when the world sees it, our subscriptions are already in place.
        bus.declare_token(wire.alive_key(run, "robot", rid))
        if self.clock == "realtime":
            from .realtime import run_realtime

            return await run_realtime(self)
        loop = asyncio.get_running_loop()
        done_t = -1

        def new_tick() -> bool:
            tick = self.latest_tick
            return tick is not None and (tick["t"] > done_t or tick["end"])

        while True:
            if not await self._until(new_tick, loop.time() + self.o.idle_timeout, poll=False):
                return "idle timeout"
            tick = self.latest_tick
            if tick["end"]:
                return "end"
            done_t = tick["t"]
            if not await self._tick(tick):
                return "removed"

    async def _tick(self, tick: dict[str, Any]) -> bool:
        """One tick; False when the world no longer counts us."""
        r, t, loop = self.robot, tick["t"], asyncio.get_running_loop()
        self._tick_c0 = time.thread_time()
        if self.stats.first_tick < 0:
            self._cpu_start = (time.process_time(), time.thread_time())
        self.floor_t = t
        for k in [k for k in self.snaps if k < t]:
            del self.snaps[k]
        for rid, x, y in tick["respawns"]:
            if rid == r.id:  # normally done already, on the respawn order
                self._apply_respawn(t, (x, y))
        occupied: dict[tuple[int, int], tuple[list[int], list[int]]] = {}
        mine = None
        for cx, cy, rob, obs in tick["cells"]:
            occupied[(cx, cy)] = (rob, obs)
            if mine is None and r.id in rob:
                mine = (cx, cy)
        if mine is None:
            if self.was_member:
                log.warning("tick %d: the world no longer counts robot %d", t, r.id)
                return False
            return True  # joined mid-run, not active yet
        self.was_member = True
        self.collect()
        frame = self.snaps.setdefault(t, {})
        deadline = loop.time() + self.pose_deadline
        # where the world says we are (our move, or where we were if it was not accepted)
        if not await self._until(lambda: mine in frame or self._newer(t), deadline, poll=True):
            self.stats.pose_timeouts += 1
            return True  # we do not know where we are: sit this tick out (the world holds us)
        if self._newer(t):
            self.stats.skipped += 1  # the world moved on without us; follow it
            return True
        state = frame[mine]
        k = state["robots"].index(r.id) if r.id in state["robots"] else None
        if k is None:  # the tick puts us in this cell, its state does not: garbage
            self._bad("cell", wire.WireError(f"tick {t}: robot {r.id} missing from the state of cell {mine}"))
            self.stats.pose_timeouts += 1
            return True
        r.place(state["robot_xy"][2 * k:2 * k + 2])
        need = [c for c in wire.cells_covering(r.pos, self.sensing_range, self.cell_size) if c in occupied]
        if not await self._until(lambda: all(c in frame for c in need) or self._newer(t), deadline, poll=True):
            self.stats.pose_timeouts += 1  # go on with what arrived
        if self._newer(t):
            self.stats.skipped += 1
            return True
        ids: list[int] = []
        xy: list[float] = []
        oids: list[int] = []
        oxy: list[float] = []
        for c in need:
            msg = frame.get(c)
            if msg is not None:
                ids += msg["robots"]
                xy += msg["robot_xy"]
                oids += msg["obstacles"]
                oxy += msg["obstacle_xy"]
        c0 = time.thread_time()
        new = r.step_flat(t, ids, xy, oids, oxy)
        c1 = time.thread_time()
        self._note_sensed(t)
        if self.stats.first_tick < 0:
            self.stats.first_tick = t
        self.stats.last_tick = t
        self._focus(r.last_pos)
        c2 = time.thread_time()
        self._send(wire.move_key(self.run_id, r.id), "move", t=t, id=r.id, pos=[float(new[0]), float(new[1])])
        c3 = time.thread_time()
        cpu = self.stats.cpu
        cpu["step"] = cpu.get("step", 0.0) + c1 - c0
        cpu["focus"] = cpu.get("focus", 0.0) + c2 - c1
        cpu["send"] = cpu.get("send", 0.0) + c3 - c2
        cpu["tick_before_step"] = cpu.get("tick_before_step", 0.0) + c0 - self._tick_c0
        self.stats.ticks += 1
        return True

    def note_sensed_at(self, now: float, ids) -> None:
        """Realtime: when (wall clock) each robot's pose was last used."""
        for rid in ids:
            self.stats.sensed_time[str(rid)] = round(now, 4)

    def _note_sensed(self, t: int) -> None:
        sensed = self.stats.sensed
        for rid in self.robot.last_sensed:
            k = str(rid)
            span = sensed.get(k)
            if span is None:
                sensed[k] = [t, t]
            else:
                span[1] = t

    def write_stats(self, reason: str) -> None:
        self.stats.exit = reason
        if self.faults is not None:
            self.stats.faults = self.faults.as_dict()
        if getattr(self, "_cpu_start", None) is not None:
            self.stats.cpu["process"] = time.process_time() - self._cpu_start[0]
            self.stats.cpu["loop_thread"] = time.thread_time() - self._cpu_start[1]
        self.stats.cpu = {k: round(v, 4) for k, v in self.stats.cpu.items()}
        self.stats.inbox_overflow = self.inbox.overflow
        if self.o.stats_dir is not None and self.stats.id >= 0:
            self.o.stats_dir.mkdir(parents=True, exist_ok=True)
            (self.o.stats_dir / f"agent-{self.stats.id}.json").write_text(json.dumps(asdict(self.stats)))

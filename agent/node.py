"""One robot as an asyncio process: join, sense through cell keys, decide, move.

Everything that arrives (ticks, poses, obstacle states, respawn orders, liveliness) lands
in one inbox and is handled by one task, so the robot's state needs no locks. The
protocol is in docs/protocol.md; the decision itself is agent/robot.py.
"""

from __future__ import annotations

import asyncio
import json
import logging
import os
import socket
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from core import wire
from core.bus import Bus, Inbox, Sample
from core.params import ConfigError, config_from_mapping

from .robot import Robot, warm_up

__all__ = ["AgentNode", "AgentOptions", "JoinError", "WorldGone"]

log = logging.getLogger("agent")
_WINDOW = 3  # accept poses/obstacles for ticks t .. t + _WINDOW (others are stale)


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
    pose_timeouts: int = 0  # ticks where some expected pose/obstacle never came
    malformed: int = 0
    stale: int = 0
    duplicate: int = 0
    lives: int = 1
    exit: str = ""
    inbox_overflow: int = 0


class _Frame:
    """What arrived for one tick: robot and obstacle positions by id."""

    __slots__ = ("obstacles", "robots")

    def __init__(self) -> None:
        self.robots: dict[int, np.ndarray] = {}
        self.obstacles: dict[int, np.ndarray] = {}


class AgentNode:
    def __init__(self, opts: AgentOptions, bus: Bus) -> None:
        self.o = opts
        self.bus = bus
        self.run_id = wire.check_run_id(opts.run)
        self.inbox = Inbox()
        self.stats = AgentStats(pid=os.getpid())
        self.seq = 0
        self.robot: Robot | None = None
        self.frames: dict[int, _Frame] = {}
        self.floor_t = 0  # messages for ticks below this are stale
        self.latest_tick: dict[str, Any] | None = None
        self.respawned_at: int | None = None
        self.dead: set[int] = set()
        self.world_gone_since: float | None = None
        self.cells: dict[tuple[int, int], tuple[Any, Any]] = {}
        self.was_member = False
        self._logged: set[str] = set()

    # -- helpers ---------------------------------------------------------------------
    def _send(self, key: str, kind: str, **fields: Any) -> None:
        self.seq += 1
        self.bus.put(key, wire.encode(kind, seq=self.seq, time=time.time(), **fields))

    def _bad(self, what: str, err: Exception) -> None:
        self.stats.malformed += 1
        if what not in self._logged:
            self._logged.add(what)
            log.warning("dropped a malformed %s message (counting further ones silently): %s", what, err)

    def _focus(self, pos: np.ndarray) -> None:
        """Subscribe to the 3x3 block of cells around pos, release the others.

        Called before the move is sent: the router handles our declarations before our
        move, so before any tick-(t+1) pose another robot can publish (protocol.md).
        """
        want = set(wire.cells_around(wire.cell_of(pos, self.cell_size)))
        for c in list(self.cells):
            if c not in want:
                for h in self.cells.pop(c):
                    h.undeclare()
        for c in want - self.cells.keys():
            self.cells[c] = (self.bus.subscribe(wire.robot_cell_sub(self.run_id, c), self.inbox),
                             self.bus.subscribe(wire.obstacle_cell_sub(self.run_id, c), self.inbox))

    async def _pump(self, done: Callable[[], bool], deadline: float) -> bool:
        loop = asyncio.get_running_loop()
        while not done():
            self._check_world()
            remaining = deadline - loop.time()
            if remaining <= 0:
                return False
            try:
                async with asyncio.timeout(min(remaining, 1.0)):  # wake up to check the world
                    item = await self.inbox.get()
            except TimeoutError:
                continue
            self._dispatch(item)
        return True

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
        self.pose_deadline = rep["pose_deadline"]
        self.floor_t = rep["t"]
        log.info("joined as robot %d at %s, method %s, m=%d", rep["id"], rep["pos"], cfg.run.method, rep["m"])
        warm_up(cfg)

    # -- inbound ---------------------------------------------------------------------
    def _dispatch(self, item: Sample) -> None:
        try:
            key = wire.parse_key(self.run_id, item.key)
        except wire.WireError as e:
            self._bad("key", e)
            return
        try:
            if key.kind == "alive":
                self._liveliness(key, item.kind == "put")
            elif key.kind in ("robot", "obstacle"):
                self._state(key, wire.decode("pose" if key.kind == "robot" else "obstacle", item.payload))
            elif key.kind == "tick":
                msg = wire.decode("tick", item.payload)
                if self.latest_tick is None or msg["t"] > self.latest_tick["t"] or msg["end"]:
                    self.latest_tick = msg
                else:
                    self.stats.stale += 1
            elif key.kind == "respawn":
                self._respawn_order(wire.decode("respawn", item.payload))
        except wire.WireError as e:
            self._bad(key.kind, e)

    def _liveliness(self, key: wire.Key, alive: bool) -> None:
        role, ident = key.args
        if role == "world":
            self.world_gone_since = None if alive else time.monotonic()
        elif role == "robot" and ident.isdigit():
            (self.dead.discard if alive else self.dead.add)(int(ident))

    def _state(self, key: wire.Key, msg: dict[str, Any]) -> None:
        cx, cy, ident = key.args
        if msg["id"] != ident or wire.cell_of(msg["pos"], self.cell_size) != (cx, cy):
            raise wire.WireError(f"{key.kind} payload does not match its key {key}")
        t = msg["t"]
        if not self.floor_t <= t <= self.floor_t + _WINDOW:
            self.stats.stale += 1
            return
        frame = self.frames.setdefault(t, _Frame())
        store = frame.robots if key.kind == "robot" else frame.obstacles
        if ident in store:
            self.stats.duplicate += 1
            return
        store[ident] = np.array(msg["pos"], dtype=float)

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

    # -- the run ---------------------------------------------------------------------
    async def run(self) -> str:
        """Join, then follow the world's ticks until the end. Returns the exit reason."""
        bus, run = self.bus, self.run_id
        bus.watch_liveliness(wire.alive_sub(run, "world"), self.inbox)
        await self.join()
        rid = self.robot.id
        bus.subscribe(wire.tick_key(run), self.inbox)
        bus.subscribe(wire.respawn_key(run, rid), self.inbox)
        bus.watch_liveliness(wire.alive_sub(run, "robot"), self.inbox)
        self._focus(self.robot.pos)
        # Declared last: when the world sees it, our subscriptions are already in place.
        bus.declare_token(wire.alive_key(run, "robot", rid))
        loop = asyncio.get_running_loop()
        done_t = -1

        def new_tick() -> bool:
            tick = self.latest_tick
            return tick is not None and (tick["t"] > done_t or tick["end"])

        while True:
            if not await self._pump(new_tick, loop.time() + self.o.idle_timeout):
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
        self.floor_t = t
        for k in [k for k in self.frames if k < t]:
            del self.frames[k]
        for rid, x, y in tick["place"]:
            if rid == r.id:
                r.place((x, y))
                self._focus(r.pos)
        for rid, x, y in tick["respawns"]:
            if rid == r.id:
                self._apply_respawn(t, (x, y))
        cells = {(cx, cy): (rob, obs) for cx, cy, rob, obs in tick["cells"]}
        mine = wire.cell_of(r.pos, self.cell_size)
        if r.id not in cells.get(mine, ((), ()))[0]:
            if self.was_member:
                log.warning("tick %d: the world no longer counts robot %d", t, r.id)
                return False
            return True  # joined mid-run, not active yet
        self.was_member = True
        self._send(wire.robot_key(self.run_id, mine, r.id), "pose", t=t, id=r.id, pos=[float(r.pos[0]), float(r.pos[1])])
        want_rob: set[int] = set()
        want_obs: set[int] = set()
        for c in wire.cells_around(mine):
            rob, obs = cells.get(c, ((), ()))
            want_rob.update(rob)
            want_obs.update(obs)
        want_rob.discard(r.id)
        frame = self.frames.setdefault(t, _Frame())

        def complete() -> bool:
            newer = self.latest_tick["t"] > t or self.latest_tick["end"]
            return newer or ((want_rob - self.dead) <= frame.robots.keys() and want_obs <= frame.obstacles.keys())

        if not await self._pump(complete, loop.time() + self.pose_deadline):
            self.stats.pose_timeouts += 1
        if self.latest_tick["t"] > t or self.latest_tick["end"]:
            self.stats.skipped += 1  # the world moved on without us; follow it
            return True
        new = r.step(t, frame.robots, frame.obstacles)
        self._focus(new)
        self._send(wire.move_key(self.run_id, r.id), "move", t=t, id=r.id, pos=[float(new[0]), float(new[1])])
        self.stats.ticks += 1
        return True

    def write_stats(self, reason: str) -> None:
        self.stats.exit = reason
        self.stats.inbox_overflow = self.inbox.overflow
        if self.o.stats_dir is not None and self.stats.id >= 0:
            self.o.stats_dir.mkdir(parents=True, exist_ok=True)
            (self.o.stats_dir / f"agent-{self.stats.id}.json").write_text(json.dumps(asdict(self.stats)))

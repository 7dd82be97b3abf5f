"""A robot's session with the run: every message it sends or receives goes through here.

`AgentSession` joins (the join query, then subscriptions, then the liveliness token), keeps
its focus (the view of its own cell), decodes and validates every inbound sample (a malformed one is counted,
logged once per kind and dropped), applies respawn orders, sends moves, readies and poses,
and keeps the robot's counters (`AgentStats`). What a tick or a control period does with
the cell states and poses is its clock's business: the loop beside it (agent/lockstep.py,
agent/realtime.py) registers itself as the session's `sink` and is handed every valid one.

Ticks, respawn orders and the world's liveliness land in one inbox, handled by one task (the
loop's), so no state needs a lock. The world's views (every cell state a robot in that cell
may sense, in one message) wait in one Zenoh ring channel per subscribed view and are drained
(`collect`) when the loop wants them. The protocol is in
docs/protocol.md; the decision itself is agent/robot.py.
"""

from __future__ import annotations

import asyncio
import functools
import logging
import math
import os
import socket
import time
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

from foresight import wire
from foresight.bus import BusLike, Inbox, RingLike, Sample
from foresight.bus.clock import Clock, LoopClock
from foresight.bus.faults import FaultCounters
from foresight.core.errors import ForesightError
from foresight.core.inbound import receive
from foresight.core.nodeopts import AgentOptions
from foresight.core.params import ConfigError
from foresight.rundir import RunDir

from .robot import Robot, warm_up
from .terms import JoinTerms

__all__ = ["AgentSession", "AgentStats", "CellSink", "JoinError", "WorldGone"]

log = logging.getLogger("agent")


class JoinError(ForesightError, RuntimeError):
    """No world answered the join in time, or it refused us (exit code 2)."""

    pass


class WorldGone(ForesightError, RuntimeError):
    """The world's liveliness token stayed gone past the grace period (exit code 3)."""

    pass


@dataclass
class AgentStats:
    """A robot's counters, written as agents/agent-<id>.json when it exits."""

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
    # last clock time its pose was used
    control_rate_hz: float | None = None
    data_age_ms: dict[str, float | None] = field(default_factory=dict)
    data_age_sample: list[float] = field(default_factory=list)
    expired: int = 0
    sensed_time: dict[str, float] = field(default_factory=dict)
    faults: dict[str, int] = field(default_factory=dict)  # injected message faults (foresight.bus.faults)


class CellSink(Protocol):
    """What a loop takes from the session: every valid view and (realtime, direct) pose."""

    def view(self, cell: tuple[int, int], msg: wire.ViewMsg) -> None:
        """A valid view of `cell` (the session checked its cells and positions)."""
        ...

    def pose(self, args: tuple[int, int, int], msg: wire.PoseMsg) -> None:
        """A neighbour's valid pose (realtime, direct poses); args: the key's (cx, cy, id)."""
        ...


class AgentSession:
    """A robot's side of the wire: see the module doc. One event loop: every method runs on it."""

    def __init__(self, opts: AgentOptions, bus: BusLike, clock: Clock | None = None) -> None:
        self.o = opts
        self.bus = bus
        self.clock = clock or LoopClock()  # deadlines, periods, and the `time` stamps we send
        self.run_id = wire.check_run_id(opts.run)
        self.inbox = Inbox()
        self.stats = AgentStats(pid=os.getpid())
        self.keys = wire.KeyCache(self.run_id)
        self.seq = 0
        self.t = 0  # our clock for injected message faults: the tick (lockstep) or the period (realtime)
        self._robot: Robot | None = None  # our controller, made when we join (`joined`)
        self.sink: CellSink | None = None
        self._terms: JoinTerms | None = None  # what the world granted us (`joined`)
        self.latest_tick: wire.TickMsg | None = None
        self.respawned_at: int | None = None
        self.world_gone_since: float | None = None
        self.rings: dict[tuple[str, tuple[int, int]], RingLike] = {}  # ("view" | "pose", cell) -> ring
        self._blocks: dict[tuple[int, int], frozenset[tuple[int, int]]] = {}  # cell -> its view block
        self.faults: FaultCounters | None = None  # counters of a FaultyBus, when faults are injected
        self.cpu_start: tuple[float, float] | None = None  # process and thread CPU when the run started
        self._logged: set[str] = set()

    @property
    def robot(self) -> Robot:
        """Our controller: id, pose, lives, the decision (agent/robot.py); raises before `joined`."""
        if self._robot is None:
            raise RuntimeError("not joined yet: no robot")
        return self._robot

    @property
    def terms(self) -> JoinTerms:
        """The run's geometry, deadline and clock, as the world granted them when we joined;
        raises before `joined`."""
        if self._terms is None:
            raise RuntimeError("not joined yet: no join terms")
        return self._terms

    # -- sending ---------------------------------------------------------------------
    def send(self, key: str, kind: str, drop: bool = False, **fields: Any) -> None:
        """Encode one message of `kind` (next seq, the clock's time) and put it on `key`."""
        self.seq += 1
        self.bus.put(key, wire.encode(kind, seq=self.seq, time=self.clock.now(), **fields), drop)

    def send_move(self, t: int, pos) -> None:
        """Our move for tick t: where we will be at t + 1."""
        rid = self.robot.id
        self.send(wire.move_key(self.run_id, rid), "move", t=t, id=rid, pos=[float(pos[0]), float(pos[1])])

    def send_pose(self, pos) -> None:
        """Realtime: our pose under its cell, dropped under congestion (a newer one follows)."""
        r = self.robot
        self.send(wire.pose_key(self.run_id, wire.cell_of(pos, self.terms.cell_size), r.id), "pose", drop=True,
                  t=self.stats.ticks, id=r.id, pos=[float(pos[0]), float(pos[1])], life=r.lives)

    def malformed(self, what: str, err: Exception) -> None:
        """Count a malformed inbound message; log the first of each kind."""
        self.stats.malformed += 1
        if what not in self._logged:
            self._logged.add(what)
            log.warning("dropped a malformed %s message (counting further ones silently): %s", what, err)

    # -- joining ---------------------------------------------------------------------
    async def join(self, answer: JoinTerms | None = None) -> None:
        """Ask the world for an id until it answers (or take `answer`, the terms an earlier
        session got: `ask`), then declare our subscriptions (focus around our spawn pose)
        and, last, our liveliness token."""
        bus, run = self.bus, self.run_id
        bus.watch_liveliness(wire.alive_sub(run, "world"), self.inbox)
        self.joined(answer or await self.ask())
        rid = self.robot.id
        # realtime: only the tick's `end` matters, read once per period (no wake-up per tick)
        bus.subscribe(wire.tick_key(run), self.inbox, urgent=self.terms.clock == "lockstep")
        bus.subscribe(wire.respawn_key(run, rid), self.inbox)
        self.focus(self.robot.pos)
        # Declared last: when the world sees it, our subscriptions are already in place.
        bus.declare_token(wire.alive_key(run, "robot", rid))

    async def ask(self) -> JoinTerms:
        """The join query, asked until the world answers: the terms of its accepted reply."""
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
                    terms = JoinTerms.from_reply(rep) if rep["ok"] else None
                except (wire.WireError, ConfigError) as e:
                    self.malformed("join_reply", e)
                    continue
                if terms is None:
                    raise JoinError(f"the world refused us: {rep['error']}")
                return terms
            if loop.time() + delay > deadline:
                raise JoinError(f"no world answered on {wire.join_key(self.run_id)} within {self.o.join_timeout} s")
            await asyncio.sleep(delay)  # the world is not up yet: back off and ask again
            delay = min(2 * delay, 1.0)

    def joined(self, terms: JoinTerms) -> None:
        """Take the terms the world granted: our id, pose, the run's parameters and clock."""
        cfg = terms.cfg
        self._terms = terms
        self._robot = Robot(terms.id, terms.pos, cfg, terms.m)
        self.stats.id = terms.id
        self.t = terms.t
        log.info("joined as robot %d at %s, method %s, m=%d", terms.id, list(terms.pos), cfg.run.method, terms.m)
        warm_up(cfg)

    # -- focus -----------------------------------------------------------------------
    def focus(self, *positions: Any) -> None:
        """Subscribe to the views of the cells of `positions`, release the others.

        Called before the move (or the ready, or the token) is sent, with where the world
        has us now and where we move to: the world puts us at one of the two next (our move,
        or where we are if the move is not accepted), and the view of that cell holds every
        cell state we may need there; the router handles our declarations before our move,
        so before the next tick's views (protocol.md, section 8). Realtime without relay,
        also the others' pose keys in the cells within sensing range + one step of the last
        position. New subscriptions are declared before old ones are released.
        """
        terms = self.terms
        size = terms.cell_size
        want = {("view", wire.cell_of(p, size)) for p in positions}
        if terms.direct_poses:  # read the others' own poses, per cell
            want |= {("pose", c) for c in wire.cells_covering(positions[-1], terms.focus_radius, size)}
        for k in want - self.rings.keys():
            kind, c = k
            key = wire.view_key(self.run_id, c) if kind == "view" else wire.pose_sub(self.run_id, c)
            self.rings[k] = self.bus.ring(key)
        if len(want) == len(self.rings):
            return
        gone = [k for k in self.rings if k not in want]
        self.collect()  # keep what already arrived through them
        for k in gone:
            self.rings.pop(k).undeclare()

    # -- inbound ---------------------------------------------------------------------
    def _sink(self) -> CellSink:
        if self.sink is None:
            raise RuntimeError("no loop registered as the agent session's sink")
        return self.sink

    def dispatch(self, item: Sample) -> None:
        """One inbox item: a tick, a respawn order, the world's liveliness (or garbage)."""
        self.stats.deliveries += 1
        receive(self.keys, item.key, lambda key: self._inbound(key, item), self.malformed)

    def _inbound(self, key: wire.Key, item: Sample) -> None:
        if key.kind == "alive":
            if key.args[0] == "world":
                self.world_gone_since = None if item.kind == "put" else self.clock.now()
        elif key.kind == "tick":
            msg = wire.decode("tick", item.payload)
            if self.latest_tick is None or msg["t"] > self.latest_tick["t"] or msg["end"]:
                self.latest_tick = msg
            else:
                self.stats.stale += 1
        elif key.kind == "respawn":
            self._respawn_order(wire.decode("respawn", item.payload))

    def dispatch_all(self) -> None:
        """Handle everything queued in the inbox now."""
        for item in self.inbox.drain():
            self.dispatch(item)

    def collect(self) -> None:
        """Take every view (and pose) waiting in the rings, handing the valid ones to the sink."""
        for ring in list(self.rings.values()):
            for s in ring.drain():
                self.stats.deliveries += 1
                receive(self.keys, s.key, functools.partial(self._drained, payload=s.payload), self.malformed)

    def _drained(self, key: wire.Key, payload: bytes) -> None:
        if key.kind == "view":
            self._view(key.args, wire.decode("view", payload))
        elif key.kind == "pose" and self.terms.direct_poses:
            msg = wire.decode("pose", payload)
            if wire.cell_of(msg["pos"], self.terms.cell_size) != key.args[:2]:
                raise wire.WireError(f"pose at {msg['pos']} on the key of cell {key.args[:2]}")
            self._sink().pose(key.args, msg)
        else:
            raise wire.WireError(f"not a key we subscribed to: {key!r}")

    def _view(self, cell: tuple[int, int], msg: wire.ViewMsg) -> None:
        """A view must be the one of its key's cell, hold only cells of that cell's view block,
        and every position in it must lie in the cell it is listed in."""
        if (msg["cx"], msg["cy"]) != cell:
            raise wire.WireError(f"view of {(msg['cx'], msg['cy'])} on the key of cell {cell}")
        terms = self.terms
        block = self._blocks.get(cell)
        if block is None:
            if len(self._blocks) > 1024:
                self._blocks.clear()
            block = self._blocks[cell] = frozenset(wire.view_block(cell, terms.sensing_range, terms.cell_size))
        size, floor = terms.cell_size, math.floor
        # unpacked, not read by name: every robot runs this for every cell of every view
        # (a CellState's fields in order, checked by mypy all the same)
        for cx, cy, _, rxy, _, oxy in msg["cells"]:
            if (cx, cy) not in block:
                raise wire.WireError(f"view of {cell}: cell {(cx, cy)} is not in its block")
            # floor(v / size) is monotonic in v: the extremes decide for every position between
            for xy in (rxy, oxy):
                if xy and (floor(min(xs := xy[0::2]) / size) != cx or floor(max(xs) / size) != cx
                           or floor(min(ys := xy[1::2]) / size) != cy or floor(max(ys) / size) != cy):
                    raise wire.WireError(f"view of {cell}: positions outside cell {(cx, cy)} in {xy!r:.80}")
        self._sink().view(cell, msg)

    def check_world(self) -> None:
        """Raise WorldGone once the world's token has been gone for the grace period."""
        since = self.world_gone_since
        if since is not None and self.clock.now() - since > self.o.world_grace:
            raise WorldGone(f"the world's liveliness token has been gone for {self.o.world_grace} s")

    def _respawn_order(self, msg: wire.RespawnMsg) -> None:
        if msg["id"] != self.robot.id:
            raise wire.WireError(f"respawn order for robot {msg['id']} on our key")
        self.apply_respawn(msg["t"], msg["pos"])
        self.send(wire.ready_key(self.run_id, self.robot.id), "ready", t=msg["t"], id=self.robot.id)

    def apply_respawn(self, t: int, pos) -> None:
        """A new life at pos from tick t (the order and the tick both carry it: applied once)."""
        if self.respawned_at == t:
            return
        self.respawned_at = t
        self.robot.respawn(pos)
        self.stats.lives += 1
        self.focus(self.robot.pos)

    # -- the record ------------------------------------------------------------------
    def add_cpu(self, phase: str, seconds: float) -> None:
        """Add `seconds` of loop-thread CPU to `phase` of the stats."""
        self.stats.cpu[phase] = self.stats.cpu.get(phase, 0.0) + seconds

    def write_stats(self, reason: str) -> None:
        """Close the counters with the exit reason and CPU totals; write them to the stats
        directory (atomically) when there is one and we joined."""
        self.stats.exit = reason
        if self.faults is not None:
            self.stats.faults = self.faults.as_dict()
        if self.cpu_start is not None:
            self.stats.cpu["process"] = time.process_time() - self.cpu_start[0]
            self.stats.cpu["loop_thread"] = time.thread_time() - self.cpu_start[1]
        self.stats.cpu = {k: round(v, 4) for k, v in self.stats.cpu.items()}
        self.stats.inbox_overflow = self.inbox.overflow
        if self.o.stats_dir is not None and self.stats.id >= 0:
            RunDir.write_agent(self.o.stats_dir, self.stats.id, asdict(self.stats))  # atomically

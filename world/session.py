"""The world's session with the run: every message it sends or receives goes through here.

`WorldSession` declares the world's subscriptions, queryables and token, decodes and
validates every inbound sample (a malformed one is counted, logged once per kind and
dropped) and hands it on, and publishes cell states, ticks, respawn orders and events. Beside
it: who takes part (joins granted, liveliness, losses) is its `roster` (world/roster.py), the
events it published are its `event_log` (world/eventlog.py, served to queries here) and its
`record` (world/record.py), what it counts and reports is world/summary.py. What a tick or a
period does with the robots' moves and poses is its clock's business: the loop beside it
(world/lockstep.py, world/realtime.py) registers itself as the session's `sink`.

Everything arrives in one inbox and is handled by one task (the loop's, through `pump`), so
nothing needs a lock. The protocol is docs/protocol.md; the arithmetic is world/sim.py.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np

from foresight import wire
from foresight.bus import BusLike, Inbox, IncomingQuery, Sample
from foresight.bus.clock import Clock, LoopClock, wait_inbox
from foresight.core.inbound import receive
from foresight.core.nodeopts import WorldOptions
from foresight.core.params import Config

from .eventlog import EventLog
from .record import WorldRecord
from .roster import Roster
from .sim import WorldSim
from .summary import Counters, world_summary

__all__ = ["Counters", "MoveSink", "WorldSession"]

log = logging.getLogger("world")
# one occupied cell's (robot ids, robot_xy, obstacle ids, obstacle_xy), as publish_cells groups them
Occupants = tuple[list[int], list[float], list[int], list[float]]


class MoveSink(Protocol):
    """What a loop takes from the session: robots' moves (lockstep) and poses (realtime)."""

    def move(self, rid: int, msg: wire.MoveMsg) -> None:
        """Robot rid's move (lockstep), valid on the wire."""
        ...

    def pose(self, args: tuple[int, int, int], msg: wire.PoseMsg) -> None:
        """A robot's pose (realtime); args: the key's (cx, cy, id)."""
        ...

    def forget(self, rid: int) -> None:
        """Robot rid is no longer part of the run."""
        ...


class WorldSession:
    """The world's side of the wire: see the module doc."""

    def __init__(self, opts: WorldOptions, bus: BusLike, cfg: Config, clock: Clock | None = None) -> None:
        self.o = opts
        self.bus = bus
        self.cfg = cfg
        self.clock = clock or LoopClock()  # deadlines, periods, and the `time` stamps we send
        self.run_id = wire.check_run_id(opts.run)
        self.sim = WorldSim(cfg)
        self.cell_size = opts.cell_size or cfg.robot.sensing_range * (1.0 + 1e-6)
        self.inbox = Inbox()
        self.c = Counters()
        self.seqs = wire.SeqTracker()
        self.keys = wire.KeyCache(self.run_id)
        self.keys_join, self.keys_log = wire.join_key(self.run_id), wire.event_log_key(self.run_id)
        self.seq = 0
        self.roster = Roster(self.sim, opts, cfg, self.clock, self.c, self)
        self.record = WorldRecord(opts.out)
        self.event_log = EventLog()
        self.sink: MoveSink | None = None
        self._blocks: dict[tuple[int, int], list[tuple[int, int]]] = {}  # cell -> its view block
        self.reply_extra: dict[str, Any] = ({"clock": "realtime", "rate": opts.rate, "expire": opts.expire,
                                             "relay": opts.relay} if opts.clock == "realtime" else {})

    # -- sending ---------------------------------------------------------------------
    def send(self, key: str, kind: str, drop: bool = False, **fields: Any) -> None:
        """Encode one message of `kind` (next seq, the clock's time) and put it on `key`."""
        self.seq += 1
        self.bus.put(key, wire.encode(kind, seq=self.seq, time=self.clock.now(), **fields), drop)

    def event(self, kind: wire.EventKind, **fields: Any) -> None:
        """Publish an event and keep it: its fields in the record, its payload in the event log."""
        self.seq += 1
        payload = wire.encode(kind, seq=self.seq, time=self.clock.now(), **fields)
        self.record.event(kind, fields)
        self.event_log.append(kind, payload)
        self.bus.put(wire.event_key(self.run_id, kind), payload)

    def send_tick(self, t: int, cells: list[list[Any]], respawns: list[list[Any]], end: bool = False,
                  drop: bool = False) -> None:
        """Put tick t: its occupied cells and respawns; end=True ends the run."""
        self.send(wire.tick_key(self.run_id), "tick", drop=drop, t=t, end=end, cells=cells, respawns=respawns)

    def order_respawn(self, t: int, rid: int, pos: Sequence[float]) -> None:
        """Order robot rid's new life at pos from tick t (it answers with a ready)."""
        self.send(wire.respawn_key(self.run_id, rid), "respawn", t=t, id=rid, pos=list(pos))

    def malformed(self, what: str, err: Exception) -> None:
        """Count a malformed inbound message; log the first of each kind."""
        self.c.malformed += 1
        if what not in self.c.logged:  # log once per kind of garbage
            self.c.logged.add(what)
            log.warning("dropped a malformed %s message (counting further ones silently): %s", what, err)

    def publish_cells(self, t: int, robots: bool = True, drop: bool = False,
                      times: dict[int, float] | None = None) -> list[list[Any]]:
        """The state at t: one `view` message per cell holding a robot (the states of the
        occupied cells of its view block), and with `cell_states` also one `cell` message
        per occupied cell, ascending (cx, cy) both; returns the tick's `cells` list.
        robots=False (realtime without relay): the states carry the obstacles only, only
        cells with obstacles are in them (and get a `cell` message), and a view with none
        is not sent; the returned list still has the robots. times: robot id -> pose
        sample time, sent as `robot_time`."""
        by_cell = sorted(self._by_cell().items())
        if self.o.cell_states == "on":
            self._put_cell_states(t, by_cell, robots, drop, times)
        # the states as a view carries them: [cx, cy, robots, robot_xy, obstacles, obstacle_xy]
        states: dict[wire.Cell, list[Any]] = {
            c: [c[0], c[1], rob, rxy, obs, oxy] if robots else [c[0], c[1], [], [], obs, oxy]
            for c, (rob, rxy, obs, oxy) in by_cell if robots or obs}
        run, blocks = self.run_id, self._blocks
        for c, (rob, _, _, _) in by_cell:
            if not rob:
                continue
            block = blocks.get(c)
            if block is None:
                block = blocks[c] = wire.view_block(c, self.cfg.robot.sensing_range, self.cell_size)
            inner = [states[b] for b in block if b in states]
            if not inner:
                continue
            extra = {} if times is None else {"robot_time": [[times[i] for i in st[2]] for st in inner]}
            self.send(wire.view_key(run, c), "view", drop=drop, t=t, cx=c[0], cy=c[1], cells=inner, **extra)
        return [[cx, cy, rob, obs] for (cx, cy), (rob, _, obs, _) in by_cell]

    def _by_cell(self) -> dict[wire.Cell, Occupants]:
        """(cx, cy) -> (robot ids, robot_xy, obstacle ids, obstacle_xy) of every occupied cell."""
        sim, size = self.sim, self.cell_size
        by_cell: dict[wire.Cell, Occupants] = {}
        ids = sorted(sim.pos)
        if ids:
            pos = np.array([sim.pos[i] for i in ids], dtype=float)
            cxy = np.floor(pos / size).astype(np.int64).tolist()  # == wire.cell_of, vectorized
            for rid, (x, y), (cx, cy) in zip(ids, pos.tolist(), cxy, strict=True):
                c = by_cell.get((cx, cy)) or by_cell.setdefault((cx, cy), ([], [], [], []))
                c[0].append(rid)
                c[1].extend((x, y))
        if sim.m:
            obs = np.asarray(sim.obstacle_pos, dtype=float)
            cxy = np.floor(obs / size).astype(np.int64).tolist()
            for j, ((x, y), (cx, cy)) in enumerate(zip(obs.tolist(), cxy, strict=True)):
                c = by_cell.get((cx, cy)) or by_cell.setdefault((cx, cy), ([], [], [], []))
                c[2].append(j)
                c[3].extend((x, y))
        return by_cell

    def _put_cell_states(self, t: int, by_cell: list[tuple[wire.Cell, Occupants]], robots: bool, drop: bool,
                         times: dict[int, float] | None) -> None:
        """One `cell` message per occupied cell (for observers: the live view)."""
        for (cx, cy), (rob, rxy, obs_, oxy) in by_cell:
            if robots:
                extra = {} if times is None else {"robot_time": [times[i] for i in rob]}
                self.send(wire.cell_key(self.run_id, (cx, cy)), "cell", drop=drop, t=t, cx=cx, cy=cy,
                          robots=rob, robot_xy=rxy, obstacles=obs_, obstacle_xy=oxy, **extra)
            elif obs_:
                self.send(wire.cell_key(self.run_id, (cx, cy)), "cell", drop=drop, t=t, cx=cx, cy=cy,
                          robots=[], robot_xy=[], obstacles=obs_, obstacle_xy=oxy)

    # -- the run's frame -------------------------------------------------------------
    def declare(self) -> None:
        """Subscriptions (moves or, realtime, poses; readies; the robots' liveliness), the
        join and event log queryables, then the world's token."""
        bus, run = self.bus, self.run_id
        # payloads over the kind's wire limit are dropped in the receive thread, uncopied
        realtime = self.o.clock == "realtime"
        bus.subscribe(wire.pose_all(run) if realtime else wire.move_sub(run), self.inbox, urgent=False,
                      max_payload=wire.SCHEMAS["pose" if realtime else "move"][0])
        bus.subscribe(wire.ready_sub(run), self.inbox, urgent=False, max_payload=wire.SCHEMAS["ready"][0])
        bus.watch_liveliness(wire.alive_sub(run, "robot"), self.inbox)
        bus.queryable(wire.join_key(run), self.inbox)
        bus.queryable(wire.event_log_key(run), self.inbox)
        bus.declare_token(wire.alive_key(run, "world", 0))

    async def pump(self, done: Callable[[], bool], until: float, want: Callable[[], int] = lambda: 1) -> bool:
        """Handle inbox items until done() or the clock passes `until`. want(): how many more
        items can make done() true (the loop sleeps until that many are queued, or an urgent
        one arrives: liveliness, a join)."""
        inbox = self.inbox
        while not done():
            in_time = await wait_inbox(inbox, self.clock, until, want())
            for item in inbox.drain():  # at the deadline too: what came in counts
                self.dispatch(item)
            if not in_time:
                return done()
        return True

    async def wait_for_robots(self) -> float:
        """Until all n robots are present, or the startup timeout (the missing ones are then
        recorded as lost, "never joined"); then the run starts. Returns the seconds waited."""
        sim, n = self.sim, self.sim.n
        t0 = self.clock.now()
        if not await self.pump(lambda: len(sim.pos) >= n, t0 + self.o.startup_timeout):
            log.warning("startup: %d of %d robots after %.0f s; starting without the rest",
                        len(sim.pos), n, self.o.startup_timeout)
            self.roster.never_joined()
        startup = self.clock.now() - t0
        sim.start()
        self.record.frames.append(sim.positions(n))
        return startup

    def summary(self, startup: float, run_seconds: float, extra: dict[str, Any]) -> dict[str, Any]:
        """world.json (world/summary.py); extra: the loop's own figures."""
        return world_summary(self, startup, run_seconds, extra)

    # -- inbound ---------------------------------------------------------------------
    def _sink(self) -> MoveSink:
        if self.sink is None:
            raise RuntimeError("no loop registered as the world session's sink")
        return self.sink

    def dispatch(self, item: Any) -> None:
        """One inbox item: a join or event log query, a move, a pose, a ready, a robot's
        liveliness (or garbage)."""
        if isinstance(item, IncomingQuery):
            try:
                if item.key == self.keys_join:
                    self._answer_join(item)
                elif item.key == self.keys_log:
                    self._answer_log(item)
                else:  # a wildcard reaching both queryables: neither is answered
                    self.c.unexpected += 1
            finally:
                item.close()
            return
        assert isinstance(item, Sample)
        receive(self.keys, item.key, lambda key: self._inbound(key, item), self.malformed)

    def _inbound(self, key: wire.Key, item: Sample) -> None:
        if key.kind == "alive":
            role, ident = key.args
            if role == "robot":
                self.roster.liveliness(ident, item.kind == "put")
        elif key.kind == "move":
            msg = wire.decode("move", item.payload)
            if msg["id"] != key.args[0]:
                raise wire.WireError(f"move on key of robot {key.args[0]} claims id {msg['id']}")
            self._sink().move(key.args[0], msg)
        elif key.kind == "pose":
            pose = wire.decode("pose", item.payload)
            if pose["id"] != key.args[2] or wire.cell_of(pose["pos"], self.cell_size) != key.args[:2]:
                raise wire.WireError(f"pose of robot {pose['id']} at {pose['pos']} on the key of {key.args}")
            self._sink().pose(key.args, pose)
        elif key.kind == "ready":
            ready = wire.decode("ready", item.payload)
            if not (ready["id"] == key.args[0] and self.roster.ready(ready["id"], ready["t"])):
                self.c.stale += 1
        else:
            self.c.unexpected += 1

    def forget(self, rid: int) -> None:
        """Robot rid has left the run (the roster's call): its loop state and its seqs go."""
        self._sink().forget(rid)
        self.seqs.forget([("robot", rid)])

    def _answer_log(self, q: IncomingQuery) -> None:
        """One page of the event log (docs/protocol.md, "The event log"); a malformed query
        is counted and gets no reply."""
        try:
            req = wire.decode("event_query", q.payload)
        except wire.WireError as e:
            self.malformed("event_query", e)
            return
        self.seq += 1
        page = self.event_log.page(req)
        q.reply(self.keys_log, wire.encode("event_page", seq=self.seq, time=self.clock.now(), **page))

    def _answer_join(self, q: IncomingQuery) -> None:
        def reply(ok: bool, error: str = "", rid: int = 0, pos: Sequence[float] | np.ndarray = (0.0, 0.0)) -> None:
            self.seq += 1
            q.reply(wire.join_key(self.run_id), wire.encode(
                "join_reply", seq=self.seq, time=self.clock.now(), ok=ok, error=error, id=rid,
                pos=[float(pos[0]), float(pos[1])], t=self.sim.t + int(self.sim.started),
                m=self.sim.m, cell_size=self.cell_size, config=self.cfg.to_dict(),
                pose_deadline=self.o.pose_deadline, steps=self.cfg.run.steps, **self.reply_extra))
        try:
            req = wire.decode("join_request", q.payload)
        except wire.WireError as e:
            self.malformed("join_request", e)
            reply(False, f"malformed join request: {e}")
            return
        try:
            rid, pos = self.roster.grant(req["want"])
        except ValueError as e:
            reply(False, str(e))
            return
        log.info("robot %d joins (pid %d on %s) at %s", rid, req["pid"], req["host"], pos)
        reply(True, rid=rid, pos=pos)

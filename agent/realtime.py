"""A robot on the realtime clock: its own wall-clock period, samples with their sender time.

Every period (1 / rate, default 10 Hz, on absolute deadlines so it does not drift) the
robot drains what came in — the world's states per cell (obstacles, and with relay the
other robots' newest poses) or, without relay, the other robots' own pose messages per
cell, each pose stamped with its sender's clock — keeps the newest pose of every
neighbour and forgets those not heard from for `expire` seconds (and ignores those the
world no longer counts, per its latest tick), records a new obstacle
sample with its own time, decides, moves, and publishes its pose under its cell.

Times are converted to steps as seconds × rate, so the predictor (core.memory,
core.prediction) sees the real, irregular sample times on the scale of its parameters.
The robot reports its achieved control rate and the age of the data it decided on
(now - sample time of every neighbour pose and obstacle state it used), p50 / p99.
"""

from __future__ import annotations

import asyncio
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from core import wire

if TYPE_CHECKING:
    from .node import AgentNode

__all__ = ["run_realtime"]

_AGES = 4096  # ages kept per robot for the percentiles (a ring of the newest)


class _Realtime:
    def __init__(self, node: AgentNode) -> None:
        self.node = node
        self.nbrs: dict[int, tuple[float, list[float]]] = {}  # id -> (sample time, pos)
        self.obs: tuple[int, float, dict[int, list[float]]] | None = None  # newest world period: k, time, states
        self.obs_used = -1.0  # sample time of the last obstacle state recorded
        self.ages: list[float] = []
        self.expired = 0
        self.members: set[int] = set()  # the robots the world counted at its latest tick

    def take(self, kind: str, args: tuple, msg: dict[str, Any]) -> None:
        """A drained sample (on the loop): keep the newest per sender."""
        if kind == "pose":
            rid = args[2]
            if msg["id"] != rid:
                raise wire.WireError(f"pose of robot {msg['id']} on the key of robot {rid}")
            old = self.nbrs.get(rid)
            if old is None or msg["time"] > old[0]:
                self.nbrs[rid] = (msg["time"], msg["pos"])
        elif kind == "cell" and msg["robots"]:  # relayed by the world, with their sample times
            times = msg.get("robot_time") or [msg["time"]] * len(msg["robots"])
            xy = msg["robot_xy"]
            too_old = time.time() - self.node.expire  # a silent robot's pose, relayed again
            for i, (rid, t) in enumerate(zip(msg["robots"], times, strict=True)):
                old = self.nbrs.get(rid)
                if t >= too_old and (old is None or t > old[0]):
                    self.nbrs[rid] = (t, xy[2 * i:2 * i + 2])
        if kind == "cell" and msg["obstacles"]:
            k = msg["t"]  # the world period: its cells make one sample, timed by the first
            if self.obs is None or k > self.obs[0]:
                self.obs = (k, msg["time"], {})
            if k == self.obs[0]:
                ids, xy = msg["obstacles"], msg["obstacle_xy"]
                self.obs[2].update({j: xy[2 * i:2 * i + 2] for i, j in enumerate(ids)})

    def control(self) -> None:
        node, r = self.node, self.node.robot
        now = time.time()
        rate = node.rate
        for rid in [k for k, (t, _) in self.nbrs.items() if now - t > node.expire]:
            del self.nbrs[rid]  # not heard from: gone, stopped, or out of our cells
            self.expired += 1
        if self.obs is not None and self.obs[1] > self.obs_used:
            _, t_obs, states = self.obs
            r.observe(t_obs * rate, *r.obstacle_arrays(states))
            self.obs_used = t_obs
        # a neighbour the world has dropped (silent too long) may wake up and talk again:
        # only robots the world still counts are sensed
        ids = sorted(k for k in self.nbrs if k != r.id and k in self.members)
        nbr = np.array([self.nbrs[k][1] for k in ids], dtype=float).reshape(len(ids), 2)
        new = r.decide(now * rate, ids, nbr)
        used = set(r.last_sensed)
        ages = [now - self.nbrs[k][0] for k in ids if k in used]
        if self.obs is not None and r.seen.any():
            ages.append(now - self.obs_used)
        self.ages.extend(ages)
        if len(self.ages) > 2 * _AGES:
            del self.ages[:-_AGES]
        node.note_sensed_at(now, used)
        node._focus(new)
        node._send(wire.pose_key(node.run_id, wire.cell_of(new, node.cell_size), r.id), "pose", drop=True,
                   t=node.stats.ticks, id=r.id, pos=[float(new[0]), float(new[1])], life=r.lives)
        node.stats.ticks += 1


async def run_realtime(node: AgentNode) -> str:
    """The control loop after joining (the node's subscriptions and token are in place)."""
    rt = node.realtime = _Realtime(node)
    loop = asyncio.get_running_loop()
    started = False
    seen_t = -1
    period = 1.0 / node.rate
    due = loop.time()
    t_start = None
    try:
        while True:
            while True:  # orders (respawns), the end and the world's liveliness, until due
                for item in node.inbox.drain():
                    node._dispatch(item)
                node._check_world()
                tick = node.latest_tick
                if tick is not None and tick["end"]:
                    return "end"
                if tick is not None and tick["t"] != seen_t:
                    seen_t = tick["t"]
                    rt.members = {i for _, _, rob, _ in tick["cells"] for i in rob}
                    member = node.robot.id in rt.members
                    if node.was_member and not member:
                        return "removed"  # dropped by the world (we were silent too long)
                    node.was_member = node.was_member or member
                    if not started:
                        started = True  # the world's first period: the run is on
                        # spread the robots' phases over the period (no burst of 80 at once)
                        due = loop.time() + period * ((node.robot.id * 0.6180339887) % 1.0)
                        t_start = time.monotonic()
                if started and loop.time() >= due:
                    break
                until = due if started else loop.time() + node.o.idle_timeout
                if not await node.inbox.wait(until) and not started:
                    return "idle timeout"
            node.floor_t = node.stats.ticks  # the clock of injected message faults: our periods
            node.collect()
            c0 = time.thread_time()
            rt.control()
            cpu = node.stats.cpu
            cpu["step"] = cpu.get("step", 0.0) + time.thread_time() - c0
            due += period
            if loop.time() > due + period:  # fell behind by a whole period: do not burst
                due = loop.time() + period
                node.stats.skipped += 1
    finally:
        if t_start is not None:
            elapsed = time.monotonic() - t_start
            node.stats.control_rate_hz = round(node.stats.ticks / elapsed, 3) if elapsed > 0 else None
        ys = sorted(rt.ages)
        if ys:
            node.stats.data_age_ms = {q: round(1e3 * ys[min(len(ys) - 1, int(f * len(ys)))], 3)
                                      for q, f in (("p50", 0.5), ("p99", 0.99))}
            node.stats.data_age_sample = [round(x, 5) for x in ys[:: max(1, len(ys) // 200)]]
        node.stats.expired = rt.expired

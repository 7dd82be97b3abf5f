"""One robot as an asyncio process, wired up: a bus (with injected faults, if any), the
session that owns its wire traffic (agent/session.py), and the loop of the run's clock
beside it (agent/lockstep.py or agent/realtime.py), as a ROS 2 demo node wires a node.

Exit reasons: "end" (the run ended), "removed" (the world dropped us), "idle timeout";
JoinError and WorldGone are raised. Counters are written on every way out.
"""

from __future__ import annotations

import json

from foresight.bus import BusLike
from foresight.bus.clock import Clock
from foresight.bus.faults import FaultyBus, windows_from_json
from foresight.core.nodeopts import AgentOptions, NodeOptionsError

from .lockstep import LockstepLoop
from .realtime import RealtimeLoop
from .session import AgentSession, JoinError, WorldGone
from .terms import JoinTerms

__all__ = ["JoinError", "WorldGone", "ask_to_join", "fault_windows", "run_agent"]


def fault_windows(opts: AgentOptions):
    """The message-fault windows and seed of --faults-json (([], 0) without)."""
    if opts.faults is None:
        return [], 0
    try:
        return windows_from_json(json.loads(opts.faults))
    except (ValueError, TypeError) as e:
        raise NodeOptionsError(f"faults (--faults-json): {e}") from None


async def ask_to_join(opts: AgentOptions, bus: BusLike) -> JoinTerms:
    """Only the join query, on a session of its own (a joiner's): the terms granted, for
    `run_agent(..., answer=...)` on the session of the robot the world named."""
    return await AgentSession(opts, bus).ask()


async def run_agent(opts: AgentOptions, bus: BusLike, clock: Clock | None = None,
                    answer: JoinTerms | None = None) -> str:
    """Join the run on `bus` (answer: the terms the world granted, already got: `ask_to_join`) and
    follow it to the end; returns the exit reason (see above)."""
    windows, seed = fault_windows(opts)
    session = AgentSession(opts, bus, clock)
    if windows:
        faulty = FaultyBus(bus, windows, seed, lambda: session.t)
        session.bus, session.faults = faulty, faulty.counters
    reason = "stopped"
    try:
        await session.join(answer)
        loop = RealtimeLoop(session) if session.terms.clock == "realtime" else LockstepLoop(session)
        reason = await loop.run()
        return reason
    except JoinError as e:
        reason = f"join failed: {e}"
        raise
    except WorldGone:
        reason = "world gone"
        raise
    finally:
        session.write_stats(reason)

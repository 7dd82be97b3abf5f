"""A node's clock, injectable: `now()` and `sleep_until(t)`, in seconds on one scale.

The default, `LoopClock`, is the event loop's monotonic clock, offset once to Unix time so
that its readings can also stamp messages (the wire's `time` is seconds since the epoch) and
be compared with other nodes' stamps on the same host; it never jumps. A test passes its own
clock (tests/fakes.py `ManualClock`) and so drives a realtime node period by period.

`wait_inbox` is the one wait a node's loop does: until its inbox has something for it, or
its clock reaches a time.
"""

from __future__ import annotations

import asyncio
import time
from typing import Protocol

from .bus import Inbox

__all__ = ["Clock", "LoopClock", "wait_inbox"]


class Clock(Protocol):
    """What a node's loop reads time from: `LoopClock`, or a test's manual clock."""
    def now(self) -> float:
        """Seconds: monotonic, on the scale of the wire's `time` stamps."""
        ...

    async def sleep_until(self, t: float) -> None:
        """Return once now() >= t."""
        ...


class LoopClock:
    """asyncio's loop clock (`loop.time()` is `time.monotonic()`), plus a constant offset to
    the Unix epoch, fixed when the clock is made."""

    def __init__(self) -> None:
        self.offset = time.time() - time.monotonic()

    def now(self) -> float:
        """Seconds since the Unix epoch, monotonic (never jumps)."""
        return time.monotonic() + self.offset

    def loop_time(self, t: float) -> float:
        """The loop's clock reading at which now() is t."""
        return t - self.offset

    async def sleep_until(self, t: float) -> None:
        """Return once now() >= t (at once if it already is)."""
        await asyncio.sleep(max(0.0, t - self.now()))


async def wait_inbox(inbox: Inbox, clock: Clock, until: float, want: int = 1) -> bool:
    """`Inbox.wait` on the node's clock: True once `want` items (or an urgent one) are
    queued, False once clock.now() reaches `until`. Takes nothing from the inbox."""
    if isinstance(clock, LoopClock):  # the loop's own timer: no task needed
        return await inbox.wait(clock.loop_time(until), want)
    if clock.now() >= until:
        return await inbox.wait(float("-inf"), want)  # satisfied already, or not
    waiter = asyncio.ensure_future(inbox.wait(None, want))
    sleeper = asyncio.ensure_future(clock.sleep_until(until))
    try:
        await asyncio.wait((waiter, sleeper), return_when=asyncio.FIRST_COMPLETED)
    finally:
        for task in (waiter, sleeper):
            task.cancel()
        await asyncio.gather(waiter, sleeper, return_exceptions=True)
    return waiter.done() and not waiter.cancelled() and waiter.exception() is None and waiter.result()

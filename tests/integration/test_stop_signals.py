"""Nodes stop on SIGTERM whatever their loop is doing (real processes, real signals)."""

import asyncio
import json
import signal
import time

import pytest

from foresight import wire
from foresight.bus import Bus, BusConfig, Inbox
from foresight.core.params import Config
from orchestrator.fleet.supervise import Fleet
from tests.procs import wait_gone

pytestmark = pytest.mark.timeout(120)


def test_a_world_left_without_robots_still_stops_on_sigterm(tmp_path):
    # Two robots that never join: after the start-up timeout the world ticks with nobody to
    # wait for, the case that once ran through a whole run without yielding to its loop.
    cfg = Config().replace(run__robots=2, obstacles__count=1, run__steps=10**6, run__method="naive")
    (tmp_path / "config.json").write_text(json.dumps(cfg.to_dict()))
    with Fleet(tmp_path) as fleet:
        endpoint = fleet.start_router()
        world = fleet.start("world", "world", ["--run", "sig", "--connect", endpoint, "--startup-timeout", "0.5",
                                               "--config-json", str(tmp_path / "config.json")])

        async def ticking() -> int:
            inbox = Inbox()
            async with Bus(BusConfig(mode="client", connect=(endpoint,))) as bus:
                bus.subscribe(wire.tick_key("sig"), inbox)
                async with asyncio.timeout(60):
                    while True:
                        msg = wire.decode("tick", (await inbox.get()).payload)
                        if msg["t"] >= 50:
                            return msg["t"]

        assert asyncio.run(ticking()) >= 50  # robot-less ticks are under way
        t0 = time.monotonic()
        world.popen.send_signal(signal.SIGTERM)
        code = world.popen.wait(30)
        assert time.monotonic() - t0 < 30 and code in (0, 130, -signal.SIGALRM), code
        pids = [c.pid for c in fleet.children]
    assert wait_gone(pids, 10) == []

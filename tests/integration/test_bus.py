"""core.bus against real Zenoh: a router process, client sessions on loopback, no multicast."""

import asyncio
import threading

import pytest

from core import wire
from core.bus import Bus, BusConfig, BusConfigError, BusError, Inbox
from orchestrator.launch import Fleet, free_port
from tests.procs import alive, wait_gone

pytestmark = pytest.mark.timeout(120)


@pytest.fixture(scope="module")
def router(tmp_path_factory):
    with Fleet(tmp_path_factory.mktemp("router")) as fleet:
        endpoint = fleet.start_router()
        pids = [c.pid for c in fleet.children if c.alive]
        yield endpoint
    assert wait_gone(pids, 10) == []


def client(endpoint):
    return Bus(BusConfig(mode="client", connect=(endpoint,)))


class ThreadCheckingInbox(Inbox):
    def __init__(self):
        super().__init__()
        self.threads = set()

    def offer(self, item):
        self.threads.add(threading.current_thread())
        super().offer(item)


async def _next(inbox, timeout=10.0):
    async with asyncio.timeout(timeout):
        return await inbox.get()


def test_config_is_explicit_and_never_multicasts():
    items = BusConfig(mode="client", connect=("tcp/127.0.0.1:7447",)).items()
    assert items["scouting/multicast/enabled"] is False
    assert items["connect/endpoints"] == ["tcp/127.0.0.1:7447"]
    assert BusConfig(mode="router", listen=("tcp/127.0.0.1:0",)).items()["mode"] == "router"
    for bad in (dict(mode="client"), dict(mode="router"), dict(mode="client", connect=("127.0.0.1:7447",)),
                dict(mode="mesh", connect=("tcp/127.0.0.1:1",)), dict(connect=("tcp/a:1",), lease_ms=100)):
        with pytest.raises(BusConfigError):
            BusConfig(**bad)


def test_opening_without_a_router_fails_cleanly():
    cfg = BusConfig(mode="client", connect=(f"tcp/127.0.0.1:{free_port()}",), connect_timeout_ms=500)

    async def go():
        async with Bus(cfg):
            pass

    with pytest.raises(BusError, match="cannot open"):
        asyncio.run(go())


def test_pubsub_hands_off_to_the_loop_thread_and_declarations_precede_tokens(router):
    """A subscription declared before a token is in place once the token is seen: the
    lockstep protocol relies on this ordering (docs/protocol.md, "Why this is safe")."""
    async def go():
        async with client(router) as a, client(router) as b:
            alive_inbox = Inbox()
            b.watch_liveliness(wire.alive_sub("bt", "robot"), alive_inbox)
            for i in range(20):
                inbox = ThreadCheckingInbox()
                sub = a.subscribe(f"swarm/bt/robot/-1/{i}/*", inbox)
                tok = a.declare_token(wire.alive_key("bt", "robot", i))
                while (s := await _next(alive_inbox)).key != wire.alive_key("bt", "robot", i):
                    pass
                assert s.kind == "put"
                b.put(f"swarm/bt/robot/-1/{i}/5", b"pose %d" % i)
                got = await _next(inbox)
                assert got.key == f"swarm/bt/robot/-1/{i}/5" and got.payload == b"pose %d" % i
                assert inbox.threads == {threading.current_thread()}  # offer ran on the loop
                tok.undeclare()
                while (s := await _next(alive_inbox)).kind != "delete":
                    pass
                assert s.key == wire.alive_key("bt", "robot", i)
                sub.undeclare()

    asyncio.run(go())


def test_query_is_answered_from_the_loop(router):
    async def go():
        async with client(router) as server, client(router) as asker:
            queries = Inbox()
            server.queryable("swarm/qt/join", queries)
            tok = server.declare_token(wire.alive_key("qt", "world", 0))  # after the queryable
            seen = Inbox()
            asker.watch_liveliness(wire.alive_sub("qt", "world"), seen)
            await _next(seen)

            async def answer():
                q = await _next(queries)
                try:
                    q.reply("swarm/qt/join", b"re:" + q.payload)
                finally:
                    q.close()

            replies, _ = await asyncio.gather(asker.get("swarm/qt/join", b"hello", timeout=5.0), answer())
            assert [(r.key, r.payload, r.kind) for r in replies] == [("swarm/qt/join", b"re:hello", "put")]
            assert await asker.get("swarm/qt/nobody", b"x", timeout=0.5) == []
            tok.undeclare()

    asyncio.run(go())


def test_router_process_ends_by_pid(tmp_path):
    with Fleet(tmp_path) as fleet:
        endpoint = fleet.start_router()
        (child,) = fleet.children
        assert endpoint.startswith("tcp/127.0.0.1:") and alive(child.pid)

        async def go():
            async with client(endpoint) as c:
                assert c.zid

        asyncio.run(go())
    assert child.popen.returncode == 0  # it took SIGTERM and closed cleanly
    assert wait_gone([child.pid], 5) == []

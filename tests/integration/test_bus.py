"""foresight.bus against real Zenoh: a router process, client sessions on loopback, no multicast."""

import asyncio
import threading

import pytest
import zenoh

from foresight import wire
from foresight.bus import Bus, BusConfig, BusConfigError, BusError, Inbox
from orchestrator.fleet.supervise import Fleet, free_port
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

    def push(self, item, urgent=True):
        self.threads.add(threading.current_thread())
        super().push(item, urgent)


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
                # the callback ran on a Zenoh thread and only pushed; we took it on the loop
                assert threading.current_thread() not in inbox.threads and len(inbox.threads) == 1
                tok.undeclare()
                while (s := await _next(alive_inbox)).kind != "delete":
                    pass
                assert s.key == wire.alive_key("bt", "robot", i)
                sub.undeclare()

    asyncio.run(go())


def test_a_payload_over_max_payload_is_counted_and_never_queued(router):
    """10,000 oversize junk payloads on distinct keys: none is queued (memory stays bounded),
    each is counted; a payload within the limit behind them still comes through, in order."""
    async def go():
        async with client(router) as a, client(router) as b:
            inbox, alive_inbox = Inbox(), Inbox()
            b.watch_liveliness(wire.alive_sub("big", "robot"), alive_inbox)
            a.subscribe("swarm/big/move/*", inbox, max_payload=256)
            a.declare_token(wire.alive_key("big", "robot", 0))  # after the subscription: it is in place once seen
            assert (await _next(alive_inbox)).kind == "put"
            # Straight through the session: the Bus would declare (and later undeclare) a
            # publisher for each of the first 4,096 keys, which is what costs here, not the junk.
            for k in range(10_000):
                b.session.put(f"swarm/big/move/{k}", b"x" * 257, congestion_control=zenoh.CongestionControl.BLOCK)
            b.put("swarm/big/move/1", b"y" * 256)
            got = await _next(inbox)
            assert got.payload == b"y" * 256 and len(inbox) == 0
            assert inbox.oversize == 10_000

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


def test_ring_subscriptions_keep_samples_until_drained_and_never_wake_the_loop(router):
    async def go():
        async with client(router) as a, client(router) as b:
            ring = a.ring("swarm/rt/cell/*/*", capacity=4)
            ticks = Inbox()
            a.subscribe("swarm/rt/tick", ticks)
            seen = Inbox()
            b.watch_liveliness(wire.alive_sub("rt", "robot"), seen)
            a.declare_token(wire.alive_key("rt", "robot", 1))  # after the subscriptions
            await _next(seen)
            for k in range(6):
                b.put(f"swarm/rt/cell/0/{k}", b"state %d" % k)
            b.put("swarm/rt/tick", b"t")  # same session, after the states: they are there first
            await _next(ticks)
            got = ring.drain()
            assert [s.payload for s in got] == [b"state %d" % k for k in range(2, 6)]  # the oldest dropped
            assert ring.drain() == []
            ring.undeclare()

    asyncio.run(go())


def test_inbox_wakes_for_urgent_items_or_a_full_batch_and_keeps_deadlines():
    async def go():
        loop = asyncio.get_running_loop()
        inbox = Inbox()
        inbox.bind(loop)
        t = threading.Thread(target=lambda: [inbox.push(i, urgent=False) for i in range(3)])
        t.start()
        t.join()
        assert not await inbox.wait(loop.time() + 0.05, want=4)  # 3 of 4: sleeps to the deadline
        assert await inbox.wait(loop.time() + 5, want=3)  # already there
        threading.Thread(target=lambda: inbox.push("x", urgent=False)).start()
        t0 = loop.time()
        assert await inbox.wait(t0 + 30, want=4) and loop.time() - t0 < 10  # the 4th wakes it
        assert inbox.drain() == [0, 1, 2, "x"] and len(inbox) == 0
        threading.Thread(target=lambda: inbox.push("now", urgent=True)).start()
        assert await inbox.wait(loop.time() + 30, want=100)  # urgent: wakes whatever the count
        assert await inbox.next_batch(loop.time() + 1) == ["now"]
        assert await inbox.next_batch(loop.time() + 0.01) == []  # nothing: [] at the deadline
        small = Inbox(maxsize=2)
        for i in range(4):
            small.push(i)
        assert small.overflow == 2 and await small.get() == 0 and small.get_nowait() == 1

    asyncio.run(go())


def test_faulty_bus_drops_and_delays_on_its_own_clock():
    from foresight.bus.faults import FaultWindow, FaultyBus
    from tests.fakes import FakeBus

    class Capturing(FakeBus):
        def subscribe(self, keyexpr, inbox, urgent=True, max_payload=None):
            self.inbox = inbox  # what the hand-off would push into
            return super().subscribe(keyexpr, inbox, urgent, max_payload)

    async def go():
        loop = asyncio.get_running_loop()
        clock = [0]
        inner = Capturing()
        all_in = asyncio.Event()
        put = inner.put

        def counting_put(key, payload, drop=False):
            put(key, payload, drop)
            if len(inner.puts) >= 5:
                all_in.set()

        inner.put = counting_put
        fb = FaultyBus(inner, [FaultWindow(start=2, until=4, drop_out=1.0),
                               FaultWindow(start=5, delay_out=0.05, drop_in=1.0)], seed=1, now=lambda: clock[0])
        for t in range(7):
            clock[0] = t
            fb.put(f"k/{t}", b"m")
        assert [k for k, _ in inner.puts] == ["k/0", "k/1", "k/4"]  # 2, 3 dropped; 5, 6 held back
        inbox = Inbox()
        fb.subscribe("x", inbox)
        inner.inbox.bind(loop)
        inner.inbox.push("dropped")  # at t = 6 everything incoming is dropped
        clock[0] = 4
        inner.inbox.push("kept")
        assert await inbox.next_batch(loop.time() + 5) == ["kept"]
        async with asyncio.timeout(10):
            await all_in.wait()  # the delayed puts come from the loop, later
        assert [k for k, _ in inner.puts] == ["k/0", "k/1", "k/4", "k/5", "k/6"]
        assert fb.counters.as_dict() == {"dropped_out": 2, "dropped_in": 1, "delayed_out": 2, "delayed_in": 0}
        assert fb.subs() == ["x"]  # everything else is the inner bus's

    asyncio.run(go())

"""Roles enforced by Zenoh itself (issue 9): a router with the run's user dictionary and access
control (foresight/bus/auth.py), real client sessions on 127.0.0.1.

Non-delivery is shown without sleeping. A session's puts reach the router in the order they
were made, and so do its declarations (tokens), but the two go on different priority lanes,
so a token may overtake a put. So the forger sends its forged puts and then a put the ACL
allows, and its forged token changes and then a token it may hold; once a legitimate
subscriber has both markers, anything forged that had been let through would be there too.
A role that may put nothing has no put marker of its own: there the marker is its session's
end (the router has then handled everything it sent) followed by a put of the world's.
"""

from __future__ import annotations

import asyncio

import pytest

from foresight import wire
from foresight.bus import Bus, BusConfig, BusError, Inbox, auth
from foresight.bus.config import BusConfigError
from orchestrator.fleet.supervise import Fleet
from tests.procs import wait_gone

pytestmark = pytest.mark.timeout(120)

RUN = "acl"
USERS = [auth.WORLD, auth.ORCHESTRATOR, auth.JOINER, "robot-1", "robot-2"]


@pytest.fixture(scope="module")
def fleet_router(tmp_path_factory):
    """(endpoint, secrets): a router enforcing run RUN's roles for USERS."""
    tmp = tmp_path_factory.mktemp("auth")
    secrets = auth.RunSecrets(tmp / "secrets").create(USERS)
    with Fleet(tmp) as fleet:
        endpoint = fleet.start_router(extra=["--users", str(secrets.users_file), "--acl-run", RUN])
        pids = [c.pid for c in fleet.children if c.alive]
        yield endpoint, secrets
    assert wait_gone(pids, 10) == []


def session(endpoint: str, secrets: auth.RunSecrets | None, user: str | None, **kw) -> Bus:
    creds = {"auth_file": str(secrets.file(user))} if secrets is not None and user else {}
    return Bus(BusConfig(mode="client", connect=(endpoint,), **creds, **kw))


async def until(inbox: Inbox, *keys: str, kind: str = "put", timeout: float = 20.0) -> list:
    """Everything `inbox` receives until it has had a sample (key, kind) of each of `keys`."""
    got, left = [], set(keys)
    async with asyncio.timeout(timeout):
        while left:
            s = await inbox.get()
            got.append((s.key, s.payload, s.kind))
            if s.kind == kind:
                left.discard(s.key)
    return got


async def knows_subscribers(bus: Bus, keys: list[str], timeout: float = 20.0) -> None:
    """Until `bus`'s session knows of a subscriber for every key. A declared publisher sends
    nothing before that (Zenoh's own write-side filtering): a forged put must really leave
    the forger's session, so that it is the router that drops it."""
    loop = asyncio.get_running_loop()
    for key in keys:
        matched = asyncio.Event()
        pub = bus.session.declare_publisher(key)
        listener = pub.declare_matching_listener(
            lambda status, ev=matched: status.matching and loop.call_soon_threadsafe(ev.set))
        try:
            if not pub.matching_status:  # checked after the listener exists: no change is missed
                async with asyncio.timeout(timeout):
                    await matched.wait()
        finally:
            listener.undeclare()
            pub.undeclare()


def msg(kind: str, **fields) -> bytes:
    return wire.encode(kind, seq=10**12, time=0.0, **fields)  # a huge seq: the probe's lock-out


async def answer_one(queries, payload):
    """The world's side of one join: answer the next query with `payload`."""
    q = await queries.get()
    try:
        q.reply(wire.join_key(RUN), payload)
    finally:
        q.close()


def test_no_credentials_wrong_password_or_unknown_user_cannot_connect(fleet_router, tmp_path):
    endpoint, secrets = fleet_router
    wrong = auth.write_private(tmp_path / "wrong", "robot-1:not-the-password\n")
    unknown = auth.write_private(tmp_path / "unknown", "robot-7:" + auth.read_credentials(secrets.file("robot-1"))["robot-1"])

    async def opens(**kw) -> bool:
        try:
            async with Bus(BusConfig(mode="client", connect=(endpoint,), connect_timeout_ms=1500, **kw)):
                return True
        except BusError:
            return False

    async def go():
        assert not await opens()
        assert not await opens(auth_file=str(wrong))
        assert not await opens(auth_file=str(unknown))  # a password, but not robot-7's: there is none
        assert await opens(auth_file=str(secrets.file("robot-1")))  # the same router lets the right one in

    asyncio.run(go())


def test_a_robot_can_forge_nothing_of_the_world_nor_of_another_robot(fleet_router):
    """The probe's forgeries, sent by robot 1: a tick with end=true, a cell state, a view, a respawn
    order and a collision event (the world's keys), robot 2's move (huge seq), ready, pose and
    liveliness token (declared and dropped), and an answer to robot 2's join; none reaches
    the world, robot 2 or the orchestrator. Robot 1's own move, ready, pose and token do."""
    endpoint, secrets = fleet_router

    async def go():
        async with session(endpoint, secrets, auth.WORLD) as world, \
                session(endpoint, secrets, "robot-2") as victim, \
                session(endpoint, secrets, auth.ORCHESTRATOR) as orch, \
                session(endpoint, secrets, "robot-1") as forger:
            at_world, at_victim, at_orch, joins = Inbox(), Inbox(), Inbox(), Inbox()
            world.subscribe(wire.move_sub(RUN), at_world)
            world.subscribe(wire.ready_sub(RUN), at_world)
            world.subscribe(wire.pose_all(RUN), at_world)
            world.watch_liveliness(wire.alive_sub(RUN, "robot"), at_world)
            world.queryable(wire.join_key(RUN), joins)
            for key in (wire.tick_key(RUN), wire.cell_key(RUN, (0, 0)), wire.view_key(RUN, (0, 0)),
                        wire.respawn_key(RUN, 2), wire.pose_sub(RUN, (0, 0))):
                victim.subscribe(key, at_victim)
            victim.watch_liveliness(wire.alive_sub(RUN, "world"), at_victim)
            orch.subscribe(wire.event_sub(RUN), orch_events := Inbox())
            orch.subscribe(wire.tick_key(RUN), orch_events)
            orch.watch_liveliness(wire.alive_sub(RUN, "*"), at_orch)
            # every subscription is at the router once the world's token (declared after) is seen
            world.declare_token(wire.alive_key(RUN, "world", 0))
            await until(at_victim, wire.alive_key(RUN, "world", 0))
            await until(at_orch, wire.alive_key(RUN, "world", 0))

            await knows_subscribers(forger, [
                wire.tick_key(RUN), wire.cell_key(RUN, (0, 0)), wire.view_key(RUN, (0, 0)),
                wire.respawn_key(RUN, 2), wire.event_key(RUN, "collision"), wire.move_key(RUN, 2), wire.ready_key(RUN, 2),
                wire.pose_key(RUN, (0, 0), 2), wire.move_key(RUN, 1), wire.ready_key(RUN, 1),
                wire.pose_key(RUN, (0, 0), 1)])

            # -- the forgeries, then the markers, from one session -------------------------
            forger.put(wire.tick_key(RUN), msg("tick", t=5, end=True, cells=[], respawns=[]))
            forger.put(wire.cell_key(RUN, (0, 0)), msg("cell", t=5, cx=0, cy=0, robots=[2], robot_xy=[0.5, 0.5],
                                                       obstacles=[], obstacle_xy=[]))
            forger.put(wire.view_key(RUN, (0, 0)), b"a forged view: the router drops it by its key")
            forger.put(wire.respawn_key(RUN, 2), msg("respawn", t=5, id=2, pos=[0.5, 0.5]))
            forger.put(wire.event_key(RUN, "collision"), msg("collision", tick=5, robot=2, obstacle=0, pos=[0.0, 0.0]))
            forger.put(wire.move_key(RUN, 2), msg("move", t=5, id=2, pos=[0.5, 0.5]))
            forger.put(wire.ready_key(RUN, 2), msg("ready", t=5, id=2))
            forger.put(wire.pose_key(RUN, (0, 0), 2), msg("pose", t=5, id=2, pos=[0.5, 0.5], life=1))
            stolen = forger.declare_token(wire.alive_key(RUN, "robot", 2))
            stolen.undeclare()
            forger.queryable(wire.join_key(RUN), forged_joins := Inbox())
            forger.put(wire.move_key(RUN, 1), msg("move", t=5, id=1, pos=[1.5, 0.5]))
            forger.put(wire.ready_key(RUN, 1), msg("ready", t=5, id=1))
            forger.put(wire.pose_key(RUN, (0, 0), 1), msg("pose", t=5, id=1, pos=[0.5, 0.5], life=1))
            forger.declare_token(wire.alive_key(RUN, "robot", 1))

            got_world = await until(at_world, wire.pose_key(RUN, (0, 0), 1), wire.alive_key(RUN, "robot", 1))
            assert sorted((k, kind) for k, _, kind in got_world) == sorted([
                (wire.move_key(RUN, 1), "put"), (wire.ready_key(RUN, 1), "put"),
                (wire.pose_key(RUN, (0, 0), 1), "put"), (wire.alive_key(RUN, "robot", 1), "put")]), got_world
            got_victim = await until(at_victim, wire.pose_key(RUN, (0, 0), 1))
            assert [k for k, _, _ in got_victim] == [wire.pose_key(RUN, (0, 0), 1)], got_victim
            got_orch = await until(at_orch, wire.alive_key(RUN, "robot", 1))
            assert [k for k, _, _ in got_orch] == [wire.alive_key(RUN, "robot", 1)], got_orch
            # the router has handled the forger's collision (its pose came after it): a put of
            # the world's now reaches the orchestrator behind whatever it forwarded then
            world.put(wire.event_key(RUN, "joined"), msg("joined", tick=5, robot=1, pos=[1.5, 0.5]))
            got = await until(orch_events, wire.event_key(RUN, "joined"))
            assert [k for k, _, _ in got] == [wire.event_key(RUN, "joined")], got  # no forged tick or collision

            # -- the join: only the world answers, and the forger never sees the query -------
            replies, _ = await asyncio.gather(victim.get(wire.join_key(RUN), b"join", timeout=5.0),
                                              answer_one(joins, b"the world's answer"))
            assert [r.payload for r in replies] == [b"the world's answer"]
            assert len(forged_joins) == 0

            # -- robot 2's own messages are delivered ----------------------------------------
            await knows_subscribers(victim, [wire.move_key(RUN, 2)])
            victim.put(wire.move_key(RUN, 2), msg("move", t=6, id=2, pos=[0.5, 0.5]))
            victim.declare_token(wire.alive_key(RUN, "robot", 2))
            got = await until(at_world, wire.move_key(RUN, 2), wire.alive_key(RUN, "robot", 2))
            assert sorted(k for k, _, _ in got) == sorted([wire.move_key(RUN, 2), wire.alive_key(RUN, "robot", 2)]), got

    asyncio.run(go())


def test_the_orchestrator_and_the_joiner_only_read(fleet_router):
    """The orchestrator's and the joiner's puts on the world's and a robot's keys and their
    tokens of a robot are dropped at the router; the orchestrator's own presence token and
    the joiner's join query get through."""
    endpoint, secrets = fleet_router

    async def go():
        async with session(endpoint, secrets, auth.ORCHESTRATOR) as watcher, \
                session(endpoint, secrets, auth.WORLD) as world, \
                session(endpoint, secrets, auth.ORCHESTRATOR) as orch, \
                session(endpoint, secrets, auth.JOINER) as joiner:
            seen, at_world, joins = Inbox(), Inbox(), Inbox()
            for key in (wire.tick_key(RUN), wire.event_sub(RUN), wire.cell_all(RUN)):
                watcher.subscribe(key, seen)
            watcher.watch_liveliness(wire.alive_sub(RUN, "*"), seen)
            world.subscribe(wire.move_sub(RUN), at_world)
            world.watch_liveliness(wire.alive_sub(RUN, "robot"), at_world)
            world.queryable(wire.join_key(RUN), joins)
            world.declare_token(wire.alive_key(RUN, "world", 0))
            orch.declare_token(wire.alive_key(RUN, "orchestrator", 0))  # its own: allowed
            await until(seen, wire.alive_key(RUN, "world", 0), wire.alive_key(RUN, "orchestrator", 0))
            for forger in (orch, joiner):
                await knows_subscribers(forger, [wire.tick_key(RUN), wire.cell_key(RUN, (0, 0)),
                                                 wire.event_key(RUN, "lost"), wire.move_key(RUN, 2)])
                forger.put(wire.tick_key(RUN), msg("tick", t=1, end=True, cells=[], respawns=[]))
                forger.put(wire.cell_key(RUN, (0, 0)), msg("cell", t=1, cx=0, cy=0, robots=[], robot_xy=[],
                                                           obstacles=[], obstacle_xy=[]))
                forger.put(wire.event_key(RUN, "lost"), msg("lost", tick=1, robot=2, reason="liveliness"))
                forger.put(wire.move_key(RUN, 2), msg("move", t=1, id=2, pos=[0.5, 0.5]))
                forger.declare_token(wire.alive_key(RUN, "robot", 2)).undeclare()
            # markers: the joiner's join query reaches the world behind its puts (one lane), and
            # the orchestrator's session end is handled (its token goes) after all it sent

            replies, _ = await asyncio.gather(joiner.get(wire.join_key(RUN), b"join", timeout=5.0),
                                              answer_one(joins, b"welcome"))
            assert [r.payload for r in replies] == [b"welcome"]
            orch.close()
            got = await until(seen, wire.alive_key(RUN, "orchestrator", 0), kind="delete")
            assert [(k, kind) for k, _, kind in got] == [(wire.alive_key(RUN, "orchestrator", 0), "delete")], got
            # then puts and a token of their rightful owners come in behind anything forwarded before
            world.put(wire.tick_key(RUN), msg("tick", t=2, end=False, cells=[], respawns=[]))
            got = await until(seen, wire.tick_key(RUN))
            assert [(k, kind) for k, _, kind in got] == [(wire.tick_key(RUN), "put")], got  # nothing forged
            async with session(endpoint, secrets, "robot-2") as robot:
                await knows_subscribers(robot, [wire.move_key(RUN, 2)])
                robot.put(wire.move_key(RUN, 2), msg("move", t=2, id=2, pos=[0.5, 0.5]))
                robot.declare_token(wire.alive_key(RUN, "robot", 2))
                got = await until(at_world, wire.move_key(RUN, 2), wire.alive_key(RUN, "robot", 2))
                assert sorted((k, p, kind) for k, p, kind in got) == sorted([
                    (wire.move_key(RUN, 2), msg("move", t=2, id=2, pos=[0.5, 0.5]), "put"),
                    (wire.alive_key(RUN, "robot", 2), b"", "put")]), got

    asyncio.run(go())


def test_rules_are_per_role_and_written_from_the_wire():
    """Pure: who may put what (the access_control section the router gets)."""
    def allowed(user: str, message: str, flow: str) -> set[str]:
        return {k for r in auth.rules_for(RUN, user) if message in r["messages"] and flow in r["flows"]
                for k in r["key_exprs"]}

    assert allowed("robot-3", "put", "ingress") == {wire.move_key(RUN, 3), wire.ready_key(RUN, 3),
                                                     f"swarm/{RUN}/pose/*/*/3"}
    assert allowed("robot-3", "liveliness_token", "ingress") == {wire.alive_key(RUN, "robot", 3)}
    assert allowed("robot-3", "declare_queryable", "ingress") == set() == allowed("robot-3", "reply", "ingress")
    assert allowed(auth.ORCHESTRATOR, "put", "ingress") == set()
    assert allowed(auth.JOINER, "put", "ingress") == set() == allowed(auth.JOINER, "liveliness_token", "ingress")
    assert allowed(auth.WORLD, "put", "ingress") == {wire.tick_key(RUN), f"swarm/{RUN}/cell/*/*",
                                                     f"swarm/{RUN}/view/*/*", f"swarm/{RUN}/respawn/*",
                                                     wire.event_sub(RUN)}
    assert allowed(auth.WORLD, "reply", "ingress") == {wire.join_key(RUN), wire.event_log_key(RUN)}
    assert allowed(auth.ORCHESTRATOR, "query", "ingress") == {wire.event_log_key(RUN)}  # the event log only
    assert allowed("robot-3", "query", "ingress") == {wire.join_key(RUN)}
    acl = auth.access_control(RUN, ["world", "robot-3"], tls=True)
    assert acl["default_permission"] == "deny" and acl["enabled"] is True
    assert {s["id"]: s for s in acl["subjects"]}["robot-3"] == {"id": "robot-3", "usernames": ["robot-3"],
                                                               "cert_common_names": ["robot-3"]}
    for bad in ("robot-03", "admin", "robot-"):
        with pytest.raises(auth.AuthError):
            auth.rules_for(RUN, bad)


def test_the_routers_of_several_hosts_pass_the_run_and_are_known_by_login_and_id():
    """Pure: a router that connects to us needs the `router` login and a run router's id; one
    we connect to, its id (Zenoh 1.10 names no user on a link we opened: docs/protocol.md 13)."""
    (rule,) = auth.rules_for(RUN, auth.ROUTER)
    assert rule["key_exprs"] == [f"swarm/{RUN}/**"] and set(rule["flows"]) == {"ingress", "egress"}
    assert {"put", "query", "reply", "declare_subscriber", "liveliness_token"} <= set(rule["messages"])
    acl = auth.access_control(RUN, ["world", "router"], accept_zids=["b2", "c3"], connect_zids=["a1"])
    subjects = {s["id"]: s for s in acl["subjects"]}
    assert subjects["router-in"] == {"id": "router-in", "usernames": ["router"], "zids": ["b2", "c3"]}
    assert subjects["router-out"] == {"id": "router-out", "zids": ["a1"]}
    # a router credential and no router link: no subject at all, nobody gains the role
    assert "router" not in {p["id"] for p in auth.access_control(RUN, ["world", "router"])["policies"]}
    for bad in ("0a", "A1", "xyz", ""):
        with pytest.raises(BusConfigError):
            BusConfig(mode="router", listen=("tcp/127.0.0.1:7447",), zid=bad)


def test_credential_files_are_private_and_never_shown(tmp_path):
    s = auth.RunSecrets(tmp_path / "secrets").create(["world", "robot-0"])
    assert (s.directory.stat().st_mode & 0o777) == 0o700
    for p in (s.users_file, s.file("world"), s.file("robot-0")):
        assert (p.stat().st_mode & 0o777) == 0o600
    cred = auth.pick(s.file("robot-0"))
    assert cred.password not in repr(cred) and cred.user == "robot-0"
    bc = BusConfig(mode="client", connect=("tcp/127.0.0.1:1",), auth_file=str(s.file("robot-0")))
    assert cred.password not in " ".join(bc.to_args()) and cred.password not in bc.describe()
    assert bc.items()["transport/auth/usrpwd/password"] == cred.password  # only in the session's own config
    bad = auth.write_private(tmp_path / "bad", "robot-0 s3cret-value\n")
    with pytest.raises(auth.AuthError) as e:
        auth.read_credentials(bad)
    assert "s3cret" not in str(e.value)
    with pytest.raises(auth.AuthError, match="say which"):
        auth.pick(s.users_file)  # two users: say which


def test_only_the_orchestrator_reads_the_world_event_log(fleet_router):
    """The world answers `events/log`; the orchestrator's query reaches it and gets the page,
    a robot's and the joiner's are dropped at the router (the world sees only the
    orchestrator's, which it handles after theirs would have come: one queryable, in order)."""
    endpoint, secrets = fleet_router

    async def go():
        async with session(endpoint, secrets, auth.WORLD) as world, \
                session(endpoint, secrets, "robot-1") as robot, \
                session(endpoint, secrets, auth.JOINER) as joiner, \
                session(endpoint, secrets, auth.ORCHESTRATOR) as orch:
            queries = Inbox()
            world.queryable(wire.event_log_key(RUN), queries)
            page = msg("event_page", since=0, total=0, events=[])

            async def answer():
                q = await queries.get()
                try:
                    q.reply(wire.event_log_key(RUN), page)
                    return q.payload
                finally:
                    q.close()

            for asker in (robot, joiner):  # denied: no queryable is reached, nothing comes back
                assert await asker.get(wire.event_log_key(RUN), b"not allowed", timeout=2.0) == []
            query = msg("event_query", since=0, limit=1)
            replies, seen = await asyncio.gather(orch.get(wire.event_log_key(RUN), query, timeout=10.0), answer())
            assert seen == query and len(queries) == 0
            assert [(r.key, r.payload, r.kind) for r in replies] == [(wire.event_log_key(RUN), page, "put")]

    asyncio.run(go())

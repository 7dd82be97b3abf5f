"""Who may do what on a run's bus: the roles, their credentials, and the router's access control.

Zenoh enforces it, not us: every session authenticates to the router with a user name and
a password (`transport/auth/usrpwd`), and the router holds the user dictionary and an
`access_control` section with `default_permission: "deny"`: a message or declaration no
rule allows is dropped at the router (silently: a denied put raises nothing at its sender).
This module only *builds* that configuration, as plain data (no zenoh import); `BusConfig`
(foresight/bus/config.py) inserts it into each session's config.

Roles (user names; docs/protocol.md, "Roles"):

- ``world``: the one world process. Publishes ticks, cell states, views, respawn orders and events,
  answers joins, reads moves, readies and poses, watches the robots' liveliness.
- ``robot-<id>``: robot `id`. Publishes only its own ``move/<id>``, ``ready/<id>``,
  ``pose/<cx>/<cy>/<id>`` and its token ``alive/robot/<id>``; reads ticks, cell states, views, its
  own respawn orders and (realtime, direct poses) the others' poses; asks to join.
- ``orchestrator``: reads ticks, events, cell states and views (the live view) and liveliness; its only
  declaration is its own presence token ``alive/orchestrator/0``. It publishes nothing.
- ``router``: another router of the same run (several hosts, a router each: docs/deploy.md).
  Everything of the run passes a router-to-router link, both ways. A router that connects to
  us must log in as ``router`` *and* carry one of the run's router ids (its Zenoh id, made for
  the run); a router we connect to is known by its id alone: Zenoh 1.10 names no user on a
  link the router itself opened (checked: a ``usernames`` subject matches nothing there).
- ``joiner``: may only ask to join (and watch the world's token): an agent that does not
  know its id yet (compose) asks with it, then logs in as ``robot-<id>`` for the id the
  world gave it (agent/__main__.py).

The rules are generated from foresight.wire's key builders, so every key is written once.
Credentials are made per run (`secrets.token_urlsafe`) and live in files of mode 0600:
`user:password` lines, the format of Zenoh's `dictionary_file`. A node is handed the path
of its file, never the password itself (not on a command line, not in a log).
"""

from __future__ import annotations

import os
import re
import secrets
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from foresight import wire
from foresight.core.errors import ForesightError

__all__ = ["JOINER", "ORCHESTRATOR", "ROUTER", "WORLD", "AuthError", "Credential", "RunSecrets", "access_control",
           "client_items", "compose_secrets", "grants", "issue", "login_user", "pick", "read_credentials", "robot_id", "robot_user", "router_items", "rules_for",
           "write_private"]

WORLD, ORCHESTRATOR, JOINER, ROUTER = "world", "orchestrator", "joiner", "router"
_ROBOT = re.compile(r"robot-(0|[1-9][0-9]{0,9})")
_USER = re.compile(r"[A-Za-z0-9_-]{1,64}")
# a rule's messages, by what the role does with a key (both flows, seen from the router)
_MESSAGES = {
    # publish: its puts come in
    "publish": (("ingress", ("put",)),),
    # be told of the run's subscribers: a declared publisher sends nothing while it knows of
    # no subscriber that matches (a subscriber on move/* matches move/3 without being inside
    # it). Every role is told, even one that may publish nothing: then its puts do reach the
    # router, which drops them, so the router's rules are what is enforced and tested, not
    # a client's own filtering (a client of someone else's making need not filter).
    "matching": (("egress", ("declare_subscriber",)),),
    # read: it declares a subscriber; the matching puts go out to it
    "read": (("ingress", ("declare_subscriber",)), ("egress", ("put",))),
    # hold a liveliness token on the key
    "token": (("ingress", ("liveliness_token",)),),
    # watch liveliness: declare the subscriber, query the history; tokens go out to it
    "watch": (("ingress", ("declare_liveliness_subscriber", "liveliness_query")),
              ("egress", ("liveliness_token", "reply"))),
    # ask: send a query, get the replies
    "ask": (("ingress", ("query",)), ("egress", ("reply", "declare_queryable"))),
    # answer: declare the queryable, get the queries, send the replies
    "answer": (("ingress", ("declare_queryable", "reply")), ("egress", ("query",))),
}


class AuthError(ForesightError, ValueError):
    """A credential file or a user name that cannot work."""


def robot_user(rid: int) -> str:
    """The user name of robot `rid`: ``robot-<rid>``."""
    return f"robot-{int(rid)}"


def robot_id(user: str) -> int | None:
    """The robot id of a ``robot-<id>`` user name (None for the other roles)."""
    m = _ROBOT.fullmatch(user)
    return int(m.group(1)) if m else None


def _check_user(user: str) -> str:
    if user not in (WORLD, ORCHESTRATOR, JOINER, ROUTER) and robot_id(user) is None:
        raise AuthError(f"unknown role {user!r}: world, orchestrator, joiner, router or robot-<id>")
    return user


@dataclass(frozen=True)
class Credential:
    """One session's user name and password (the password never shows in a repr)."""

    user: str
    password: str = field(repr=False)

    def line(self) -> str:
        """The ``user:password`` line of a credentials file."""
        return f"{self.user}:{self.password}"


def issue(users: Iterable[str]) -> list[Credential]:
    """A fresh random password for each user (a new set per run)."""
    return [Credential(_check_user(u), secrets.token_urlsafe(24)) for u in users]


def write_private(path: Path, text: str) -> Path:
    """Write a secret file readable by its owner only (0600, made so before any byte is in it)."""
    path = Path(path)
    path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.fchmod(fd, 0o600)
        os.write(fd, text.encode())
    finally:
        os.close(fd)
    os.replace(tmp, path)
    return path


def read_credentials(path: Path | str) -> dict[str, str]:
    """user -> password of a `user:password` file (one per line; blank lines and # comments skipped)."""
    try:
        text = Path(path).read_text()
    except OSError as e:
        raise AuthError(f"credentials file {path}: cannot read it: {e.strerror or e}") from None
    out: dict[str, str] = {}
    for n, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        user, sep, password = line.partition(":")
        if not sep or not _USER.fullmatch(user) or not password:
            raise AuthError(f"credentials file {path}, line {n}: expected user:password")  # no secret quoted
        out[user] = password
    if not out:
        raise AuthError(f"credentials file {path}: no user:password line")
    return out


def pick(path: Path | str, user: str | None = None) -> Credential:
    """The credential of `user` in the file (None: the file's only one)."""
    creds = read_credentials(path)
    if user is None:
        if len(creds) != 1:
            raise AuthError(f"credentials file {path} holds {len(creds)} users: say which (--auth-user)")
        ((user, password),) = creds.items()
        return Credential(user, password)
    if user not in creds:
        raise AuthError(f"credentials file {path} has no user {user!r}")
    return Credential(user, creds[user])


def login_user(path: Path | str, want_id: int | None) -> str | None:
    """Whom a robot logs in as with the credentials file `path`: its only user; robot-<want_id>;
    or None: the file is a pool (compose) with a joiner, so the world must name the id first."""
    creds = read_credentials(path)
    if len(creds) == 1:
        return next(iter(creds))
    if want_id is not None:
        user = robot_user(want_id)
        if user not in creds:
            raise AuthError(f"credentials file {path} has no user {user} (asked for id {want_id})")
        return user
    if JOINER not in creds:
        raise AuthError(f"credentials file {path} holds several users but no {JOINER}: give --id or --auth-user")
    return None


# -- the access control ------------------------------------------------------------------
def _wild(key: str, *segments: int) -> str:
    """A builder's concrete key with the given segments (negative: from the end) made `*`."""
    parts = key.split("/")
    for i in segments:
        parts[i] = "*"
    return "/".join(parts)


def _run_keys(run: str) -> str:
    return wire.tick_key(run).rsplit("/", 1)[0] + "/**"  # swarm/<run>/**


def grants(run: str, user: str) -> dict[str, list[str]]:
    """What `user` may do in run `run`: action (see _MESSAGES) -> key expressions."""
    _check_user(user)
    run = wire.check_run_id(run)
    cells, poses = _wild(wire.cell_key(run, (0, 0)), -2, -1), wire.pose_all(run)
    views = _wild(wire.view_key(run, (0, 0)), -2, -1)
    if user == WORLD:
        return {"publish": [wire.tick_key(run), cells, views, _wild(wire.respawn_key(run, 0), -1),
                            wire.event_sub(run)],
                "read": [wire.move_sub(run), wire.ready_sub(run), poses],
                "token": [wire.alive_key(run, "world", 0)],
                "watch": [wire.alive_sub(run, "robot")],
                "answer": [wire.join_key(run), wire.event_log_key(run)]}
    if user == ORCHESTRATOR:  # reads, and asks the world's event log for what it missed
        return {"read": [wire.tick_key(run), wire.event_sub(run), wire.cell_all(run), wire.view_all(run)],
                "token": [wire.alive_key(run, "orchestrator", 0)],
                "watch": [wire.alive_sub(run, "*")],
                "ask": [wire.event_log_key(run)]}
    if user == JOINER:
        return {"ask": [wire.join_key(run)], "watch": [wire.alive_sub(run, "world")]}
    if user == ROUTER:  # the run's other routers: everything of the run, both ways (rules_for)
        return {"relay": [_run_keys(run)]}
    rid = robot_id(user)
    assert rid is not None
    return {"publish": [wire.move_key(run, rid), wire.ready_key(run, rid), _wild(wire.pose_key(run, (0, 0), rid), -3, -2)],
            "read": [wire.tick_key(run), cells, views, wire.respawn_key(run, rid), poses],
            "token": [wire.alive_key(run, "robot", rid)],
            "watch": [wire.alive_sub(run, "world")],
            "ask": [wire.join_key(run)]}


def rules_for(run: str, user: str) -> list[dict[str, Any]]:
    """The access_control rules of one user: one per (action, flow)."""
    if user == ROUTER:
        return [{"id": f"{ROUTER}.relay", "permission": "allow", "flows": ["ingress", "egress"],
                 "messages": sorted({m for flows in _MESSAGES.values() for _, ms in flows for m in ms}
                                    | {"declare_liveliness_subscriber", "liveliness_query", "delete"}),
                 "key_exprs": [_run_keys(run)]}]
    out = []
    given = grants(run, user)
    given["matching"] = [_run_keys(run)]
    for action, keys in given.items():
        for flow, messages in _MESSAGES[action]:
            out.append({"id": f"{user}.{action}.{flow}", "permission": "allow", "flows": [flow],
                        "messages": list(messages), "key_exprs": list(keys)})
    return out


def access_control(run: str, users: Iterable[str], tls: bool = False, accept_zids: Iterable[str] = (),
                   connect_zids: Iterable[str] = ()) -> dict[str, Any]:
    """The router's `access_control` section: default deny, each user its own rules. tls:
    a subject must also present a certificate of its user's name (both, not either).
    accept_zids / connect_zids: the ids of the run's other routers that connect to this one
    (they log in as ``router``) and that this one connects to (see the module docstring)."""
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    accept, connect = sorted(set(accept_zids)), sorted(set(connect_zids))
    for user in sorted(set(users) | ({ROUTER} if accept or connect else set())):
        mine = rules_for(run, user)
        if user == ROUTER:
            ids = ([{"id": "router-in", "usernames": [ROUTER], "zids": accept}] if accept else []) + \
                  ([{"id": "router-out", "zids": connect}] if connect else [])
            if not ids:
                continue  # a router credential, but no router link to use it on
        else:
            ids = [{"id": user, "usernames": [user], **({"cert_common_names": [user]} if tls else {})}]
        rules += mine
        subjects += ids
        policies.append({"id": user, "rules": [r["id"] for r in mine], "subjects": [x["id"] for x in ids]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def router_items(run: str, users_file: Path | str, tls: bool = False, accept_zids: Iterable[str] = (),
                 connect_zids: Iterable[str] = ()) -> dict[str, Any]:
    """A router's auth: the user dictionary (a file path) and the ACL for every user in it
    (and for the run's other routers, by id: `access_control`)."""
    users = read_credentials(users_file)
    try:
        wire.check_run_id(run)
    except wire.WireError as e:
        raise AuthError(f"--acl-run: {e}") from None
    return {"transport/auth/usrpwd/dictionary_file": str(Path(users_file).resolve()),
            "access_control": access_control(run, map(_check_user, users), tls, accept_zids, connect_zids)}


def client_items(cred: Credential) -> dict[str, Any]:
    """A client's auth: its user name and password (inserted into its own zenoh config only)."""
    return {"transport/auth/usrpwd/user": cred.user, "transport/auth/usrpwd/password": cred.password}


# -- a run's secrets ---------------------------------------------------------------------
@dataclass(frozen=True)
class RunSecrets:
    """The credentials of one run under `directory` (runs/<run>/secrets/, mode 0700):
    `users` (the router's dictionary, every user) and `<user>` (one node's file)."""

    directory: Path

    @property
    def users_file(self) -> Path:
        """The router's user dictionary: every user of the run."""
        return self.directory / "users"

    def file(self, user: str) -> Path:
        """The credential file of one node's `user` (raises AuthError for an unknown role)."""
        return self.directory / _check_user(user)

    def create(self, users: Iterable[str]) -> RunSecrets:
        """Issue fresh credentials for `users` and write their files (0600, the directory 0700)."""
        creds = issue(users)
        self.directory.mkdir(mode=0o700, parents=True, exist_ok=True)
        os.chmod(self.directory, 0o700)
        for c in creds:
            write_private(self.file(c.user), c.line() + "\n")
        write_private(self.users_file, "".join(c.line() + "\n" for c in creds))
        return self


def compose_secrets(directory: Path | str, robots: int, uid: int | None = None) -> dict[str, Path]:
    """A compose fleet's secret files (compose.yaml's `secrets:`): `users` (the router's
    dictionary), `world`, `orchestrator`, `router` (router to router, several hosts), and `agents`: a pool of the joiner and robot-0 ..
    robot-(robots-1), shared by every agent replica (compose gives every replica of a service
    the same secrets). uid: make them that user's (the image's), for compose to mount."""
    if robots < 1:
        raise AuthError(f"--robots must be >= 1, got {robots}")
    pool = [JOINER, *map(robot_user, range(robots))]
    creds = {c.user: c for c in issue([WORLD, ORCHESTRATOR, ROUTER, *pool])}
    # router: what the routers of several hosts log in to each other with (docs/deploy.md)
    files = {"users": list(creds), "world": [WORLD], "orchestrator": [ORCHESTRATOR], "router": [ROUTER],
             "agents": pool}
    out = {}
    for name, users in files.items():
        path = write_private(Path(directory) / name, "".join(creds[u].line() + "\n" for u in users))
        if uid is not None:
            os.chown(path, uid, uid)
        out[name] = path
    return out

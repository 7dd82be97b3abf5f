"""The wire: every key expression and every payload schema, versioned and validated.

Pure (msgspec + stdlib). docs/protocol.md is the prose version of this package, which is
split in three: `keys` (key builders and the parser, the cells covering a disk),
`schemas` (one msgspec TypedDict per message kind, with its bounds), `codec` (encode,
decode). Everything is used through this module: ``from foresight import wire``.

Keys are scoped by a run id: ``swarm/<run>/...``; the world's state at tick t is
published per spatial cell, ``swarm/<run>/cell/<cx>/<cy>``, and a robot senses by
subscribing to the cells that cover its sensing disk (`cells_covering`), all of them at
once through the view of its own cell (``swarm/<run>/view/<cx>/<cy>``, `view_block`).

Payloads are msgpack maps with string keys. Every one carries ``v`` (schema version,
`VERSION`), ``seq`` (the sender's message counter) and ``time`` (sender wall clock, s).
Floats are float64 (msgpack keeps them bit-exact); ints are plain ints. `decode` returns a
plain dict, checks types, bounds, sizes and finiteness and raises `WireError` and nothing
else; unknown extra fields are ignored (a newer minor sender), a different ``v`` is
rejected.
"""

from .codec import SeqTracker, decode, encode
from .errors import WireError
from .keys import (
    EVENTS,
    MAX_CELL,
    MAX_ID,
    ROLES,
    ROOT,
    Cell,
    Key,
    KeyCache,
    alive_key,
    alive_sub,
    cell_all,
    cell_key,
    cell_of,
    cells_around,
    cells_covering,
    check_run_id,
    event_key,
    event_log_key,
    event_sub,
    join_key,
    move_key,
    move_sub,
    parse_key,
    pose_all,
    pose_key,
    pose_sub,
    ready_key,
    ready_sub,
    respawn_key,
    tick_key,
    view_all,
    view_block,
    view_key,
)
from .schemas import KINDS, MAX_LIST, MAX_PAGE, SCHEMAS, VERSION

__all__ = [
    "EVENTS",
    "KINDS",
    "MAX_CELL",
    "MAX_ID",
    "MAX_LIST",
    "MAX_PAGE",
    "ROLES",
    "ROOT",
    "SCHEMAS",
    "VERSION",
    "Cell",
    "Key",
    "KeyCache",
    "SeqTracker",
    "WireError",
    "alive_key",
    "alive_sub",
    "cell_all",
    "cell_key",
    "cell_of",
    "cells_around",
    "cells_covering",
    "check_run_id",
    "decode",
    "encode",
    "event_key",
    "event_log_key",
    "event_sub",
    "join_key",
    "move_key",
    "move_sub",
    "parse_key",
    "pose_all",
    "pose_key",
    "pose_sub",
    "ready_key",
    "ready_sub",
    "respawn_key",
    "tick_key",
    "view_all",
    "view_block",
    "view_key",
]

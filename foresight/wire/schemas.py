"""Every payload's schema: msgspec TypedDicts whose bounds are checked in C while decoding.

A schema decodes into a plain dict, keys in the order they came on the wire; fields not
in the schema are skipped (a newer minor sender), a missing one, a wrong type or a value
out of its bounds is a `msgspec.ValidationError` (foresight.wire.codec turns it into
`WireError`). What a type cannot say is checked after decoding, in `POST`: ids strictly
ascending, one x, y pair per id. docs/protocol.md, sections 4 and 5, is the same in prose.
The schema of a kind is also the static type of what `decode` returns for it.

Conventions, the same in every schema:
- bool and int are distinct on the wire (msgpack has both): True is not an int.
- `Float` is finite: the bounds ±DBL_MAX reject NaN and ±inf (every comparison with NaN
  fails). An int is accepted where a float is expected and decodes as a float.
- A pair like `pos` and every list of one type decode as lists, as msgpack-python did; the
  fixed-length entries of mixed types (a view's and a tick's `cells`, a tick's `respawns`,
  an event page's `events`) decode as named tuples (`CellState`, `TickCell`, `Respawn`,
  `LogEntry`): an array on the wire, read by field name.
"""

import operator
import sys
from collections.abc import Callable
from typing import Annotated, Any, Literal, NamedTuple, NotRequired, TypedDict, get_args

from msgspec import Meta

from .errors import WireError
from .keys import EVENTS, MAX_CELL, MAX_ID

VERSION = 2
MAX_LIST = 1 << 16  # ids, cells, respawns, times per message
MAX_PAGE = 256  # events per page of the world's event log (event_page)

_DBL = sys.float_info.max
Float = Annotated[float, Meta(ge=-_DBL, le=_DBL)]
Id = Annotated[int, Meta(ge=0, le=MAX_ID)]
CellC = Annotated[int, Meta(ge=-MAX_CELL, le=MAX_CELL)]
Tick = Annotated[int, Meta(ge=0, le=2**40)]
Vec2 = Annotated[list[Float], Meta(min_length=2, max_length=2)]
Ids = Annotated[list[Id], Meta(max_length=MAX_LIST)]
Coords = Annotated[list[Float], Meta(max_length=2 * MAX_LIST)]  # flat [x0, y0, x1, y1, ...]
Times = Annotated[list[Float], Meta(max_length=MAX_LIST)]


Str64 = Annotated[str, Meta(max_length=64)]  # at most 64 characters (code points)
Str128 = Annotated[str, Meta(max_length=128)]
Str512 = Annotated[str, Meta(max_length=512)]


# foresight.core.params.Config.to_dict(): {section: {key: scalar}}; ints are int64 (msgpack's uint64
# above 2^63 - 1 and -2^63 itself are refused)
Scalar = bool | str | Annotated[int, Meta(ge=-(2**63) + 1, le=2**63 - 1)] | Float
Config = Annotated[dict[str, Annotated[dict[Str64, Scalar], Meta(max_length=64)]], Meta(max_length=32)]


assert VERSION == 2, "Common.v below names the version as a literal: change both"


class Common(TypedDict):
    """The fields of every payload: protocol version, the sender's seq, its clock's time (s)."""

    v: Literal[2]  # VERSION (a type takes the literal itself); any other value is refused
    seq: Annotated[int, Meta(ge=0, le=2**63 - 1)]
    time: Float


class CellMsg(Common):
    """The world's state of one cell at tick t, on cell_key: the robots and obstacles in it;
    sent for every occupied cell before the tick itself, when the world puts cell states (for
    observers). Ids ascending, positions as a flat [x0, y0, x1, y1, ...] in the same order."""

    t: Tick
    cx: CellC
    cy: CellC
    robots: Ids
    robot_xy: Coords
    obstacles: Ids
    obstacle_xy: Coords
    # realtime relay: each robot's pose sample time (its own clock), in `robots` order
    robot_time: NotRequired[Times]


class CellState(NamedTuple):
    """One cell's state inside a view, [cx, cy, robots, robot_xy, obstacles, obstacle_xy] on
    the wire: the fields of a `cell` message as an array (no map: nothing unknown can hide
    inside)."""

    cx: CellC
    cy: CellC
    robots: Ids
    robot_xy: Coords
    obstacles: Ids
    obstacle_xy: Coords


class ViewMsg(Common):
    """The view of cell (cx, cy) at tick t, on view_key: the state of every occupied cell of
    its view_block (the cells a robot anywhere in it may sense), ascending (cx, cy); sent
    for every cell holding a robot, before the tick. Realtime relay: robot_time, one list
    per cell (in `cells` order) of one sample time per robot."""

    t: Tick
    cx: CellC
    cy: CellC
    cells: Annotated[list[CellState], Meta(max_length=MAX_LIST)]
    robot_time: NotRequired[Annotated[list[Times], Meta(max_length=MAX_LIST)]]


class TickCell(NamedTuple):
    """An occupied cell in a tick, [cx, cy, robots, obstacles] on the wire."""

    cx: CellC
    cy: CellC
    robots: Ids
    obstacles: Ids


class Respawn(NamedTuple):
    """A robot's new life in a tick, [id, x, y] on the wire: it starts at (x, y) at t."""

    id: Id
    x: Float
    y: Float


class TickMsg(Common):
    """The world's tick: who is in which cell, who starts a new life at t; end: run over."""

    t: Tick
    end: bool
    cells: Annotated[list[TickCell], Meta(max_length=MAX_LIST)]
    respawns: Annotated[list[Respawn], Meta(max_length=MAX_LIST)]


class MoveMsg(Common):
    """A robot's decided position for tick t + 1 (before the collision judge)."""

    t: Tick
    id: Id
    pos: Vec2


class RespawnMsg(Common):
    """World -> robot: your new life starts at pos at tick t; reply with `ready`."""

    t: Tick
    id: Id
    pos: Vec2


class ReadyMsg(Common):
    """Robot -> world: ready for the new life a `respawn` of tick t ordered."""

    t: Tick
    id: Id


class JoinRequestMsg(Common):
    """Robot -> world, on join_key: the id it wants (None: any), its pid and host."""

    want: Id | None
    pid: Annotated[int, Meta(ge=0, le=2**31)]
    host: Str128


class JoinReplyMsg(Common):
    """World -> robot: ok, or why not; the id granted, its spawn position and first tick,
    the run's config and terms (docs/protocol.md, sections 5 and 6)."""

    ok: bool
    error: Str512
    id: Id
    pos: Vec2
    t: Tick
    m: Annotated[int, Meta(ge=0, le=MAX_LIST)]
    cell_size: Float
    config: Config
    pose_deadline: Float
    steps: Tick
    # the clock of the run (absent: lockstep); realtime: control rate (Hz), how long a
    # neighbour's pose stays valid (s), and whether the world relays the robots' poses in
    # its cell states (robots then read each other from the cells, not from the pose keys)
    clock: NotRequired[Literal["lockstep", "realtime"]]
    rate: NotRequired[Float]
    expire: NotRequired[Float]
    relay: NotRequired[bool]


class PoseMsg(Common):
    """Realtime clock: a robot's own pose, sampled at `time` (its wall clock), on pose_key;
    t counts its control periods, life its lives (1 + respawns)."""

    t: Tick
    id: Id
    pos: Vec2
    life: Annotated[int, Meta(ge=1, le=2**31)]


class CollisionMsg(Common):
    """Event: `robot` hit `obstacle` in the step ending at `tick`; it respawns at `pos`."""

    tick: Tick
    robot: Id
    obstacle: Id
    pos: Vec2


class LostMsg(Common):
    """Event: `robot` left the run after `tick`, and why (`reason`)."""

    tick: Tick
    robot: Id
    reason: Str64


class JoinedMsg(Common):
    """Event: `robot` joined at `pos`, taking part from `tick`."""

    tick: Tick
    robot: Id
    pos: Vec2


class EventQueryMsg(Common):
    """Orchestrator -> world, on event_log_key: the events of the log from position `since`
    on (0: the first event the world published), at most `limit` of them."""

    since: Tick
    limit: Annotated[int, Meta(ge=1, le=MAX_PAGE)]


EVENT_BYTES = 512  # == SCHEMAS["collision" | "lost" | "joined"][0], checked below
EventKind = Literal["collision", "lost", "joined"]  # == keys.EVENTS, checked below
EventMsg = CollisionMsg | LostMsg | JoinedMsg  # what an event's payload decodes into


class LogEntry(NamedTuple):
    """One event of the world's event log, [kind, payload] on the wire: the payload exactly
    as published on event_key(kind), decoded (and validated) as its kind by the reader."""

    kind: EventKind
    payload: Annotated[bytes, Meta(max_length=EVENT_BYTES)]


class EventPageMsg(Common):
    """World -> orchestrator: the reply to an event_query. `events` are the log's entries
    since, since + 1, ...; `total` is how many events the log held when the world answered
    (the next page starts at since + len(events); there is more while that is below total)."""

    since: Tick
    total: Tick
    events: Annotated[list[LogEntry], Meta(max_length=MAX_PAGE)]


# what decode returns, whatever the kind (each kind's own type: codec.decode's overloads)
Message = (CellMsg | ViewMsg | TickMsg | MoveMsg | RespawnMsg | ReadyMsg | JoinRequestMsg | JoinReplyMsg
           | PoseMsg | CollisionMsg | LostMsg | JoinedMsg | EventQueryMsg | EventPageMsg)

# kind -> (max payload bytes, schema)
SCHEMAS: dict[str, tuple[int, type]] = {
    "cell": (1 << 20, CellMsg),
    "view": (1 << 22, ViewMsg),
    "tick": (1 << 22, TickMsg),
    "move": (256, MoveMsg),
    "respawn": (256, RespawnMsg),
    "ready": (256, ReadyMsg),
    "join_request": (1024, JoinRequestMsg),
    "join_reply": (1 << 16, JoinReplyMsg),
    "pose": (256, PoseMsg),
    "collision": (512, CollisionMsg),
    "lost": (512, LostMsg),
    "joined": (512, JoinedMsg),
    "event_query": (256, EventQueryMsg),
    "event_page": (1 << 18, EventPageMsg),  # MAX_PAGE events of EVENT_BYTES and their framing
}
assert get_args(EventKind) == EVENTS and all(SCHEMAS[k][0] == EVENT_BYTES for k in EVENTS)
assert MAX_PAGE * (EVENT_BYTES + 16) + 256 <= SCHEMAS["event_page"][0]  # a full page of full events fits
KINDS = tuple(SCHEMAS)


# ------------------------------------------------------------ checks across fields
# (run once per message on every node: C-level passes, and none for lists of 0 or 1 ids)
_lt = operator.lt


def _ascending(ids: list[int]) -> bool:
    return len(ids) < 2 or all(map(_lt, ids, ids[1:]))


def _cell_post(msg: CellMsg) -> CellMsg:
    robots, obstacles = msg["robots"], msg["obstacles"]
    if len(msg["robot_xy"]) != 2 * len(robots) or len(msg["obstacle_xy"]) != 2 * len(obstacles):
        raise WireError("cell: need one x, y pair per robot and per obstacle (flat lists of x, y pairs)")
    if "robot_time" in msg and len(msg["robot_time"]) != len(robots):
        raise WireError("cell: need one robot_time per robot")
    if not (_ascending(robots) and _ascending(obstacles)):
        raise WireError(f"cell: expected ids in strictly ascending order, got {robots!r:.80} {obstacles!r:.80}")
    return msg


def _view_post(msg: ViewMsg) -> ViewMsg:
    cells = msg["cells"]
    times = msg.get("robot_time")
    if times is not None and len(times) != len(cells):
        raise WireError("view: need one robot_time list per cell")
    last: tuple[int, int] | None = None
    lt = _lt
    for i, (cx, cy, robots, rxy, obstacles, oxy) in enumerate(cells):  # one robot takes one a tick: inlined
        n = len(robots)
        if len(rxy) != 2 * n or len(oxy) != 2 * len(obstacles) or (times is not None and len(times[i]) != n):
            raise WireError(f"view: cell {(cx, cy)}: need one x, y pair per robot and per obstacle, and one "
                            "robot_time per robot")
        if (n > 1 and not all(map(lt, robots, robots[1:]))) or (
                len(obstacles) > 1 and not all(map(lt, obstacles, obstacles[1:]))):
            raise WireError(f"view: cell {(cx, cy)}: expected ids in strictly ascending order")
        if last is not None and (cx, cy) <= last:
            raise WireError(f"view: expected cells in strictly ascending (cx, cy) order, got {(cx, cy)} after {last}")
        last = (cx, cy)
    return msg


def _tick_post(msg: TickMsg) -> TickMsg:
    respawns = msg["respawns"]
    if len(respawns) > 1 and not _ascending([r.id for r in respawns]):
        raise WireError(f"tick.respawns: expected ids in strictly ascending order, got {respawns!r:.80}")
    return msg


def _page_post(msg: EventPageMsg) -> EventPageMsg:
    events = msg["events"]
    if events and msg["since"] + len(events) > msg["total"]:
        raise WireError(f"event_page: events {msg['since']}..{msg['since'] + len(events) - 1} "
                        f"past the log's total {msg['total']}")
    return msg


# kind -> its check across fields (the message itself, checked, or WireError)
POST: dict[str, Callable[[Any], Any]] = {"cell": _cell_post, "view": _view_post, "tick": _tick_post,
                                         "event_page": _page_post}

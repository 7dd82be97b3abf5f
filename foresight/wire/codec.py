"""encode / decode: one payload of a kind to msgpack bytes and back, validated both ways.

Decoding is one msgspec call per message (the schema's types and bounds are checked in C
while the bytes are read) plus the few checks across fields of `schemas.POST`; a payload
with fields the schema does not know is also read whole by msgpack-python, so what msgspec
skips obeys the rules it always did (`_vet_skipped`). Every failure, whatever the bytes,
is a `WireError`. What `decode` returns is typed by its kind (the overloads below: `decode("tick",
...)` is a `TickMsg`), so a reader's field names and row fields are checked by mypy.
Encoding writes the same bytes as
``msgpack.packb(msg, use_bin_type=True)`` (ints in their shortest form, floats as float64,
str as str, map keys in the order given) and then decodes them, so a sender never puts
on the wire what a receiver would refuse.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable
from typing import Any, Literal, overload

import msgpack
import msgspec

from .errors import WireError
from .schemas import (
    POST,
    SCHEMAS,
    VERSION,
    CellMsg,
    CollisionMsg,
    EventKind,
    EventMsg,
    EventPageMsg,
    EventQueryMsg,
    JoinedMsg,
    JoinReplyMsg,
    JoinRequestMsg,
    LostMsg,
    Message,
    MoveMsg,
    PoseMsg,
    ReadyMsg,
    RespawnMsg,
    TickMsg,
    ViewMsg,
)


def _to_plain(obj: Any) -> Any:
    """numpy arrays and scalars (msgspec's enc_hook: called only for types it lacks)."""
    tolist = getattr(obj, "tolist", None)
    if tolist is None:
        raise TypeError(f"cannot put a {type(obj).__name__} on the wire")
    return tolist()


_ENCODER = msgspec.msgpack.Encoder(enc_hook=_to_plain)
# kind -> (max payload bytes, the schema's decode, its check across fields or None)
_KINDS: dict[str, tuple[int, Any, Any]] = {
    kind: (limit, msgspec.msgpack.Decoder(schema).decode, POST.get(kind))
    for kind, (limit, schema) in SCHEMAS.items()
}


def _unknown(kind: Any) -> WireError:
    return WireError(f"unknown message kind {kind!r:.80}")


# one overload per kind: a static type only (msgspec builds the dicts and named tuples the
# schema names; nothing is converted at run time)
@overload
def decode(kind: Literal["cell"], data: bytes) -> CellMsg:
    """A cell's state (world -> observers)."""
@overload
def decode(kind: Literal["view"], data: bytes) -> ViewMsg:
    """A cell's view (world -> the robots in it)."""
@overload
def decode(kind: Literal["tick"], data: bytes) -> TickMsg:
    """The tick (world -> every node)."""
@overload
def decode(kind: Literal["move"], data: bytes) -> MoveMsg:
    """A robot's move (robot -> world)."""
@overload
def decode(kind: Literal["respawn"], data: bytes) -> RespawnMsg:
    """A respawn order (world -> that robot)."""
@overload
def decode(kind: Literal["ready"], data: bytes) -> ReadyMsg:
    """A robot's ready after a respawn (robot -> world)."""
@overload
def decode(kind: Literal["join_request"], data: bytes) -> JoinRequestMsg:
    """A join request (robot -> world, a query)."""
@overload
def decode(kind: Literal["join_reply"], data: bytes) -> JoinReplyMsg:
    """The world's answer to a join request."""
@overload
def decode(kind: Literal["pose"], data: bytes) -> PoseMsg:
    """A robot's pose (realtime clock)."""
@overload
def decode(kind: Literal["collision"], data: bytes) -> CollisionMsg:
    """A collision event (world -> anyone)."""
@overload
def decode(kind: Literal["lost"], data: bytes) -> LostMsg:
    """A lost robot event (world -> anyone)."""
@overload
def decode(kind: Literal["joined"], data: bytes) -> JoinedMsg:
    """A joined robot event (world -> anyone)."""
@overload
def decode(kind: Literal["event_query"], data: bytes) -> EventQueryMsg:
    """A page request to the event log (orchestrator -> world, a query)."""
@overload
def decode(kind: Literal["event_page"], data: bytes) -> EventPageMsg:
    """A page of the event log (the world's answer)."""
@overload
def decode(kind: EventKind, data: bytes) -> EventMsg:
    """One of the three events, by its kind."""
@overload
def decode(kind: str, data: bytes) -> Message:
    """A kind known only at run time."""
def decode(kind: str, data: bytes) -> Any:
    """Parse and validate one payload of `kind`; raises WireError on anything wrong."""
    try:
        limit, dec, post = _KINDS[kind]
    except (KeyError, TypeError):
        raise _unknown(kind) from None
    if type(data) is not bytes:
        if not isinstance(data, bytes | bytearray | memoryview):
            raise WireError(f"{kind}: payload must be bytes, got {type(data).__name__}")
        data = bytes(data)  # a memoryview's len counts items, not bytes; and it may be strided
    if len(data) > limit:
        raise WireError(f"{kind}: {len(data)} bytes exceeds the limit {limit}")
    try:
        msg = dec(data)
    except msgspec.ValidationError as e:
        raise WireError(_explain(kind, str(e))) from None
    except msgspec.DecodeError as e:
        raise WireError(f"{kind}: not valid msgpack: {e}") from None
    except RecursionError:  # msgspec skips unknown fields recursively: deep nesting ends here
        raise WireError(f"{kind}: not valid msgpack: nested too deeply") from None
    b = data[0]  # a map's header (it decoded into one): fixmap, map16 or map32
    if (b - 0x80 if b <= 0x8F else int.from_bytes(data[1:3] if b == 0xDE else data[1:5])) != len(msg):
        _vet_skipped(kind, data)
    return msg if post is None else post(msg)


def _vet_skipped(kind: str, data: bytes) -> None:
    """Fields this node does not know (or a repeated key) were skipped: msgspec checked that
    they are well-formed msgpack, not what is inside. Hold them to the rules they always had
    (msgpack-python's: every string UTF-8, every map key a string); only such payloads pay."""
    try:
        msgpack.unpackb(data, raw=False, strict_map_key=True)
    except Exception as e:  # msgpack raises several unrelated types for garbage
        raise WireError(f"{kind}: not valid msgpack in a field it does not know: {type(e).__name__}: {e}") from None


_DBL = sys.float_info.max
_NOT_FINITE = (f"Expected `float` >= {-_DBL!r}", f"Expected `float` <= {_DBL!r}")  # schemas.Float


def _explain(kind: str, why: str) -> str:
    """msgspec's message (it names the field: "... - at `$.pos[1]`"), with the kind."""
    for prefix in _NOT_FINITE:
        if why.startswith(prefix):
            return f"{kind}: Expected a finite `float` (no NaN, no ±inf){why[len(prefix):]}"
    if why.endswith("at `$.v`") or why == "Object missing required field `v`":
        return f"{kind}: unsupported version (this node speaks {VERSION}): {why}"
    if why.startswith("Expected `object`, got"):
        return f"{kind}: payload must be a map: {why}"
    return f"{kind}: {why}"


def encode(kind: str, *, seq: int, time: float, **fields: Any) -> bytes:
    """Build and validate a payload; numpy scalars/arrays become plain floats and ints."""
    try:
        limit = _KINDS[kind][0]
    except (KeyError, TypeError):
        raise _unknown(kind) from None
    try:
        data = _ENCODER.encode({"v": VERSION, "seq": seq, "time": time, **fields})
    except (TypeError, ValueError, OverflowError) as e:
        raise WireError(f"{kind}: cannot encode: {e}") from None
    if len(data) > limit:
        raise WireError(f"{kind}: {len(data)} bytes exceeds the limit {limit}")
    decode(kind, data)  # senders validate too
    return data


class SeqTracker:
    """Drops duplicates and reordered messages: per sender, seq must increase."""

    def __init__(self) -> None:
        self.last: dict[Any, int] = {}
        self.dropped = 0

    def accept(self, sender: Any, seq: int) -> bool:
        """Whether `seq` from `sender` is new (above its last); counts the rest in `dropped`."""
        last = self.last.get(sender)
        if last is not None and seq <= last:
            self.dropped += 1
            return False
        self.last[sender] = seq
        return True

    def forget(self, senders: Iterable[Any]) -> None:
        """Drop the last seq of `senders` (gone): their next message is accepted whatever its seq."""
        for s in senders:
            self.last.pop(s, None)

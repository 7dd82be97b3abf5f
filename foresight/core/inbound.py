"""Receiving, for every node: a delivered sample's key is parsed and its handler called; a
malformed one (a key that does not parse, a payload that does not decode or validate) is
counted and dropped, never raised. Pure: the nodes' sessions call it on their loop."""

from __future__ import annotations

from collections.abc import Callable

from foresight import wire

__all__ = ["receive"]


def receive(keys: wire.KeyCache, key: str, handle: Callable[[wire.Key], None],
            malformed: Callable[[str, Exception], None]) -> None:
    """handle(parsed key); a WireError goes to malformed(what, error), what being "key" when
    the key itself does not parse, else the key's kind."""
    try:
        k = keys.parse(key)
    except wire.WireError as e:
        malformed("key", e)
        return
    try:
        handle(k)
    except wire.WireError as e:
        malformed(k.kind, e)

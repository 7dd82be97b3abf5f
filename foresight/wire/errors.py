"""The one error of the wire: anything malformed, a key or a payload, raises it."""

from foresight.core.errors import ForesightError


class WireError(ForesightError, ValueError):
    """A key or payload that does not follow the protocol."""

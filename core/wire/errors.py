"""The one error of the wire: anything malformed, a key or a payload, raises it."""


class WireError(ValueError):
    """A key or payload that does not follow the protocol."""

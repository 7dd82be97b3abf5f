"""The only package that imports zenoh: session config, the callback -> asyncio bridge,
liveliness, process hygiene. See docs/protocol.md for what travels over it."""

from .bus import Bus, BusError, Inbox, IncomingQuery, Ring, Sample
from .config import BusConfig, BusConfigError, add_bus_args, bus_config_from_args
from .proc import die_with_parent, exit_now, install_stop_signals, run_node
from .protocol import BusLike, Handle, Receiver, RingLike

__all__ = [
    "Bus",
    "BusConfig",
    "BusConfigError",
    "BusError",
    "BusLike",
    "Handle",
    "Inbox",
    "IncomingQuery",
    "Receiver",
    "Ring",
    "RingLike",
    "Sample",
    "add_bus_args",
    "bus_config_from_args",
    "die_with_parent",
    "exit_now",
    "install_stop_signals",
    "run_node",
]

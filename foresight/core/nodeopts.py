"""The world's, the agent's and attach's options: the one place their names, meanings and defaults live.

All are frozen keyword-only dataclasses, validated on construction (a bad value raises
`NodeOptionsError` naming the option and its flag). They travel as data: the launcher
builds them and hands each node its whole options object as a JSON file
(`--options-json FILE`, `options_to_data`); the nodes' command lines (`python -m world ...`,
`python -m agent ...`, what compose.yaml and people type) are generated from the same
fields (`node_parser`, `options_from_args`), so no default is written twice; so is
`foresight attach`'s (`AttachOptions`, orchestrator/fleet/attach.py). The bus flags
(`--connect`, `--mode`, `--lease-ms`, ...) are foresight.bus's, beside these.

Pure: no zenoh, no asyncio. The orchestrator imports this module, never agent/ or world/.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, NoReturn, TypeVar

from foresight import wire

from .errors import ForesightError

__all__ = ["AgentOptions", "AttachOptions", "NodeOptions", "NodeOptionsError", "WorldOptions", "add_option_args", "given_options",
           "node_parser", "options_from_args", "options_from_data", "options_to_data"]

T = TypeVar("T", bound="NodeOptions")


class NodeOptionsError(ForesightError, ValueError):
    """A node option with a bad value; the message names the option and its flag."""


# -- field kinds: each turns a command-line string or a JSON value into the field's value --
def _float(v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float | str):
        raise ValueError(f"expected a number, got {v!r}")
    x = float(v)
    if not math.isfinite(x):
        raise ValueError(f"expected a finite number, got {v!r}")
    return x


def _int(v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, int | str):
        raise ValueError(f"expected an integer, got {v!r}")
    return int(v)


def _str(v: Any) -> str:
    if not isinstance(v, str):
        raise ValueError(f"expected a string, got {v!r}")
    return v


def _path(v: Any) -> Path:
    return v if isinstance(v, Path) else Path(_str(v))


def _json_object(v: Any) -> str:
    """A JSON object, kept as its text (given as text on the command line, as an object in a file)."""
    if isinstance(v, str):
        try:
            v = json.loads(v)
        except ValueError as e:
            raise ValueError(f"not JSON: {e}") from None
    if not isinstance(v, dict):
        raise ValueError(f"expected a JSON object, got {v!r:.60}")
    return json.dumps(v, sort_keys=True)


def opt(default: Any, help: str, kind: Callable[[Any], Any] = _float, *, flag: str | None = None, choices: tuple[str, ...] = (),
        optional: bool = False, metavar: str | None = None) -> Any:
    """A node option: its default, its help, how to read it, its flag (default: --field-name)."""
    return field(default=default, metadata={"help": help, "kind": kind, "flag": flag, "choices": choices,
                                            "optional": optional, "metavar": metavar})


def _flag(f: dataclasses.Field[Any]) -> str:
    return f.metadata["flag"] or "--" + f.name.replace("_", "-")


def _name(cls: type, key: str) -> str:
    f = {f.name: f for f in fields(cls)}[key]
    return f"{key} ({_flag(f)})"


def _convert(f: dataclasses.Field[Any], v: Any) -> Any:
    if v is None and f.metadata["optional"]:
        return None
    try:
        out = f.metadata["kind"](v)
    except (TypeError, ValueError) as e:
        raise NodeOptionsError(f"{f.name} ({_flag(f)}): {e}") from None
    if f.metadata["choices"] and out not in f.metadata["choices"]:
        raise NodeOptionsError(f"{f.name} ({_flag(f)}) must be one of {', '.join(f.metadata['choices'])}, "
                               f"got {out!r}")
    return out


@dataclass(frozen=True, kw_only=True)
class NodeOptions:
    """What every node's options have: the run id. Checks every field's value on
    construction; each node's class adds its own rules (`_rules`)."""

    run: str = opt("", "run id: scopes every key (required)", _str)

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            conv = _convert(f, v)
            if conv != v or type(conv) is not type(v):
                object.__setattr__(self, f.name, conv)
        if self.run:
            try:
                wire.check_run_id(self.run)
            except wire.WireError as e:
                raise NodeOptionsError(f"{_name(type(self), 'run')}: {e}") from None
        for key, ok, what in self._rules():
            if not ok:
                raise NodeOptionsError(f"{_name(type(self), key)} {what}, got {getattr(self, key)!r}")

    def _rules(self) -> list[tuple[str, bool, str]]:
        return []


@dataclass(frozen=True, kw_only=True)
class WorldOptions(NodeOptions):
    """The world process. Deadlines in seconds: a robot whose move misses `move_deadline`
    stays where it was (and is told so); after `max_missed` misses in a row it is dropped."""

    config_json: Path | None = opt(None, "resolved config (Config.to_dict() as JSON); default: the "
                                   "calibrated defaults", _path, optional=True, metavar="FILE")
    out: Path | None = opt(None, "write events.jsonl, world.json, trajectory.npz here", _path, optional=True,
                           metavar="DIR")
    move_deadline: float = opt(5.0, "a robot's move for a tick must arrive within this long (s)")
    pose_deadline: float = opt(2.0, "announced to robots: how long they wait for a tick's cell states (s); "
                               "below --move-deadline")
    ready_deadline: float = opt(5.0, "a respawned robot must be ready within this long (s)")
    startup_timeout: float = opt(120.0, "start without the robots that have not joined after this long (s)")
    max_missed: int = opt(2, "drop a robot after this many missed moves in a row", _int)
    max_invalid: int = opt(3, "drop a robot after this many invalid moves (too far, outside the arena, not "
                           "finite; world/judge.py); each one is held at the robot's last pose", _int)
    cell_size: float | None = opt(None, "side of the spatial cells (default: the sensing range, plus a hair)",
                                  optional=True)
    refill_timeout: float = opt(0.0, "after a loss, wait up to this long (s) at the next tick for a "
                                "replacement to join (0: do not wait)")
    clock: str = opt("lockstep", "lockstep: the world's tick drives everyone; realtime: every node on its "
                     "own wall-clock period", _str, choices=("lockstep", "realtime"))
    rate: float = opt(10.0, "realtime: periods per second, the world's and the robots'")
    expire: float = opt(0.5, "realtime: robots forget a neighbour not heard from for this long (s)")
    silent_timeout: float = opt(30.0, "realtime: the world drops a robot it has heard nothing from for this long "
                                "(s), counted on its own clock less its own stalls (each world period counts at "
                                "most 1 / rate s): a busy machine's late poses never lose a robot")
    alive_grace: float = opt(5.0, "realtime: a robot whose liveliness token vanished is lost once it has been "
                             "gone this long (s, on the clock of --silent-timeout): a lease that lapsed on a busy "
                             "machine, or a router restart, costs no robot (0: at once, as lockstep)")
    poses: str = opt("relay", "realtime: robots read each other from the world's cell states (relay: fewer "
                     "deliveries) or from each other's pose messages (direct: fresher)", _str,
                     choices=("relay", "direct"))
    cell_states: str = opt("off", "also put every occupied cell's own `cell` state each tick, for observers "
                           "(the live view); robots read the per-cell views either way", _str,
                           choices=("off", "on"))

    def _rules(self) -> list[tuple[str, bool, str]]:
        return [("move_deadline", self.move_deadline > 0, "must be > 0"),
                ("pose_deadline", 0 < self.pose_deadline < self.move_deadline,
                 f"must be > 0 and below move_deadline ({self.move_deadline})"),
                ("ready_deadline", self.ready_deadline > 0, "must be > 0"),
                ("startup_timeout", self.startup_timeout >= 0, "must be >= 0"),
                ("max_missed", self.max_missed >= 1, "must be >= 1"),
                ("max_invalid", self.max_invalid >= 1, "must be >= 1"),
                ("cell_size", self.cell_size is None or self.cell_size > 0, "must be > 0"),
                ("refill_timeout", self.refill_timeout >= 0, "must be >= 0"),
                ("rate", 0.1 <= self.rate <= 1000, "must be in [0.1, 1000] Hz"),
                ("expire", self.expire > 0, "must be > 0"),
                ("silent_timeout", self.silent_timeout > 0, "must be > 0"),
                ("alive_grace", self.alive_grace >= 0, "must be >= 0")]

    @property
    def relay(self) -> bool:
        """Realtime: the world relays every robot's newest pose in its cell states."""
        return self.poses == "relay"


@dataclass(frozen=True, kw_only=True)
class AgentOptions(NodeOptions):
    """One robot process. Its clock, rate and deadlines come from the world (the join reply)."""

    want_id: int | None = opt(None, "ask for this robot id (default: the world picks)", _int, flag="--id",
                              optional=True)
    stats_dir: Path | None = opt(None, "write agent-<id>.json with counters on exit", _path, optional=True,
                                 metavar="DIR")
    join_timeout: float = opt(60.0, "keep asking to join this long (s): the world may start after us")
    idle_timeout: float = opt(120.0, "no tick for this long (s): give up")
    world_grace: float = opt(5.0, "the world's liveliness token gone this long (s): give up (debounces "
                             "router restarts)")
    faults: str | None = opt(None, 'message faults to inject into our own bus: {"seed": S, "windows": '
                             '[{"from": tick, "until": tick, "drop_out": p, "drop_in": p, "delay_out": s, '
                             '"delay_in": s}]}', _json_object, flag="--faults-json", optional=True, metavar="JSON")

    def _rules(self) -> list[tuple[str, bool, str]]:
        return [("want_id", self.want_id is None or self.want_id >= 0, "must be >= 0"),
                ("join_timeout", self.join_timeout > 0, "must be > 0"),
                ("idle_timeout", self.idle_timeout > 0, "must be > 0"),
                ("world_grace", self.world_grace > 0, "must be > 0")]


@dataclass(frozen=True, kw_only=True)
class AttachOptions(NodeOptions):
    """`foresight attach` (orchestrator/fleet/attach.py): record a fleet started elsewhere.
    It starts nothing; its bus (the router, the lease, credentials) is a BusConfig beside these."""

    out: Path = opt(Path("runs"), "parent of the run directory", _path)
    config_json: Path | None = opt(None, "the run's config (the world's --config-json), for the summary", _path,
                                   optional=True)
    world_dir: Path | None = opt(None, "the world's --out directory, if readable: cross-check", _path,
                                 optional=True)
    ready_file: Path | None = opt(None, "create this file once subscribed (a healthcheck)", _path, optional=True)
    timeout: float = opt(0.0, "give up after this many seconds; 0: never")
    world_grace: float = opt(5.0, "the world's token gone this long without the end tick: the world is lost")
    linger: float = opt(30.0, "after the end tick, wait at most this long for the world to exit")

    def _rules(self) -> list[tuple[str, bool, str]]:
        return [("timeout", self.timeout >= 0, "must be >= 0"),
                ("world_grace", self.world_grace > 0, "must be > 0"),
                ("linger", self.linger >= 0, "must be >= 0")]


# -- as data ------------------------------------------------------------------------------
def options_to_data(opts: Any) -> dict[str, Any]:
    """JSON-able: every field (paths as strings, the faults spec as an object)."""
    out = {}
    for f in fields(opts):
        v = getattr(opts, f.name)
        if isinstance(v, Path):
            v = str(v)
        elif f.metadata["kind"] is _json_object and v is not None:
            v = json.loads(v)
        out[f.name] = v
    return out


def options_from_data(cls: type[T], data: Any, source: str = "options") -> T:
    """Strict: an unknown key is an error naming it and the source."""
    if not isinstance(data, dict):
        raise NodeOptionsError(f"{source}: expected a JSON object of {cls.__name__} fields")
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise NodeOptionsError(f"{source}: unknown option {unknown[0]!r} (known: {', '.join(sorted(known))})")
    try:
        return cls(**data)
    except NodeOptionsError as e:
        raise NodeOptionsError(f"{source}: {e}") from None


def _read_options(cls: type[T], path: Path) -> T:
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise NodeOptionsError(f"--options-json {path}: cannot read it: {e}") from None
    return options_from_data(cls, data, f"--options-json {path}")


# -- as a command line --------------------------------------------------------------------
class _OneLineParser(argparse.ArgumentParser):
    """An operator's mistake is one line saying what to do, and exit code 2."""

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: {message} (see {self.prog} --help)", file=sys.stderr)
        raise SystemExit(2)


def add_option_args(parser: argparse.ArgumentParser, cls: type, only: tuple[str, ...] | None = None,
                    flags: dict[str, str] | None = None, required: tuple[str, ...] = ()) -> None:
    """One flag per field (or those in `only`), named --field-name unless renamed in `flags`;
    those in `required` must be given. Given flags only: absent ones stay absent from the
    namespace (`given_options`)."""
    for f in fields(cls):
        if only is not None and f.name not in only:
            continue
        md = f.metadata
        help_ = md["help"] + (f" (default: {f.default})" if f.default not in (None, "") else "")
        parser.add_argument((flags or {}).get(f.name, _flag(f)), dest=f.name, default=argparse.SUPPRESS,
                            help=help_.replace("%", "%%"), choices=md["choices"] or None, metavar=md["metavar"],
                            required=f.name in required)


def given_options(cls: type, ns: argparse.Namespace) -> dict[str, Any]:
    """The fields of `cls` given on the command line, as strings (the dataclass converts them).
    An empty value is not given: the default holds (compose.yaml passes `${VAR:-}`)."""
    return {f.name: v for f in fields(cls) if (v := getattr(ns, f.name, "")) != ""}


def node_parser(cls: type, prog: str, description: str) -> argparse.ArgumentParser:
    """A node's parser: --options-json FILE, then one flag per option (overriding the file)."""
    ap = _OneLineParser(prog=prog, description=description)
    ap.add_argument("--options-json", type=Path, metavar="FILE",
                    help=f"the whole {cls.__name__} as a JSON object (written by the launcher); flags given "
                         "as well override its fields")
    add_option_args(ap, cls)
    return ap


def options_from_args(cls: type[T], ns: argparse.Namespace) -> T:
    """The options of a parsed node command line (`node_parser`); the run id is required."""
    base = _read_options(cls, ns.options_json) if getattr(ns, "options_json", None) else cls()
    opts = dataclasses.replace(base, **given_options(cls, ns))
    if not opts.run:
        raise NodeOptionsError("--run RUN is required (or \"run\" in --options-json)")
    return opts

"""Reading parameters strictly: TOML files, nested mappings, dotted overrides, --set items.

The rules every source of parameters follows, whatever its shape (a TOML file, a run's
config.json, a join reply, ``Config.replace(run__robots=20)``, ``--set run.robots=20``): an
unknown section or key is an error naming it, the source and the known ones; a value must
have its field's type (a TOML integer may fill a float, a boolean is never a number, a float
is finite); a value its dataclass rejects keeps the dataclass's message, with the source.
Every such error is a `ConfigError`.

This module knows no particular parameters, so the dataclasses can use it:
foresight.core.params applies it to `Config` (`config_from_mapping`, `load_config`,
`Config.replace`) and adds Config's own rule (what [density] derives is not also given).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from foresight.core.errors import ForesightError

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

__all__ = ["ConfigError", "nest_dotted", "parse_set_items", "read_toml", "replace_sections"]

T = TypeVar("T", bound="DataclassInstance")


class ConfigError(ForesightError, ValueError):
    """A configuration value or key is wrong; the message names the key and the source."""


def _coerce(section: str, key: str, ftype: str, value: Any, source: str) -> Any:
    """Check one value against the dataclass field's type (TOML ints may fill floats)."""
    where = f"{section}.{key} in {source}"
    if isinstance(value, bool):
        if ftype != "bool":
            raise ConfigError(f"{where}: expected {ftype}, got a boolean")
        return value
    if ftype == "float":
        if not isinstance(value, int | float) or not math.isfinite(value):
            raise ConfigError(f"{where}: expected a finite number, got {value!r}")
        return float(value)
    if ftype == "int":
        if not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    # Literal string types
    if not isinstance(value, str):
        raise ConfigError(f"{where}: expected a string, got {value!r}")
    return value


def _section_types(cls: type) -> dict[str, str]:
    """{field: "float" | "int" | "bool" | "str"} of a section's dataclass (Literals are strings)."""
    out = {}
    for f in dataclasses.fields(cls):
        t = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
        out[f.name] = t if t in ("float", "int", "bool") else "str"
    return out


def replace_sections(base: T, data: Mapping[str, Any], source: str) -> T:
    """A copy of `base`, a dataclass whose fields are dataclasses (its sections), with the
    values of `data` ({section: {key: value}}) put in; what `data` leaves out keeps
    `base`'s value. Unknown sections and keys, values of the wrong type and values the
    section rejects raise ConfigError naming the key and `source`."""
    sections = {f.name for f in dataclasses.fields(base)}
    kwargs: dict[str, Any] = {}
    for sname, sval in data.items():
        if sname not in sections:
            raise ConfigError(f"unknown section [{sname}] in {source}; known: {sorted(sections)}")
        if not isinstance(sval, dict):
            raise ConfigError(f"[{sname}] in {source} must be a table")
        current = getattr(base, sname)
        types = _section_types(type(current))
        vals = {}
        for k, v in sval.items():
            if k not in types:
                raise ConfigError(f"unknown key {sname}.{k} in {source}; known: {sorted(types)}")
            vals[k] = _coerce(sname, k, types[k], v, source)
        try:
            kwargs[sname] = dataclasses.replace(current, **vals)
        except ConfigError as e:
            raise ConfigError(f"{e} (in {source})") from None
    return dataclasses.replace(base, **kwargs)


def nest_dotted(dotted: Mapping[str, Any], source: str) -> dict[str, dict[str, Any]]:
    """{"section.key": value} -> {section: {key: value}}; a key without a section is an error."""
    nested: dict[str, dict[str, Any]] = {}
    for key, v in dotted.items():
        sec, _, k = key.partition(".")
        if not k:
            raise ConfigError(f"override {key!r} in {source}: expected section.key")
        nested.setdefault(sec, {})[k] = v
    return nested


def read_toml(path: str | Path, error: type[Exception] = ConfigError, what: str = "config file") -> dict[str, Any]:
    """A TOML file as a dict; a missing or malformed file raises `error` naming the file."""
    p = Path(path)
    try:
        return tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise error(f"{what} not found: {p}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise error(f"{p}: cannot read it: {e}") from None
    except tomllib.TOMLDecodeError as e:
        raise error(f"{p}: not valid TOML: {e}") from None


def parse_set_items(items: list[str] | None) -> dict[str, Any]:
    """Command-line ``section.key=value`` items -> {dotted key: value}; the value is read as
    a TOML value (0.5, 3, "poly", true), or taken as a bare string if it is not one."""
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, raw = item.partition("=")
        if not sep or "." not in key:
            raise ConfigError(f"--set {item!r}: expected section.key=value")
        try:
            out[key.strip()] = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            out[key.strip()] = raw
    return out

"""The strict reading of parameters (foresight.core.config_io), on a small dataclass of its own:
every error names the key and the source; nothing of Config's is needed."""

from dataclasses import dataclass, field
from typing import Literal

import pytest

from foresight.core.config_io import ConfigError, nest_dotted, parse_set_items, read_toml, replace_sections
from foresight.core.errors import ForesightError


@dataclass(frozen=True, kw_only=True)
class Motor:
    speed: float = 1.0
    gears: int = 3
    reverse: bool = False
    mode: Literal["eco", "sport"] = "eco"

    def __post_init__(self) -> None:
        if self.gears < 1:
            raise ConfigError("motor.gears: must be >= 1")


@dataclass(frozen=True, kw_only=True)
class Lamp:
    watts: float = 5.0


@dataclass(frozen=True, kw_only=True)
class Machine:
    motor: Motor = field(default_factory=Motor)
    lamp: Lamp = field(default_factory=Lamp)


def test_sections_are_replaced_and_what_is_left_out_keeps_its_value():
    base = Machine(lamp=Lamp(watts=7.0))
    got = replace_sections(base, {"motor": {"speed": 2, "mode": "sport", "reverse": True}}, "m.toml")
    assert got == Machine(motor=Motor(speed=2.0, mode="sport", reverse=True), lamp=Lamp(watts=7.0))
    assert type(got.motor.speed) is float  # a TOML integer fills a float field as a float
    assert replace_sections(base, {}, "m.toml") == base


@pytest.mark.parametrize(("data", "match"), [
    ({"motors": {"speed": 1.0}}, r"unknown section \[motors\] in m\.toml; known: \['lamp', 'motor'\]"),
    ({"motor": {"sped": 1.0}}, r"unknown key motor\.sped in m\.toml; known: \['gears', 'mode', 'reverse', 'speed'\]"),
    ({"motor": 3}, r"\[motor\] in m\.toml must be a table"),
    ({"motor": {"speed": True}}, r"motor\.speed in m\.toml: expected float, got a boolean"),
    ({"motor": {"speed": float("nan")}}, r"motor\.speed in m\.toml: expected a finite number"),
    ({"motor": {"speed": "fast"}}, r"motor\.speed in m\.toml: expected a finite number, got 'fast'"),
    ({"motor": {"gears": 2.5}}, r"motor\.gears in m\.toml: expected an integer, got 2\.5"),
    ({"motor": {"mode": 1}}, r"motor\.mode in m\.toml: expected a string, got 1"),
    ({"motor": {"gears": 0}}, r"^motor\.gears: must be >= 1 \(in m\.toml\)$"),  # the section's own check, sourced
])
def test_every_bad_section_key_or_value_is_named_with_its_source(data, match):
    with pytest.raises(ConfigError, match=match):
        replace_sections(Machine(), data, "m.toml")


def test_dotted_keys_nest_by_section():
    assert nest_dotted({"motor.speed": 2, "motor.gears": 4, "lamp.watts": 1}, "overrides") == {
        "motor": {"speed": 2, "gears": 4}, "lamp": {"watts": 1}}
    with pytest.raises(ConfigError, match=r"override 'speed' in --set: expected section\.key"):
        nest_dotted({"speed": 2}, "--set")


def test_set_items_are_toml_values_or_bare_strings():
    assert parse_set_items(["run.robots=20", "prediction.scaling=exp", 'a.b="x y"', "a.c=true", " a.d =0.5"]) == {
        "run.robots": 20, "prediction.scaling": "exp", "a.b": "x y", "a.c": True, "a.d": 0.5}
    assert parse_set_items(None) == {}
    for bad in ("run.robots", "robots=3"):
        with pytest.raises(ConfigError, match=rf"--set '{bad}': expected section\.key=value"):
            parse_set_items([bad])


class PlanError(ForesightError, ValueError):
    pass


def test_a_toml_file_that_is_missing_unreadable_or_malformed_is_named(tmp_path):
    good = tmp_path / "good.toml"
    good.write_text('seed = 3\n[run]\nmethod = "pred"\n')
    assert read_toml(good) == {"seed": 3, "run": {"method": "pred"}}
    with pytest.raises(ConfigError, match=r"^config file not found: .*nope\.toml$"):
        read_toml(tmp_path / "nope.toml")
    with pytest.raises(PlanError, match=r"^fault plan not found: "):  # the caller's error and words
        read_toml(tmp_path / "nope.toml", PlanError, "fault plan")
    with pytest.raises(ConfigError, match=r"tmp.*: cannot read it: "):
        read_toml(tmp_path)  # a directory
    (tmp_path / "latin1.toml").write_bytes(b'name = "\xe9"\n')
    with pytest.raises(ConfigError, match=r"latin1\.toml: cannot read it: "):
        read_toml(tmp_path / "latin1.toml")
    (tmp_path / "bad.toml").write_text("[run\n")
    with pytest.raises(ConfigError, match=r"bad\.toml: not valid TOML: "):
        read_toml(tmp_path / "bad.toml")

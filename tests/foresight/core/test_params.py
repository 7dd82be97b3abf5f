"""Config read strictly: unknown keys and bad values name the key and the file (the rules
themselves, on a dataclass of their own: test_config_io.py), the defaults, constant density."""

import dataclasses

import pytest

from foresight.core.params import Config, ConfigError, load_config


def _write(tmp_path, text):
    p = tmp_path / "cfg.toml"
    p.write_text(text)
    return p


def test_defaults_are_the_paper_setup():
    c = Config()
    assert (c.arena.radius, c.arena.sides, c.robot.sensing_range) == (18.0, 8, 8.0)
    assert (c.potential.w_robot, c.potential.w_obstacle, c.potential.h) == (1.0, 6.0, 1.0)
    assert (c.run.robots, c.obstacles.count, c.obstacles.speed_ratio) == (80, 3, 1.5)


def test_load_partial_file_keeps_defaults(tmp_path):
    p = _write(tmp_path, "[run]\nrobots = 20\n[prediction]\neta = 0.6\n")
    c = load_config(p)
    assert c.run.robots == 20 and c.prediction.eta == 0.6 and c.robot.sensing_range == 8.0


def test_unknown_key_names_key_and_file(tmp_path):
    p = _write(tmp_path, "[robot]\nsensing_rnage = 5\n")
    with pytest.raises(ConfigError, match=r"robot\.sensing_rnage.*cfg\.toml"):
        load_config(p)


def test_unknown_section(tmp_path):
    with pytest.raises(ConfigError, match=r"\[robots\].*cfg\.toml"):
        load_config(_write(tmp_path, "[robots]\nstep = 1\n"))


def test_wrong_type_names_key_and_file(tmp_path):
    with pytest.raises(ConfigError, match=r"run\.robots in .*cfg\.toml.*integer"):
        load_config(_write(tmp_path, '[run]\nrobots = "many"\n'))
    with pytest.raises(ConfigError, match=r"robot\.step.*boolean"):
        load_config(_write(tmp_path, "[robot]\nstep = true\n"))


def test_bad_value_names_key_and_file(tmp_path):
    with pytest.raises(ConfigError, match=r"prediction\.alpha.*\(0, 1\).*cfg\.toml"):
        load_config(_write(tmp_path, "[prediction]\nalpha = 1.5\n"))
    with pytest.raises(ConfigError, match=r"run\.method"):
        load_config(_write(tmp_path, '[run]\nmethod = "boids"\n'))


def test_invalid_toml_and_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(_write(tmp_path, "[run\n"))
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "nope.toml")


def test_overrides_are_checked_too():
    assert Config().replace(run__robots=5).run.robots == 5
    with pytest.raises(ConfigError, match=r"unknown key robot\.speed"):
        Config().replace(robot__speed=3)


def test_frozen_and_keyword_only():
    c = Config()
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.run.robots = 3  # type: ignore[misc]
    with pytest.raises(TypeError):
        type(c.run)("pred")  # type: ignore[misc]


def test_shipped_paper_config_equals_the_defaults():
    """configs/paper.toml documents every parameter; it must say what the code does."""
    from pathlib import Path

    path = Path(__file__).resolve().parents[3] / "configs" / "paper.toml"
    assert load_config(path) == Config()
    import tomllib

    data = tomllib.loads(path.read_text())
    assert {k: set(v) for k, v in data.items()} == {k: set(v) for k, v in Config().to_dict().items()}


def test_constant_density_derives_the_arena_and_the_obstacles():
    c = Config().replace(density__robots=80)
    assert (c.arena.radius, c.obstacles.count) == (18.0, 3)  # the paper's setup is its own density
    for n, radius, m in ((20, 9.0, 1), (320, 36.0, 12), (1280, 72.0, 48), (5120, 144.0, 192)):
        big = c.replace(run__robots=n)
        assert (big.arena.radius, big.obstacles.count) == (radius, m)
        from foresight.core.geometry import make_arena

        area = make_arena(big.arena).area
        assert n / area == pytest.approx(80 / make_arena(c.arena).area)
    # a copy through the wire format derives the same numbers and compares equal
    from foresight.core.params import config_from_mapping

    big = c.replace(run__robots=320)
    assert config_from_mapping(big.to_dict()) == big
    assert Config().replace(run__robots=320).arena.radius == 18.0  # off by default


def test_constant_density_conflicts_and_bad_values_are_errors(tmp_path):
    c = Config().replace(density__robots=80, run__robots=320)
    with pytest.raises(ConfigError, match=r"obstacles\.count.*derived from \[density\].*12 for 320 robots"):
        c.replace(obstacles__count=5)
    with pytest.raises(ConfigError, match=r"arena\.radius in .*cfg\.toml.*density\.radius"):
        load_config(_write(tmp_path, "[density]\nrobots = 80\n[run]\nrobots = 320\n[arena]\nradius = 18.0\n"))
    assert c.replace(arena__radius=36.0).arena.radius == 36.0  # saying the derived value is fine
    with pytest.raises(ConfigError, match=r"density\.robots.*>= 0"):
        Config().replace(density__robots=-1)
    with pytest.raises(ConfigError, match=r"density\.radius"):
        Config().replace(density__robots=80, density__radius=0.0)
    with pytest.raises(ConfigError, match=r"unknown key density\.area"):
        Config().replace(density__area=3.0)
    bigger = Config().replace(density__robots=40, density__radius=10.0, density__obstacles=1, run__robots=160)
    assert (bigger.arena.radius, bigger.obstacles.count) == (20.0, 4)

"""The nodes' options: one definition, validated, the same as data and as a command line."""

import json

import pytest

from foresight.core.nodeopts import (
    AgentOptions,
    NodeOptionsError,
    WorldOptions,
    node_parser,
    options_from_args,
    options_from_data,
    options_to_data,
)


def _parse(cls, argv):
    return options_from_args(cls, node_parser(cls, "node", "").parse_args(argv))


def test_a_bad_value_names_the_option_and_its_flag():
    for kw, words in ((dict(move_deadline=-1), "--move-deadline"), (dict(pose_deadline=9), "below move_deadline"),
                      (dict(rate="fast"), "--rate"), (dict(clock="sundial"), "lockstep, realtime"),
                      (dict(max_missed=0), "--max-missed"), (dict(run="no spaces"), "--run")):
        with pytest.raises(NodeOptionsError, match=words):
            WorldOptions(**kw)
    with pytest.raises(NodeOptionsError, match="--id"):
        AgentOptions(want_id=-2)
    with pytest.raises(NodeOptionsError, match="--faults-json"):
        AgentOptions(faults="[1, 2")


def test_data_and_command_line_give_the_same_options(tmp_path):
    w = WorldOptions(run="r1", move_deadline=7.0, pose_deadline=3.0, clock="realtime", poses="direct",
                     out=tmp_path / "o")
    assert options_from_data(WorldOptions, json.loads(json.dumps(options_to_data(w)))) == w
    argv = ["--run", "r1", "--move-deadline", "7", "--pose-deadline", "3", "--clock", "realtime", "--poses",
            "direct", "--out", str(tmp_path / "o")]
    assert _parse(WorldOptions, argv) == w
    a = AgentOptions(run="r1", want_id=4, faults='{"seed": 1, "windows": []}')
    assert options_from_data(AgentOptions, options_to_data(a)) == a
    assert _parse(AgentOptions, ["--run", "r1", "--id", "4", "--faults-json", '{"windows": [], "seed": 1}']) == a


def test_options_json_with_flags_over_it_and_empty_flags_keep_the_default(tmp_path):
    path = tmp_path / "w.json"
    path.write_text(json.dumps(options_to_data(WorldOptions(run="r2", move_deadline=9.0))))
    w = _parse(WorldOptions, ["--options-json", str(path), "--pose-deadline", "4", "--ready-deadline", ""])
    assert (w.run, w.move_deadline, w.pose_deadline, w.ready_deadline) == ("r2", 9.0, 4.0, WorldOptions().ready_deadline)
    with pytest.raises(NodeOptionsError, match="unknown option 'nope'"):
        options_from_data(WorldOptions, {"run": "x", "nope": 1})
    with pytest.raises(NodeOptionsError, match="--run RUN is required"):
        _parse(AgentOptions, [])

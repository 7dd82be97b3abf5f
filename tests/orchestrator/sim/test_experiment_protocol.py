"""One protocol for every experiment: a Python caller's run_experiment gets what the CLI gets."""

import json

import matplotlib.pyplot as plt
import pytest

import foresight
from foresight.core.errors import ForesightError
from foresight.core.params import Config
from orchestrator.cli import main
from orchestrator.sim.experiments import EXPERIMENTS, run_experiment

TINY = dict(runs=2, steps=20)


@pytest.fixture(scope="module")
def fig5():
    return run_experiment("fig5", **TINY)


def test_the_result_carries_its_experiment_size_and_provenance(fig5):
    assert fig5.experiment is EXPERIMENTS["fig5"]
    assert (fig5.runs, fig5.steps, fig5.seed) == (2, 20, 2012)
    assert fig5.provenance["workers"] == 1 and "revision" in fig5.provenance["git"]
    assert [r["label"] for r in fig5.rows()] == [v.label for v in EXPERIMENTS["fig5"].variants]


def test_a_python_caller_gets_the_figure_with_its_title(fig5):
    fig = fig5.figure()
    try:
        assert fig.axes[0].get_title() == "Fig. 5: collisions, n=80, m=3, T=20, R=2"
    finally:
        plt.close(fig)
    sweep = run_experiment("fig8", runs=1, steps=10)  # the sweeps' title is the experiment's own
    fig = sweep.figure()
    try:
        assert fig.axes[0].get_title() == "Obstacle speed (Fig. 8): T=10, R=1, n=80, m=3, eta=0.8"
    finally:
        plt.close(fig)


def test_python_and_the_cli_write_the_same_report(fig5, tmp_path):
    files = fig5.write(tmp_path / "py")
    assert main(["experiment", "fig5", "--runs", "2", "--steps", "20", "-j", "1", "--no-progress",
                 "--out", str(tmp_path / "cli")]) == 0
    for name in ("table.md", "table.csv", "collisions.csv", "events.csv", "fig5.png"):
        assert (tmp_path / "py" / name).read_bytes() == (tmp_path / "cli" / name).read_bytes(), name
    prov = json.loads(files["provenance"].read_text())
    assert prov["experiment"] == "fig5" and prov["seeds"]["base_seed"] == 2012 and len(prov["configs"]) == 11


def test_every_kind_runs_through_the_protocol(tmp_path):
    res = run_experiment("sensitivity", runs=1, steps=5)
    assert res.experiment.name == "sensitivity"
    files = res.write(tmp_path / "s")
    assert sorted(p.name for p in files.values()) == ["sensitivity.json", "sensitivity.md"]
    assert json.loads(files["provenance"].read_text())["runs"] == 1
    # the sensitivity rows follow the base config's collision radius
    rows = EXPERIMENTS["sensitivity"].plan(Config().replace(robot__collision_radius=0.5)).variants
    assert any(v.label.startswith("collision_radius = 0.55 ") for v in rows)
    part = run_experiment("beyond/fig5", runs=1, steps=10)
    files = part.write(tmp_path / "b")
    assert sorted(files) == ["figure", "provenance", "runs_csv", "table_csv", "table_md"]
    assert files["table_md"].read_text().startswith("# Fig. 5 settings")


def test_bad_names_and_sizes_are_our_errors():
    with pytest.raises(ForesightError, match=r"fig9.*fig5"):
        run_experiment("fig9")
    with pytest.raises(ForesightError, match="steps 0"):
        run_experiment("fig5", steps=0)


def test_the_front_door_offers_the_protocol():
    assert foresight.run_experiment is run_experiment and foresight.EXPERIMENTS is EXPERIMENTS
    assert foresight.ExperimentResult is type(run_experiment("beyond/fig5", runs=1, steps=3))

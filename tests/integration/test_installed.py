"""The package as a user gets it: a non-editable install, run from an unrelated directory.

The wheel is built from a copy of the source, installed with no dependencies into a fresh
virtual environment (the dependencies come from the test's own environment through a
plain path entry, so nothing is downloaded but the build backend), and a fleet is launched
by the installed `foresight` from a temporary directory that has no checkout in it. The
wheel itself holds exactly our four top-level packages and the typing marker.
"""

import csv
import io
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tomllib
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PACKAGES = ("foresight", "agent", "world", "orchestrator")  # every top-level name the wheel may install
pytestmark = pytest.mark.timeout(600)


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    return env


def _check(cmd, cwd, timeout=300):
    out = subprocess.run(cmd, cwd=cwd, env=_env(), capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, f"{cmd}: exit {out.returncode}\n{out.stdout[-2000:]}\n{out.stderr[-4000:]}"
    return out


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("installed")
    src = tmp / "src"
    src.mkdir()
    for name in PACKAGES:
        shutil.copytree(REPO / name, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, src / name)
    _check([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp / "wheels"), str(src)], tmp)
    wheel = next((tmp / "wheels").glob("foresight-*.whl"))
    venv = tmp / "venv"
    _check([sys.executable, "-m", "venv", str(venv)], tmp)
    py = venv / "bin" / "python"
    purelib = Path(_check([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          tmp).stdout.strip())
    # our dependencies, from this test's environment: a plain path line (the editable
    # install's own .pth files in that directory are not processed, so the checkout stays out)
    (purelib / "zz_test_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    _check([str(py), "-m", "pip", "install", "--no-deps", "--no-index", "-q", str(wheel)], tmp)
    shutil.rmtree(src)  # nothing left to import from but the installed copy
    return venv, wheel


def _wheel_files(wheel: Path) -> list[str]:
    """The files the wheel installs, from its RECORD (what pip writes into site-packages)."""
    with zipfile.ZipFile(wheel) as z:
        record = next(n for n in z.namelist() if n.endswith(".dist-info/RECORD"))
        return [row[0] for row in csv.reader(io.StringIO(z.read(record).decode())) if row]


def test_the_wheel_installs_our_four_packages_and_nothing_else(installed):
    _, wheel = installed
    files = _wheel_files(wheel)
    top = {f.split("/")[0] for f in files if not f.split("/")[0].endswith(".dist-info")}
    assert top == set(PACKAGES), f"top-level names the wheel installs: {sorted(top)}"
    assert "foresight/py.typed" in files, "the typing marker ships (PEP 561)"
    for sub in ("core", "wire", "bus"):
        assert f"foresight/{sub}/__init__.py" in files, sub
    assert {"agent/__main__.py", "world/__main__.py", "orchestrator/cli/__init__.py"} <= set(files)


def test_import_foresight_from_an_unrelated_directory(installed, tmp_path):
    venv, _ = installed
    out = _check([str(venv / "bin" / "python"), "-c",
                  "import foresight; print(foresight.__version__); print(foresight.__file__)"], tmp_path).stdout.split()
    assert out[0] == tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["version"], out[0]
    assert out[1].startswith(str(venv)), f"imported from {out[1]}, not the installed copy"


def test_the_installed_package_runs_a_fleet_from_an_unrelated_directory(installed, tmp_path):
    installed, _ = installed
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    where = _check([str(installed / "bin" / "python"), "-c",
                    "import foresight, agent, world, orchestrator.fleet.launch as l; print(l.__file__, agent.__file__)"],
                   elsewhere).stdout
    assert all(p.startswith(str(installed)) for p in where.split()), where
    out = _check([str(installed / "bin" / "foresight"), "launch", "--robots", "4", "--obstacles", "1",
                  "--steps", "30", "--method", "naive", "--seed", "2", "--json", "--no-progress"], elsewhere)
    summary = json.loads(out.stdout.splitlines()[-1])
    assert summary["event"] == "summary" and summary["ticks"] == 30 and summary["agents_lost"] == 0
    run_dir = Path(summary["run_dir"])
    assert run_dir.parent == elsewhere / "runs", "the default run directory is where the user stands"
    for name in ("summary.json", "config.json", "provenance.json", "world.json", "trajectory.npz", "events.jsonl"):
        assert (run_dir / name).is_file(), name
    git = json.loads((run_dir / "provenance.json").read_text())["git"]
    assert git["revision"] is None and git["installed"], "an installed copy has no revision of its own"

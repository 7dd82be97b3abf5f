"""`import foresight`: the public face is light, complete and honest about what it has.

Each check that depends on what an import pulls in runs in a fresh interpreter (a
subprocess): this test process has long since imported everything.
"""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

import foresight

REPO = Path(__file__).resolve().parents[1]
# what `import foresight` must not pull in: the network, the event loop, the plotting, the
# launcher and the views (all of orchestrator), and the array stack (an agent's math pays
# for numpy when it uses it, not when it imports the configuration)
HEAVY = ("zenoh", "asyncio", "matplotlib", "orchestrator", "foxglove", "mcap", "numba", "numpy", "agent", "world")


def _fresh(code: str) -> str:
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-4000:]
    return out.stdout


def test_import_foresight_is_light():
    loaded = json.loads(_fresh("import sys, json, foresight; print(json.dumps(sorted(sys.modules)))"))
    heavy = sorted(m for m in loaded if m.split(".")[0] in HEAVY)
    assert not heavy, f"`import foresight` imported {heavy}"
    assert "foresight" in loaded and "foresight.core.params" in loaded  # the check saw the import


def test_every_public_name_resolves_in_a_fresh_interpreter_and_dir_lists_it():
    got = json.loads(_fresh(
        "import json, foresight\n"
        "names = list(foresight.__all__)\n"
        "kinds = {n: type(getattr(foresight, n)).__name__ for n in names}\n"
        "print(json.dumps({'all': names, 'dir': dir(foresight), 'kinds': kinds}))"))
    assert len(got["all"]) == len(set(got["all"])) >= 19
    assert set(got["all"]) <= set(got["dir"])
    assert set(got["kinds"]) == set(got["all"])


def test_the_lazy_names_are_the_objects_where_they_live():
    """Re-exported, not copied: foresight.X is the very object its module defines. The lazy
    names are those a fresh `import foresight` lists (dir) but has not imported yet."""
    lazy = json.loads(_fresh("import json, foresight\n"
                             "print(json.dumps(sorted(set(dir(foresight)) - set(vars(foresight)))))"))
    assert "simulate" in lazy and "launch" in lazy  # the check saw them
    for name in lazy:
        obj = getattr(foresight, name)
        # a function or class by its own name; an instance (EXPERIMENTS) by the name it is
        # exported under, in the module of its class
        assert obj is getattr(importlib.import_module(obj.__module__), getattr(obj, "__name__", name)), name
        assert name in foresight.__all__, f"{name} is lazily importable but not in __all__"
    assert foresight.load_recording is importlib.import_module("orchestrator.view.render").load
    assert foresight.Config is importlib.import_module("foresight.core.params").Config


def test_from_import_works_for_a_lazy_name():
    assert _fresh("from foresight import simulate, launch; print(simulate.__module__, launch.__module__)").split() \
        == ["orchestrator.sim.batch", "orchestrator.fleet.launch"]


def test_unknown_attributes_raise_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'Fleet'"):
        foresight.Fleet  # noqa: B018
    assert not hasattr(foresight, "simulte")
    with pytest.raises(ImportError):
        exec("from foresight import nothing_here", {})


def test_the_public_names_say_what_they_are():
    for name in foresight.__all__:
        if name != "__version__":
            doc = (getattr(foresight, name).__doc__ or "").strip()
            # a dataclass without a docstring gets its signature as one: not an explanation
            assert doc and not doc.startswith(f"{name}("), f"foresight.{name} has no docstring"
    for name in foresight.__all__:
        if name != "__version__":
            assert f"``{name}" in foresight.__doc__, f"the module docstring does not list {name}"

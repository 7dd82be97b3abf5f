"""The house rules a newcomer relies on, checked: no import cycles, small files, tests
through public names, a suite that leaves the checkout as it found it.

The room contracts (what each package may import) are import-linter's, in pyproject.toml;
this adds what it does not check: no two modules anywhere import each other, directly or
through others, no source file is too long to read in one sitting, and no test reaches
for a _private name. tests/conftest.py checks the last rule at the end of every session
(tests/checkout.py); the check itself is tested here.
"""

import ast
import subprocess
from pathlib import Path

import grimp

from tests.checkout import changes, checkout_state

PACKAGES = ("foresight", "agent", "world", "orchestrator")
ROOT = Path(__file__).resolve().parent.parent
MAX_LINES = 400


def test_no_module_imports_itself_through_others():
    g = grimp.build_graph(*PACKAGES, exclude_type_checking_imports=True, cache_dir=None)  # no .grimp_cache/ here
    cycles = set()
    for importer in g.modules:
        for imported in g.find_modules_directly_imported_by(importer):
            if imported in g.modules and imported != importer and g.chain_exists(imported, importer):
                cycles.add(tuple(sorted((importer, imported))))
    assert not cycles, f"import cycles: {sorted(cycles)}"


def test_no_source_file_is_longer_than_one_sitting():
    long = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            n = len(path.read_text().splitlines())
            if n > MAX_LINES:
                long[str(path.relative_to(ROOT))] = n
    assert not long, f"split these (over {MAX_LINES} lines): {long}"


def test_tests_use_public_interfaces_only():
    """Every test goes through what the code offers (a session's dispatch, a loop's tick, a
    module's functions), so the insides can change: no test touches a _private attribute of
    another object or imports a _private name, in any test directory. The oracles in
    tests/orchestrator need no exemption: allpairs.py holds a frozen copy of the old
    all-pairs step, and it, bit_identity.py and lockstep.py call only public names."""
    private = []
    for path in sorted((ROOT / "tests").rglob("*.py")):
        where = path.relative_to(ROOT)
        for node in ast.walk(ast.parse(path.read_text())):
            if (isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")
                    and not (isinstance(node.value, ast.Name) and node.value.id == "self")):
                private.append(f"{where}:{node.lineno} .{node.attr}")
            elif isinstance(node, ast.ImportFrom | ast.Import):
                names = [a.name for a in node.names] + ([node.module] if isinstance(node, ast.ImportFrom) and node.module else [])
                private += [f"{where}:{node.lineno} import {n}" for n in names
                            if any(p.startswith("_") and not p.startswith("__") for p in n.split("."))]
    assert not private, f"private names used by tests: {private}"


def _git(repo, *args):
    subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=repo, check=True,
                   capture_output=True)


def test_the_checkout_check_sees_what_a_test_leaves_and_lets_caches_be(tmp_path):
    repo = tmp_path / "checkout"
    (repo / "pkg").mkdir(parents=True)
    (repo / ".gitignore").write_text("/results/\n__pycache__/\n*.egg-info/\n/.venv/\n")
    (repo / "pkg" / "mod.py").write_text("x = 1\n")
    _git(repo, "init", "-q")
    _git(repo, "add", ".")
    _git(repo, "commit", "-q", "-m", "start")
    (repo / "results").mkdir()
    (repo / "results" / "old.json").write_text("{}")  # there before the session: not the suite's
    (repo / ".venv").mkdir()
    (repo / ".venv" / "pyvenv.cfg").write_text("")
    before = checkout_state(repo)
    assert set(before) == {"results/"}
    assert changes(before, checkout_state(repo)) == []
    (repo / "pkg" / "__pycache__").mkdir()
    (repo / "pkg" / "__pycache__" / "mod.kernel-12.py311.nbi").write_text("numba")  # caches may stay
    (repo / ".pytest_cache").mkdir()
    (repo / ".venv" / "new.txt").write_text("the environment, not the checkout")
    assert changes(before, checkout_state(repo)) == []
    (repo / "results" / "new.json").write_text("{}")  # into a directory that was there already
    (repo / "build").mkdir()
    (repo / "build" / "lib.txt").write_text("x")
    (repo / "foresight.egg-info").mkdir()
    (repo / "foresight.egg-info" / "PKG-INFO").write_text("x")
    (repo / "pkg" / "mod.py").write_text("x = 2\n")  # a tracked file changed
    assert changes(before, checkout_state(repo)) == ["added build/", "added foresight.egg-info/",
                                                    "added pkg/mod.py", "changed results/: results/new.json"]
    (tmp_path / "plain").mkdir()
    assert checkout_state(tmp_path / "plain") is None  # an unpacked source tree: nothing to compare


def test_tests_mirror_the_rooms():
    """A unit test lives in the folder of the room it tests (tests/foresight/core for
    foresight/core, tests/orchestrator/sim for orchestrator/sim ...), so a room's tests are
    found where the room is; integration/ and repro/ cut across rooms."""
    stray = []
    for path in sorted((ROOT / "tests").rglob("test_*.py")):
        rel = path.parent.relative_to(ROOT / "tests")
        if rel.parts and rel.parts[0] in ("integration", "repro"):
            continue
        if rel.parts and not (ROOT / rel).is_dir():
            stray.append(str(path.relative_to(ROOT)))
    assert not stray, f"tests outside a room's folder: {stray}"

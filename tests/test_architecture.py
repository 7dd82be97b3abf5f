"""The house rules a newcomer relies on, checked: no import cycles, small files.

The room contracts (what each package may import) are import-linter's, in pyproject.toml;
this adds what it does not check: no two modules anywhere import each other, directly or
through others, and no source file is too long to read in one sitting.
"""

from pathlib import Path

import grimp

PACKAGES = ("foresight", "agent", "world", "orchestrator")
ROOT = Path(__file__).resolve().parent.parent
MAX_LINES = 400


def test_no_module_imports_itself_through_others():
    g = grimp.build_graph(*PACKAGES, exclude_type_checking_imports=True)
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


def test_node_tests_use_public_interfaces_only():
    """The nodes are tested through what they offer (a session's dispatch, a loop's tick), so
    their insides can change: no test of a node touches a _private name of another object."""
    import ast

    private = []
    for sub in ("agent", "world", "integration"):
        for path in (ROOT / "tests" / sub).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if (isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")
                        and not (isinstance(node.value, ast.Name) and node.value.id == "self")):
                    private.append(f"{path.relative_to(ROOT)}:{node.lineno} .{node.attr}")
    assert not private, f"private names used by node tests: {private}"

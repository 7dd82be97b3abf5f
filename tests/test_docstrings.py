"""Every public definition of the four packages says what it is for (issue 16).

Public: a module-level or class-level `def`, `async def` or `class` whose name does not
start with `_` (so dunder methods do not count either), including the methods of public
classes; what a private class or a function defines inside it is not walked. An
`@overload` stub counts like any def: its docstring says which kind of call it types.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("foresight", "agent", "world", "orchestrator")

Definition = ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef


def public_definitions(tree: ast.Module) -> list[tuple[Definition, str]]:
    """(node, qualified name) of every public definition of a module, in source order."""
    out: list[tuple[Definition, str]] = []

    def walk(body: list[ast.stmt], prefix: str) -> None:
        for node in body:
            if isinstance(node, Definition) and not node.name.startswith("_"):
                out.append((node, prefix + node.name))
                if isinstance(node, ast.ClassDef):
                    walk(node.body, f"{prefix}{node.name}.")

    walk(tree.body, "")
    return out


def undocumented() -> tuple[int, list[str]]:
    """(how many public definitions there are, `file:line name` of those without a docstring)."""
    total, missing = 0, []
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            for node, name in public_definitions(ast.parse(path.read_text(), str(path))):
                total += 1
                if ast.get_docstring(node) is None:
                    missing.append(f"{path.relative_to(ROOT)}:{node.lineno} {name}")
    return total, missing


def test_every_public_definition_has_a_docstring():
    total, missing = undocumented()
    assert total > 600, f"only {total} public definitions found: is the walk still finding the packages?"
    if missing:
        pytest.fail(f"{len(missing)} public definitions without a docstring:\n" + "\n".join(missing),
                    pytrace=False)


def test_the_walk_sees_what_it_must():
    """Methods of public classes count, private names, dunders and nested functions do not."""
    tree = ast.parse(
        "def f(): pass\n"
        "async def g(): pass\n"
        "def _h(): pass\n"
        "class C:\n"
        "    def m(self): pass\n"
        "    def __init__(self): pass\n"
        "    def _p(self): pass\n"
        "    class Inner:\n"
        "        def n(self): pass\n"
        "class _Private:\n"
        "    def hidden(self): pass\n"
        "def outer():\n"
        "    def nested(): pass\n")
    names = [name for _, name in public_definitions(tree)]
    assert names == ["f", "g", "C", "C.m", "C.Inner", "C.Inner.n", "outer"]

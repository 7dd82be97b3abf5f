"""The docs are true: their Python runs, the names they cite import, the paths they cite exist.

Three checks over README.md, docs/**/*.md and BENCHMARKS.md (and, for names and paths, the
docstrings of every module, class and function in foresight/, orchestrator/, agent/, world/
and benchmarks/):

1. Every ```python block runs. A file's blocks run in order in one namespace (a notebook:
   a later block may use what an earlier one made), in a fresh interpreter whose working
   directory is a temporary directory, so nothing is written into the checkout. A failure
   names the file and the line of the block (tracebacks carry the markdown's own line
   numbers). A block fenced ```python no-run is shown but not run; a doc that uses it says why.
2. Every dotted name that starts with ``foresight.``, ``orchestrator.``, ``agent.`` or
   ``world.`` imports (a module) or resolves (an attribute, or a dataclass field, of the
   longest prefix that imports). In a doc's prose only names in backticks count (prose may
   say "world.json"); in a doc's code blocks and in docstrings every occurrence counts.
   A last part that is a file suffix (``world.json``, ``agent.log``) is a file, not a name.
3. Every path that starts with a directory of the repository (``foresight/``, ``orchestrator/``,
   ``agent/``, ``world/``, ``tests/``, ``docs/``, ``benchmarks/``, ``configs/``, ``deploy/``,
   ``.ci/``) exists, relative to the repository's root; a markdown link's target exists
   relative to the file that links it. Templates (``runs/<run-id>/``, ``{name}``) are skipped,
   globs must match something.

History: BENCHMARKS.md and docs/reproduction.md are dated records, and a record may name
the code of its day. Code blocks (the commands someone should run today) are always held to
rules 2 and 3. In prose, what follows "then:" up to the closing parenthesis is a historical
name and is not checked: "(now `foresight/wire/`, then: core/wire.py)". Every other name and
path in prose is checked, so a record says what a thing is called now beside what it was
called then. The generated tables under docs/results/ and docs/calibration/ are outputs of
past runs and are skipped.
"""

from __future__ import annotations

import ast
import dataclasses
import importlib
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("foresight", "orchestrator", "agent", "world")
GENERATED = ("docs/results", "docs/calibration")  # tables written by past runs
TOP_DIRS = ("foresight", "orchestrator", "agent", "world", "tests", "docs", "benchmarks", "configs", "deploy", ".ci")
FILE_SUFFIXES = {"py", "json", "jsonl", "log", "md", "toml", "npz", "mcap", "sqlite", "yaml", "yml",
                 "csv", "png", "txt", "gif", "mp4", "pem", "key", "crt"}

FENCE = re.compile(r"^(?P<indent> *)```(?P<info>[^\n`]*)\n(?P<body>.*?)^(?P=indent)```[ \t]*$", re.M | re.S)
BACKTICKS = re.compile(r"`([^`\n]+)`")
LINK = re.compile(r"\]\(([^)\s]+)\)")
_ROOTS = "|".join(PACKAGES)
_DIRS = "|".join(re.escape(d) for d in TOP_DIRS)
NAME = re.compile(rf"(?<![\w./<$-])(?:{_ROOTS})(?:\.[A-Za-z_]\w*)+")
IMPORT = re.compile(r"^[ \t]*from[ \t]+([\w.]+)[ \t]+import[ \t]+\(?([\w \t,]+)|^[ \t]*import[ \t]+([\w.]+)", re.M)
PATH = re.compile(rf"(?<![\w./<$~:-])(?:{_DIRS})/[\w./*<>{{}}-]*")
HISTORICAL = re.compile(r"\bthen:[^)]{0,300}\)")  # to the closing parenthesis, across lines


def doc_files() -> list[Path]:
    files = [REPO / "README.md", REPO / "BENCHMARKS.md", *sorted((REPO / "docs").rglob("*.md"))]
    return [f for f in files if not any(f.relative_to(REPO).as_posix().startswith(g) for g in GENERATED)]


def rel(path: Path) -> str:
    return path.relative_to(REPO).as_posix() if path.is_relative_to(REPO) else str(path)


def line_of(text: str, pos: int) -> int:
    return text.count("\n", 0, pos) + 1


# -- 1. the Python blocks run ---------------------------------------------------------------

def python_blocks(path: Path) -> list[tuple[int, str]]:
    """(line of the block's first code line, code) of every ```python block that runs."""
    text = path.read_text()
    out = []
    for m in FENCE.finditer(text):
        info = m["info"].split()
        if info[:1] == ["python"] and "no-run" not in info[1:]:
            out.append((line_of(text, m.start("body")), m["body"]))
    return out


_RUNNER = r"""
import json, sys, traceback
blocks = json.loads(sys.stdin.read())
ns = {"__name__": "__main__"}
for path, line, code in blocks:
    try:
        exec(compile("\n" * (line - 1) + code, path, "exec"), ns)
    except BaseException:
        traceback.print_exc()
        print(f"FAILED: the block at {path}:{line}", file=sys.stderr)
        sys.exit(1)
"""

RUNNABLE = [f for f in doc_files() if python_blocks(f)]


def test_the_docs_that_must_have_python_have_it():
    """So that the check below cannot pass by finding nothing."""
    names = {rel(f) for f in RUNNABLE}
    assert {"README.md", "docs/api.md", "docs/visualization.md"} <= names, names


def run_blocks(path: Path, cwd: Path) -> subprocess.CompletedProcess[str]:
    """Run path's Python blocks in order, in one namespace, in a fresh interpreter in cwd."""
    blocks = [[rel(path), line, code] for line, code in python_blocks(path)]
    env = {**os.environ, "MPLBACKEND": "Agg",
           "PYTHONPATH": os.pathsep.join([str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])])}
    return subprocess.run([sys.executable, "-c", _RUNNER], input=json.dumps(blocks), cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=280)


@pytest.mark.timeout(300)
@pytest.mark.parametrize("path", RUNNABLE, ids=rel)
def test_python_blocks_run(path, tmp_path):
    out = run_blocks(path, tmp_path)
    assert out.returncode == 0, f"{rel(path)}:\n{out.stdout[-3000:]}\n{out.stderr[-6000:]}"


def test_a_failing_block_is_named_by_file_and_line(tmp_path):
    doc = tmp_path / "doc.md"
    doc.write_text("# t\n\n```python\nx = 1\n```\n\n```python no-run\nraise SystemExit(3)\n```\n\n"
                   "text\n\n```python\ny = x + 1\nassert y == 3, 'wrong'\n```\n")
    out = run_blocks(doc, tmp_path)
    assert out.returncode == 1
    assert f"FAILED: the block at {doc}:14" in out.stderr  # the block's first line
    assert f'File "{doc}", line 15' in out.stderr and "AssertionError: wrong" in out.stderr  # the failing line


# -- 2. and 3. the names and the paths they cite -------------------------------------------

@dataclasses.dataclass(frozen=True)
class Cite:
    where: str  # file:line
    text: str
    kind: str  # "name" | "path" | "link"
    base: Path = REPO  # what a path is relative to


def _names_and_paths(chunk: str, where: str, everything: bool) -> list[Cite]:
    """The names and paths cited in chunk; everything=False: only those in backticks."""
    spans = [chunk] if everything else BACKTICKS.findall(chunk)
    out = []
    for span in spans:
        out += [Cite(where, n, "name") for n in NAME.findall(span)]
        out += [Cite(where, p, "path") for p in PATH.findall(span)]
    for m in IMPORT.finditer(chunk if everything else ""):
        if m[1]:
            out.append(Cite(where, m[1], "name"))
            if m[1].split(".")[0] in PACKAGES:
                out += [Cite(where, f"{m[1]}.{n.strip()}", "name") for n in m[2].split(",") if n.strip()]
        elif m[3]:
            out.append(Cite(where, m[3], "name"))
    return out


def doc_cites(path: Path) -> list[Cite]:
    text = path.read_text()
    out = []
    fences = [(m.start(), m.end()) for m in FENCE.finditer(text)]
    for start, end in fences:  # code blocks: every occurrence
        out += _names_and_paths(text[start:end], f"{rel(path)}:{line_of(text, start)}", everything=True)
    prose = list(text)
    # blank out (keeping the line numbers) the code blocks and the historical names, to read the prose
    for start, end in [*fences, *(m.span() for m in HISTORICAL.finditer(text))]:
        prose[start:end] = [c if c == "\n" else " " for c in text[start:end]]
    for i, line in enumerate("".join(prose).splitlines(), 1):
        where = f"{rel(path)}:{i}"
        out += _names_and_paths(line, where, everything=False)
        for target in LINK.findall(line):
            target = target.split("#")[0]
            if target and not re.match(r"^[a-z]+:", target):
                out.append(Cite(where, target, "link", path.parent))
    return out


def docstring_cites(path: Path) -> list[Cite]:
    tree = ast.parse(path.read_text(), str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            doc = ast.get_docstring(node, clean=False)
            if doc:
                line = node.body[0].lineno
                out += _names_and_paths(doc, f"{rel(path)}:{line}", everything=True)
    return [c for c in out if c.kind == "name" or "/" in c.text.rstrip("/")]  # "tests/" alone is a word


def all_cites() -> list[Cite]:
    out = [c for f in doc_files() for c in doc_cites(f)]
    for pkg in (*PACKAGES, "benchmarks"):  # benchmarks/: the scripts BENCHMARKS.md runs
        for f in sorted((REPO / pkg).rglob("*.py")):
            out += docstring_cites(f)
    return out


def resolves(name: str) -> bool:
    """name imports, or is an attribute (or a dataclass field) of the longest prefix that imports."""
    parts = name.split(".")
    if parts[-1] in FILE_SUFFIXES:
        return True  # a file name such as world.json: the path check's business
    if "__main__" in parts:  # importing it would run the command: the file must exist
        return (REPO / Path(*parts[: parts.index("__main__") + 1])).with_suffix(".py").is_file()
    for i in range(len(parts), 0, -1):
        module = ".".join(parts[:i])
        try:
            obj = importlib.import_module(module)
        except ModuleNotFoundError as e:
            if e.name is not None and (module == e.name or module.startswith(e.name + ".")):
                continue
            raise
        for attr in parts[i:]:
            if dataclasses.is_dataclass(obj) and attr in {f.name for f in dataclasses.fields(obj)}:
                return True
            if not hasattr(obj, attr):
                return False
            obj = getattr(obj, attr)
        return True
    return False


def path_exists(cite: Cite) -> bool:
    text = re.sub(r"(::\w+|:\d+(-\d+)?)$", "", cite.text.rstrip(".,;:)"))
    if any(c in text for c in "<>{}"):
        return True  # a template, e.g. runs/<run-id>/
    if "*" in text:
        return any(cite.base.glob(text))
    return (cite.base / text).exists()


CITES = all_cites()


def test_the_checks_see_what_they_check():
    """The scanners find the citations this file's docstring promises to check."""
    texts = {c.text for c in CITES}
    assert {"foresight.core.errors.ForesightError", "foresight/core/params.py",
            "orchestrator/fleet/faults.py", "docs/beyond.md"} <= texts
    assert any(c.where.startswith("orchestrator/") for c in CITES), "docstrings are scanned"
    assert any(c.where.startswith("BENCHMARKS.md") and c.kind == "name" for c in CITES)


def test_the_checks_catch_stale_names_and_paths(tmp_path):
    doc = tmp_path / "doc.md"
    doc.write_text("The `orchestrator.fleet.Fleet` ends children; prose world.json and `world.json` are files.\n"
                   "A record (now `orchestrator/sim/batch.py`, then: `orchestrator/batch.py`) and\n"
                   "[a link](missing.md), `orchestrator/fleet/gone.py`, `runs/<run-id>/world/`.\n\n"
                   "```bash\npython -m orchestrator.record x  # cf. agent/none.py\n```\n")
    cites = doc_cites(doc)
    names = {c.text for c in cites if c.kind == "name"}
    paths = {c.text for c in cites if c.kind != "name"}
    assert names == {"orchestrator.fleet.Fleet", "world.json", "orchestrator.record"}
    assert paths == {"orchestrator/sim/batch.py", "missing.md", "orchestrator/fleet/gone.py", "agent/none.py"}
    assert {n for n in names if not resolves(n)} == {"orchestrator.fleet.Fleet", "orchestrator.record"}
    assert {c.text for c in cites if c.kind != "name" and not path_exists(c)} == {
        "missing.md", "orchestrator/fleet/gone.py", "agent/none.py"}
    assert resolves("foresight.core.params.Config.to_dict") and resolves("foresight.simulate")
    assert resolves("orchestrator.sim.result.BatchResult.collisions")  # a dataclass field, no class attribute


def test_every_cited_name_resolves():
    bad = sorted({f"{c.where}: {c.text}" for c in CITES if c.kind == "name" and not resolves(c.text)})
    assert not bad, "names that do not import or resolve:\n" + "\n".join(bad)


def test_every_cited_path_exists():
    bad = sorted({f"{c.where}: {c.text}" for c in CITES if c.kind != "name" and not path_exists(c)})
    assert not bad, "paths that do not exist:\n" + "\n".join(bad)

"""What the suite may leave in the checkout: nothing but caches (tests/conftest.py checks it).

`checkout_state` is what `git status --porcelain --ignored` shows, each entry with the size
and modification time of every file under it, so a file written into a directory that was
already there (an old results/ or runs/) counts as much as a new directory.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

# written by running Python and the tools, not by a test: bytecode (numba's cache index
# and data, *.nbi and *.nbc, land in __pycache__ beside the source), pytest's, hypothesis's
# and the linters' caches
CACHE_DIRS = frozenset({"__pycache__", ".pytest_cache", ".hypothesis", ".mypy_cache", ".ruff_cache"})
CACHE_SUFFIXES = (".pyc", ".nbi", ".nbc")

Signature = tuple[str, tuple[tuple[str, int, int], ...]]


def is_cache(rel: str) -> bool:
    """A path (relative to the checkout, '/'-separated) of a cache the suite may leave."""
    parts = rel.rstrip("/").split("/")
    return any(p in CACHE_DIRS for p in parts) or parts[-1].endswith(CACHE_SUFFIXES)


def _files(root: Path, rel: str) -> tuple[tuple[str, int, int], ...]:
    path = root / rel
    if path.is_file() or path.is_symlink():
        st = path.lstat()
        return ((rel, st.st_size, st.st_mtime_ns),)
    out = []
    for dirpath, dirnames, filenames in os.walk(path):
        dirnames[:] = [d for d in dirnames if d not in CACHE_DIRS]
        for name in filenames:
            f = Path(dirpath) / name
            frel = f.relative_to(root).as_posix()
            if not is_cache(frel):
                st = f.lstat()
                out.append((frel, st.st_size, st.st_mtime_ns))
    return tuple(sorted(out))


def checkout_state(root: Path) -> dict[str, Signature] | None:
    """{path: (git status code, its files' (path, size, mtime))} of every changed, untracked
    or ignored entry of the checkout at `root`, caches and virtual environments (a directory
    with a pyvenv.cfg: the environment, not the checkout) left out; None if `root` is not a
    git checkout (an unpacked source tree) or git is missing."""
    try:
        out = subprocess.run(["git", "status", "--porcelain", "--ignored", "--no-renames", "-z"], cwd=root,
                             capture_output=True, timeout=120, check=True).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    state: dict[str, Signature] = {}
    for entry in out.decode(errors="surrogateescape").split("\0"):
        if not entry:
            continue
        code, rel = entry[:2], entry[3:]
        if is_cache(rel) or (root / rel / "pyvenv.cfg").is_file():
            continue
        state[rel] = (code, _files(root, rel))
    return state


def changes(before: dict[str, Signature], after: dict[str, Signature]) -> list[str]:
    """What differs between two states, one line per entry: added, removed or changed."""
    out = []
    for rel in sorted(before.keys() | after.keys()):
        if rel not in before:
            out.append(f"added {rel}")
        elif rel not in after:
            out.append(f"removed {rel}")
        elif before[rel] != after[rel]:
            was, now = dict((f, (s, t)) for f, s, t in before[rel][1]), dict((f, (s, t)) for f, s, t in after[rel][1])
            touched = sorted(f for f in was.keys() | now.keys() if was.get(f) != now.get(f))
            out.append(f"changed {rel}: {', '.join(touched[:5]) or 'its git status'}"
                       + (f" and {len(touched) - 5} more" if len(touched) > 5 else ""))
    return out

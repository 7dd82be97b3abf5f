"""Every result records where it came from: config, seeds, code revision, versions, machine."""

from __future__ import annotations

import datetime as _dt
import os
import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path
from typing import Any

__all__ = ["git_state", "provenance"]

_ROOT = Path(__file__).resolve().parents[2]  # the checkout (foresight/core/provenance.py), when running from one


def _checkout() -> bool:
    """Whether the code runs from a source checkout (an editable install or the tree itself):
    an installed copy in site-packages has no revision of its own, whatever git repository
    the caller happens to stand in."""
    return (_ROOT / ".git").exists() and (_ROOT / "pyproject.toml").is_file()


def git_state() -> dict[str, Any]:
    """Revision and dirtiness of the source tree (None when not running from a checkout)."""
    if not _checkout():
        return {"revision": None, "dirty": None, "dirty_files": [], "installed": True}

    def run(*args: str) -> str | None:
        try:
            out = subprocess.run(["git", *args], cwd=_ROOT, capture_output=True, text=True, timeout=10)
        except (OSError, subprocess.TimeoutExpired):
            return None
        # rstrip only: a porcelain line starts with a meaningful space
        return out.stdout.rstrip("\n") if out.returncode == 0 else None

    rev = run("rev-parse", "HEAD")
    rev = rev.strip() if rev else rev
    status = run("status", "--porcelain", "--untracked-files=no")
    files = [line[3:] for line in status.splitlines() if line.strip()] if status else []
    return {"revision": rev, "dirty": bool(status) if status is not None else None, "dirty_files": files}


def _versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {"python": platform.python_version()}
    for pkg in ("foresight", "numpy", "numba", "msgpack", "eclipse-zenoh", "matplotlib"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = None
    return out


def _program() -> str:
    name = Path(sys.argv[0]).name
    return "foresight" if name in ("__main__.py", "foresight") else name


def _cpu() -> dict[str, Any]:
    """The CPU and the SIMD extensions numpy dispatches to on it. Runs are bit-reproducible
    only where these match: numpy picks its transcendental kernels (arcsinh, exp, ...) by
    them, their last bits differ between, e.g., AVX2 and AVX-512, and a chaotic trajectory
    carries such a bit into different collisions after a few thousand steps."""
    model = None
    try:
        with open("/proc/cpuinfo") as f:
            model = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), None)
    except OSError:
        pass
    try:
        from numpy._core._multiarray_umath import __cpu_features__  # numpy >= 2: private, stable
        simd: list[str] | None = sorted(k for k, on in __cpu_features__.items() if on)
    except ImportError:
        simd = None
    return {"model": model or platform.processor() or None, "numpy_simd": simd}


def provenance(**extra: Any) -> dict[str, Any]:
    """Where a result comes from: time (UTC), command line, git state, versions and machine,
    plus the caller's `extra` entries."""
    return {
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "command": [_program(), *sys.argv[1:]],
        "git": git_state(),
        "versions": _versions(),
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "node": platform.node(),
                    "cpu": _cpu()},
        **extra,
    }

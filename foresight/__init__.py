"""Foresight: robot swarms that avoid moving obstacles by predicting where they are going.

The public Python face. Everything here is importable as ``foresight.NAME``; what lives
above this package (the batch simulator, the experiments, the fleet launcher, the views)
is imported lazily on first use (PEP 562), so ``import foresight`` stays light and an
agent process that only needs the math never pays for matplotlib or the launcher.

    >>> import foresight
    >>> cfg = foresight.Config().replace(run__robots=10, run__steps=20, run__runs=2)
    >>> result = foresight.simulate(cfg)
    >>> result.collisions.shape
    (2,)

Subpackages: ``foresight.core`` (the pure math and data), ``foresight.wire`` (every key
and payload of the network protocol), ``foresight.bus`` (the only code that imports
Zenoh). docs/api.md walks through a notebook session.
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING, Any

from foresight.core.errors import ForesightError
from foresight.core.params import Config, ConfigError, load_config

try:
    __version__: str = version("foresight")
except PackageNotFoundError:  # a source tree on sys.path without an install
    __version__ = "0+unknown"

# name -> module that defines it; imported on first attribute access
_LAZY: dict[str, str] = {
    "BatchResult": "orchestrator.sim.result",
    "simulate": "orchestrator.sim.batch",
    "RunDir": "foresight.core.rundir",
}

if TYPE_CHECKING:  # for type checkers and IDEs: the same names, eagerly
    from foresight.core.rundir import RunDir
    from orchestrator.sim.batch import simulate
    from orchestrator.sim.result import BatchResult

__all__ = [
    "BatchResult",
    "Config",
    "ConfigError",
    "ForesightError",
    "RunDir",
    "__version__",
    "load_config",
    "simulate",
]


def __getattr__(name: str) -> Any:
    try:
        module = _LAZY[name]
    except KeyError:
        raise AttributeError(f"module 'foresight' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # once: later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))

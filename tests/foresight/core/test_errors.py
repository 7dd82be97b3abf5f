"""Every error Foresight raises on purpose derives from one base, so the CLI can make it one line."""

import importlib
import inspect
import pkgutil

import pytest

from foresight.core.errors import ForesightError

PACKAGES = ("foresight", "agent", "world", "orchestrator")


def _our_exceptions():
    for pkg in PACKAGES:
        mod = importlib.import_module(pkg)
        names = [pkg] + [m.name for m in pkgutil.walk_packages(mod.__path__, prefix=f"{pkg}.")
                         if not m.name.endswith("__main__")]
        for name in names:
            module = importlib.import_module(name)
            for _, obj in inspect.getmembers(module, inspect.isclass):
                if issubclass(obj, BaseException) and obj.__module__ == name:
                    yield obj


@pytest.mark.parametrize("exc", sorted(set(_our_exceptions()), key=lambda c: c.__qualname__),
                         ids=lambda c: f"{c.__module__}.{c.__qualname__}")
def test_every_error_of_ours_derives_from_the_one_base(exc):
    assert issubclass(exc, ForesightError), f"{exc.__module__}.{exc.__qualname__}"

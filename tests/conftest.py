"""The whole suite's settings and its one house rule about itself.

Hypothesis draws the same examples on every run (CI is deterministic); set
HYPOTHESIS_PROFILE=explore to draw new ones locally.

The suite leaves the checkout as it found it: every test writes into its tmp_path, never
into the source tree (a run directory, a results/ or build/ folder, an egg-info). The state
of the checkout is taken when the session starts and compared when it ends; anything new
but caches (tests/checkout.py) fails the session, naming what was left.
"""

import os
from pathlib import Path

import pytest
from hypothesis import settings

from tests.checkout import changes, checkout_state

settings.register_profile("ci", derandomize=True, database=None, deadline=None, print_blob=True)
settings.register_profile("explore", deadline=None, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

ROOT = Path(__file__).resolve().parent.parent
_BEFORE = pytest.StashKey[dict]()


def pytest_sessionstart(session):
    state = checkout_state(ROOT)
    if state is not None:
        session.config.stash[_BEFORE] = state


@pytest.fixture(scope="session", autouse=True)
def the_suite_leaves_the_checkout_as_it_found_it(request):
    """Fails at the end of the session (in the last test's teardown) if the tests left files."""
    yield
    before = request.config.stash.get(_BEFORE, None)
    if before is None:  # not a git checkout: nothing to compare with
        return
    left = changes(before, checkout_state(ROOT) or {})
    if left:
        pytest.fail(f"the suite left files in the checkout {ROOT} (tests write into tmp_path): "
                    + "; ".join(left), pytrace=False)

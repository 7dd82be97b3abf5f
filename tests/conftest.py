"""Hypothesis draws the same examples on every run (CI is deterministic); set
HYPOTHESIS_PROFILE=explore to draw new ones locally."""

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, database=None, deadline=None, print_blob=True)
settings.register_profile("explore", deadline=None, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

"""The one base of the project's own errors.

Every error Foresight raises on purpose (a bad config, a malformed message, a launch that
cannot go on, a fault plan that does not parse, a bus that cannot connect) derives from
`ForesightError`, so the command line can turn any of them into one line and an exit
code, while a bug still shows its traceback.
"""

from __future__ import annotations

__all__ = ["ForesightError"]


class ForesightError(Exception):
    """An error of Foresight's own: its message is meant for the operator."""

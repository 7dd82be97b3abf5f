"""Order statistics of measured times: the one definition every report of the project uses
(the world's tick latency and lateness, the agents' data ages, the fleet summary's, the
barrier benchmark's)."""

from __future__ import annotations

from collections.abc import Iterable

__all__ = ["pct_ms"]


def pct_ms(seconds: Iterable[float], q: float) -> float | None:
    """The q-quantile of durations in seconds, in ms rounded to 1 µs (None for none): the
    sample at index floor(q n) of the n sorted ones (the last for q = 1), no interpolation,
    so it is always a measured value."""
    ys = sorted(seconds)
    if not ys:
        return None
    return round(1e3 * ys[min(len(ys) - 1, int(q * len(ys)))], 3)

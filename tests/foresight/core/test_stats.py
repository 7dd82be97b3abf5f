"""The one order statistic of measured times (foresight.core.stats), as every report had it."""

import random

from foresight.core.stats import pct_ms


def _as_the_reports_had_it(xs, q):
    # world/record.py, agent/realtime.py, orchestrator/fleet/aggregate.py and the barrier's p99
    ys = sorted(xs)
    return round(1e3 * ys[min(len(ys) - 1, int(q * len(ys)))], 3) if ys else None


def test_the_same_numbers_as_each_copy_it_replaces():
    rng = random.Random(5)
    for n in (1, 2, 3, 7, 100, 101, 4096):
        xs = [rng.expovariate(20.0) for _ in range(n)]
        for q in (0.0, 0.5, 0.9, 0.99, 1.0):
            assert pct_ms(xs, q) == _as_the_reports_had_it(xs, q)
            assert pct_ms(iter(xs), q) == pct_ms(xs, q)  # any iterable, not only lists
        assert pct_ms(xs, 0.5) == round(1e3 * sorted(xs)[n // 2], 3)  # the barrier's median
    assert pct_ms([], 0.5) is None and pct_ms([0.0015], 0.99) == 1.5

"""A seeded mini reproduction of the paper's headline: Voro > Naiv > the predictive method.

Calibrated defaults, n = 80, m = 3; fewer steps and runs than the paper so it runs in CI.
All three methods see the same obstacles and starting positions (common random numbers).
"""

import pytest

from foresight.core.params import Config
from orchestrator.sim.experiments import Variant, run_variants


@pytest.mark.slow
def test_voro_collides_more_than_naive_more_than_predictive():
    variants = [Variant("Voro", "voro", family="voro"), Variant("Naiv", "naive", family="naive"),
                Variant("ours", "pred", (("prediction.scaling", "poly"), ("prediction.eta", 0.8)), family="poly")]
    res = run_variants(variants, Config(), runs=4, steps=1500, seed=31, workers=2)
    total = {v.label: int(res.results[v.label].collisions.sum()) for v in variants}
    assert total["Voro"] > total["Naiv"] > total["ours"], total

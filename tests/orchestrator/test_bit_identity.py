"""The bit-identity guard of issue 11: the simulator's and the world's results must stay
exactly what the all-pairs code (revision 989f17c) gave, for every method at n = 20, 80,
320 (constant density), with and without many respawns, and for the h != 1, exp-scaling
and record-spacing paths. The digests hash every position at every step, the events, the
collisions and every potential sample (tests/orchestrator/bit_identity.py says how)."""

import json

import numpy as np
import pytest

from tests.orchestrator.bit_identity import CASES, REFERENCE, WORLD_CASES, batch_digests, world_digests

REF = json.loads(REFERENCE.read_text())["cases"]


def _compare(name: str, got: dict) -> None:
    want = REF[name]
    assert got.keys() == want.keys()
    changed = sorted(k for k in want if got[k] != want[k])
    assert not changed, f"{name}: {changed} differ from the reference (collisions {got['collisions_total']}, " \
                        f"reference {want['collisions_total']})"


@pytest.mark.parametrize("name", sorted(CASES))
def test_batch_results_are_bit_identical_to_the_all_pairs_code(name):
    _compare(name, batch_digests(name))


@pytest.mark.parametrize("name", sorted(WORLD_CASES))
def test_world_results_are_bit_identical_to_the_all_pairs_code(name):
    _compare(name, world_digests(name))


def test_the_guard_can_fail():
    """A one-ulp change of one input changes the digests (the guard is not vacuous)."""
    from core.params import Config
    from orchestrator.batch import simulate
    from tests.orchestrator.bit_identity import BASE, Digest

    cfg = Config().replace(**BASE, **CASES["naive-n80"])
    nudged = cfg.replace(robot__step=float(np.nextafter(cfg.robot.step, 1.0)))
    a, b = Digest(), Digest()
    simulate(cfg.replace(run__steps=20), trajectory_hook=lambda t, p, o: a.add(p))
    simulate(nudged.replace(run__steps=20), trajectory_hook=lambda t, p, o: b.add(p))
    assert a.hex() != b.hex()

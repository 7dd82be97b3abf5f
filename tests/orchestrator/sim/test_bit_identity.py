"""The bit-identity guard of issue 11: the simulator's and the world's results must stay
exactly what the all-pairs code (revision 989f17c) gave, for every method at n = 20, 80,
320 (constant density), with and without many respawns, and for the h != 1, exp-scaling
and record-spacing paths.

Two references: the digests stored from that revision (every position at every step, the
events, the collisions, every potential sample; tests/orchestrator/sim/bit_identity.py says
how), which hold on a machine whose numpy and libm give the reference's numbers; and a
frozen copy of the all-pairs step (tests/orchestrator/sim/allpairs.py) run here and now,
which holds on any machine."""

import json

import numpy as np
import pytest

from foresight.core.params import Config
from orchestrator.sim.batch import simulate
from tests.orchestrator.sim.allpairs import simulate_all_pairs
from tests.orchestrator.sim.bit_identity import (
    BASE,
    CASES,
    REFERENCE,
    WORLD_CASES,
    Digest,
    batch_digests,
    machine_fingerprint,
    world_digests,
)

DATA = json.loads(REFERENCE.read_text())
REF = DATA["cases"]
same_machine = pytest.mark.skipif(
    machine_fingerprint() != DATA["machine"],
    reason="numpy / libm here round differently from the reference machine's (the all-pairs oracle still runs)")


def _compare(name: str, got: dict) -> None:
    want = REF[name]
    assert got.keys() == want.keys()
    changed = sorted(k for k in want if got[k] != want[k])
    assert not changed, f"{name}: {changed} differ from the reference (collisions {got['collisions_total']}, " \
                        f"reference {want['collisions_total']})"


@same_machine
@pytest.mark.parametrize("name", sorted(CASES))
def test_batch_results_are_bit_identical_to_the_all_pairs_code(name):
    _compare(name, batch_digests(name))


@same_machine
@pytest.mark.parametrize("name", sorted(WORLD_CASES))
def test_world_results_are_bit_identical_to_the_all_pairs_code(name):
    _compare(name, world_digests(name))


# Every method and path at n = 80 (the Fig. 5 size), one many-respawn n = 320 case (the
# all-pairs oracle is quadratic: the other n = 320 cases are left to the digests above).
# The whole of Fig. 5 step by step: python -m tests.orchestrator.sim.lockstep (minutes).
ORACLE_CASES = ["naive-n80", "pred-n80", "voro-n80", "pred-exp-n80", "pred-spacing2-n80", "naive-h1.5-n80",
                "voro-saturate-n80", "pred-n20", "naive-n320-stress"]


@pytest.mark.parametrize("name", ORACLE_CASES)
def test_batch_results_equal_the_frozen_all_pairs_step(name):
    cfg = Config().replace(**BASE, **CASES[name])
    ours, theirs = [], []
    res = simulate(cfg, trajectory_hook=lambda t, p, o: ours.append(p.copy()))
    collisions, events, potential = simulate_all_pairs(cfg, trajectory_hook=lambda t, p, o: theirs.append(p.copy()))
    np.testing.assert_array_equal(np.stack(ours), np.stack(theirs))
    np.testing.assert_array_equal(res.events, events)
    np.testing.assert_array_equal(res.collisions, collisions)
    assert res.potential.keys() == potential.keys()
    for k in potential:
        np.testing.assert_array_equal(res.potential[k], potential[k], err_msg=k)


def test_the_guard_can_fail():
    """A one-ulp change of one input changes the digests (the guard is not vacuous)."""
    cfg = Config().replace(**BASE, **CASES["naive-n80"])
    nudged = cfg.replace(robot__step=float(np.nextafter(cfg.robot.step, 1.0)))
    a, b = Digest(), Digest()
    simulate(cfg.replace(run__steps=20), trajectory_hook=lambda t, p, o: a.add(p))
    simulate(nudged.replace(run__steps=20), trajectory_hook=lambda t, p, o: b.add(p))
    assert a.hex() != b.hex()

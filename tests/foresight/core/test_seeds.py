"""The one derivation of a run's random streams (foresight.core.seeds)."""

import numpy as np

from foresight.core.seeds import DERIVATION, STREAMS, run_rngs, seeds_record, stream


def test_streams_are_the_documented_seed_sequences():
    for seed in (0, 2, 12345):
        for run in (0, 3):
            for name, k in STREAMS.items():
                want = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(run, k))).random(8)
                np.testing.assert_array_equal(stream(seed, run, name).random(8), want)


def test_the_join_stream_is_independent_of_the_batch_streams():
    rngs = run_rngs(7, 0, tuple(STREAMS))
    draws = {name: g.random(4) for name, g in rngs.items()}
    assert len({d.tobytes() for d in draws.values()}) == len(STREAMS)
    assert set(run_rngs(7, 0)) == {"obstacles", "robots", "respawn"}  # the batch simulator's three


def test_the_recorded_derivation_names_every_stream():
    """What a provenance records (seeds_record) is the derivation `stream` runs, every stream of it."""
    rec = seeds_record(2012)
    assert rec == {"base_seed": 2012, "derivation": DERIVATION, "streams": STREAMS}
    assert DERIVATION.startswith("SeedSequence(base_seed, spawn_key=(run, stream)); stream 0 obstacles, ")
    for k in STREAMS.values():
        assert f" {k} " in DERIVATION
    assert "3 robots that join mid-run" in DERIVATION

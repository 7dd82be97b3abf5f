"""The seed streams of a run: the one derivation every producer of a run uses.

Stream k of run r of base seed S is `SeedSequence(S, spawn_key=(r, k))`: 0 obstacles,
1 initial robots, 2 respawns, 3 robots that join mid-run (fleets only). A run's obstacles
and starting positions therefore depend only on (S, r) and the config, never on the method
or on how runs are split across workers (common random numbers: every method sees the
same obstacles), and the fleet's extra stream never disturbs the other three.
"""

from __future__ import annotations

import numpy as np

__all__ = ["DERIVATION", "STREAMS", "run_rngs", "seeds_record", "stream"]

STREAMS = {"obstacles": 0, "robots": 1, "respawn": 2, "join": 3}
_DRAWS = {"obstacles": "obstacles", "robots": "initial robots", "respawn": "respawns",
          "join": "robots that join mid-run (fleets only)"}  # what each stream draws
DERIVATION = ("SeedSequence(base_seed, spawn_key=(run, stream)); stream "
              + ", ".join(f"{k} {_DRAWS[name]}" for name, k in STREAMS.items()))


def seeds_record(base_seed: int) -> dict[str, object]:
    """How a result's random numbers were drawn, for its provenance: the base seed, the
    derivation in words and the streams by name."""
    return {"base_seed": base_seed, "derivation": DERIVATION, "streams": dict(STREAMS)}


def stream(seed: int, run: int, name: str) -> np.random.Generator:
    """The generator of stream `name` (a key of STREAMS) of run `run`."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(run, STREAMS[name])))


def run_rngs(seed: int, run: int, names: tuple[str, ...] = ("obstacles", "robots", "respawn")
             ) -> dict[str, np.random.Generator]:
    """The generators of the named streams of one run, by name."""
    return {name: stream(seed, run, name) for name in names}

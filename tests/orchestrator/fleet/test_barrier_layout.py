"""The same-traffic barrier's scene is the lockstep fleet's tick-0 scene (orchestrator.fleet.layout
re-derives it because foresight.bus may not import world/), grouped by cell as the world groups it."""

import json

import numpy as np
import pytest

from foresight.core.params import Config
from orchestrator.fleet.layout import fleet_layout
from orchestrator.fleet.traffic import cells_of
from world.sim import WorldSim


@pytest.mark.parametrize("n, m, seed", [(6, 3, 0), (80, 3, 0), (40, 2, 7)])
def test_layout_is_the_worlds_initial_scene(n, m, seed):
    cfg = Config().replace(run__robots=n, obstacles__count=m, run__seed=seed)
    layout = json.loads(json.dumps(fleet_layout(cfg)))  # what the processes read back
    sim = WorldSim(cfg)
    assert np.array_equal(np.array(layout["robots"]), sim.initial)
    assert np.array_equal(np.array(layout["obstacles"]).reshape(-1, 2), sim.obstacle_pos)
    assert layout["cell_size"] == cfg.robot.sensing_range * (1.0 + 1e-6)


def test_cells_of_groups_like_the_world():
    layout = {"cell_size": 8.0, "robots": [[1.0, 1.0], [-0.5, 2.0], [7.9, 0.1]], "obstacles": [[2.0, 3.0], [-9.0, 0.0]]}
    assert cells_of(layout) == [
        (-2, 0, [], [], [1], [-9.0, 0.0]),
        (-1, 0, [1], [-0.5, 2.0], [], []),
        (0, 0, [0, 2], [1.0, 1.0, 7.9, 0.1], [0], [2.0, 3.0]),
    ]

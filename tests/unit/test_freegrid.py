"""The grid that answers which points lie in the free space gives the exact answers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import box

from nrobotic.planner.scenario import load_scenario
from nrobotic.planner.world import World
from nrobotic.robots.freegrid import FreeGrid

SCENARIOS = Path(__file__).resolve().parents[2] / "src" / "nrobotic" / "data" / "scenarios"


def test_the_grid_answers_as_contains_xy_everywhere_on_a_warehouse() -> None:
    world = World.from_scenario(load_scenario(SCENARIOS / "warehouse6.json"), 0.5)
    grid = FreeGrid(world.free_check, world.bounds, cell=0.25, tile=8, tiles_per_call=3)
    rng = np.random.default_rng(7)
    x0, y0, x1, y1 = world.bounds
    for k in range(40):
        c = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
        pts = c + rng.normal(0.0, 4.0, size=(3000, 2))  # some beyond the bounds
        pts[:50] = np.round(pts[:50] * 4) / 4  # on cell corners and edges
        if k == 0:
            pts[50] = np.nan
        sorted_before = int(grid.sorted_tiles.sum())
        got = grid.contains(pts)
        want = shapely.contains_xy(world.free_check, pts[:, 0], pts[:, 1])
        assert (got == want).all()
        assert int(grid.sorted_tiles.sum()) - sorted_before <= 3  # a bounded cost per call
    # cells were sorted out: most points are answered from the grid, not tested exactly
    known = grid.state[grid.state != 0]
    assert len(known) and ((known == 1) | (known == 2)).mean() > 0.5


def test_cells_wholly_inside_outside_and_crossed_by_the_boundary() -> None:
    region = box(0, 0, 10, 10).difference(box(3.1, 3.1, 6.9, 6.9))
    grid = FreeGrid(region, (0.0, 0.0, 10.0, 10.0), cell=1.0, tile=4, tiles_per_call=100)
    pts = np.array([[1.5, 1.5], [5.0, 5.0], [3.05, 5.0], [3.15, 5.0], [10.0, 5.0], [-1.0, 2.0]])
    got = grid.contains(pts)
    assert got.tolist() == shapely.contains_xy(region, pts[:, 0], pts[:, 1]).tolist()
    assert got.tolist() == [True, False, True, False, False, False]
    assert grid.state[1, 1] == 1 and grid.state[5, 5] == 2 and grid.state[3, 5] == 3
    assert grid.contains(np.zeros((0, 2))).shape == (0,)

"""The shortest way out of a region through the free space (``robots.wayout``)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest
import shapely
from shapely.geometry import Polygon

from nrobotic.robots.wayout import way_out

RADIUS = 0.8
#: two shelves with an aisle between them (y 10-18, x 10-20), a hall round them
SHELVES = shapely.union_all([Polygon.from_bounds(10, 0, 20, 10),
                             Polygon.from_bounds(10, 18, 20, 30)])
GROWN = SHELVES.buffer(RADIUS)
#: a moving object's way along the aisle, covering it
WAY = Polygon.from_bounds(0, 10, 40, 18)


def _free(q: npt.NDArray[np.float64]) -> npt.NDArray[np.bool_]:
    return ~np.asarray(shapely.contains_xy(GROWN, q[:, 0], q[:, 1]), dtype=bool)


def _out(q: npt.NDArray[np.float64]) -> npt.NDArray[np.bool_]:
    return ~np.asarray(shapely.dwithin(WAY, shapely.points(q), RADIUS + 0.3), dtype=bool)


def _valid(a: npt.NDArray[np.float64], b: npt.NDArray[np.float64]) -> npt.NDArray[np.bool_]:
    segs = shapely.linestrings(np.stack([a, b], axis=1))
    return ~np.asarray(shapely.intersects(GROWN, segs), dtype=bool)


def test_the_way_out_of_an_aisle_goes_round_a_shelf_end() -> None:
    start = np.array([13.0, 16.5])  # nearer the west end
    path = way_out(start, _free, _out, _valid)
    assert path is not None and np.allclose(path[0], start)
    assert bool(_out(path[-1:])[0]) and bool(_free(path[-1:])[0])
    assert _valid(path[:-1], path[1:]).all()  # every segment keeps the radius off
    assert path[:, 0].min() <= 10.0 - RADIUS + 1e-9  # round the west end
    # the nearest way out: along the aisle to its end, then out of the way's reach
    length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    assert length < (13.0 - 9.2) + (18.0 + RADIUS + 0.3 - 16.5) + 1.0
    assert len(path) <= 4  # cut short where straight segments are valid: few turns


def test_no_way_out_within_reach_is_none() -> None:
    assert way_out(np.array([15.0, 14.0]), _free, _out, _valid, reach=3.0) is None


def test_the_start_counts_as_free_and_bad_sizes_are_refused() -> None:
    # standing (by a rounding) just inside the grown shelf, the robot still gets out
    start = np.array([15.0, 18.0 - RADIUS + 0.01])
    assert not bool(_free(start[None])[0])
    assert way_out(start, _free, _out, _valid) is not None
    with pytest.raises(ValueError, match="reach and cell"):
        way_out(start, _free, _out, _valid, reach=0.0)

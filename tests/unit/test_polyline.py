"""Arc-length cuts of a path agree with shapely's project and substring."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import LineString, Point
from shapely.ops import substring

from nrobotic.planner.polyline import arc_lengths, cut, locate


@pytest.mark.parametrize("seed", range(20))
def test_locate_and_cut_match_shapely(seed: int) -> None:
    rng = np.random.default_rng(seed)
    coords = rng.uniform(-10, 10, (int(rng.integers(2, 8)), 2))
    if seed % 4 == 0:
        coords = np.vstack([coords[:2], coords[1:]])  # a zero-length segment
    line = LineString(coords)
    s = arc_lengths(coords)
    assert s[-1] == pytest.approx(line.length)
    for x, y in rng.uniform(-12, 12, (10, 2)):
        at = locate(coords, x, y)
        assert at == pytest.approx(line.project(Point(x, y)), abs=1e-9)
        end = at + float(rng.uniform(0, 15))
        mine = cut(coords, at, end)
        theirs = substring(line, at, min(end, line.length))
        if mine is None:
            assert theirs.length < 1e-9
            continue
        assert LineString(mine).hausdorff_distance(theirs) < 1e-9
        assert LineString(mine).length == pytest.approx(theirs.length, abs=1e-9)


def test_cut_clamps_to_the_path_and_drops_an_empty_part() -> None:
    coords = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 3.0]])
    assert cut(coords, -2.0, 2.0) == [(0.0, 0.0), (2.0, 0.0)]
    assert cut(coords, 3.0, 99.0) == [(3.0, 0.0), (4.0, 0.0), (4.0, 3.0)]
    assert cut(coords, 4.0, 5.0) == [(4.0, 0.0), (4.0, 1.0)]  # from a vertex: no repeat
    assert cut(coords, 7.0, 99.0) is None
    assert cut(coords, 2.0, 2.0) is None
    assert locate(coords, 5.0, 1.0) == pytest.approx(5.0)

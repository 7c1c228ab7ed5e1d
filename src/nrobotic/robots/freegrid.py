"""Which points lie in a polygonal region, fast: for the escape from a moving object,
which tests some 15,000 points of its candidate motions against the free space at
every control tick.

A grid of square cells over the region's bounds: a cell wholly inside the region's
interior answers True for every point in it, a cell that does not touch the region
answers False; the points in the other cells (those the region's boundary crosses)
and outside the grid are tested exactly (``shapely.contains_xy``), so the answers are
those of ``contains_xy`` itself. Cells are sorted out a tile at a time, the first
time a point falls in the tile (the escape looks only round the robot).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import shapely
from shapely.geometry.base import BaseGeometry

#: a cell not sorted out yet, wholly inside, wholly outside, crossed by the boundary
_UNKNOWN, _INSIDE, _OUTSIDE, _BOUNDARY = 0, 1, 2, 3


class FreeGrid:
    """``contains_xy(region, x, y)`` answered from a grid of ``cell``-metre cells over
    ``bounds``, sorted out ``tile`` × ``tile`` cells at a time as points fall in them,
    at most ``tiles_per_call`` tiles in one call (a few milliseconds)."""

    def __init__(
        self, region: BaseGeometry, bounds: tuple[float, float, float, float],
        cell: float = 0.25, tile: int = 16, tiles_per_call: int = 4,
    ) -> None:
        if cell <= 0 or tile < 1:
            raise ValueError(f"cell must be > 0 and tile >= 1, got {cell}, {tile}")
        self.region = region
        shapely.prepare(region)
        self.cell = float(cell)
        self.tile = int(tile)
        #: at most this many tiles are sorted out in one call (a bounded cost per call)
        self.tiles_per_call = max(1, int(tiles_per_call))
        self.x0, self.y0 = float(bounds[0]), float(bounds[1])
        self.nx = max(1, math.ceil((bounds[2] - bounds[0]) / cell))
        self.ny = max(1, math.ceil((bounds[3] - bounds[1]) / cell))
        self.state = np.zeros((self.nx, self.ny), dtype=np.int8)
        #: how much larger than a cell the boxes tested are: a point rounded into a cell
        #: lies in it all the same
        self._eps = 1e-9 * max(1.0, abs(self.x0), abs(self.y0), cell * max(self.nx, self.ny))
        self.sorted_tiles = np.zeros(
            (math.ceil(self.nx / tile), math.ceil(self.ny / tile)), dtype=bool
        )

    def contains(self, pts: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """For each point of an ``(n, 2)`` array: does the region contain it?"""
        p = np.asarray(pts, dtype=float).reshape(-1, 2)
        if len(p) == 0:
            return np.zeros(0, dtype=bool)
        fx = (p[:, 0] - self.x0) / self.cell
        fy = (p[:, 1] - self.y0) / self.cell
        on = (fx >= 0) & (fx < self.nx) & (fy >= 0) & (fy < self.ny)  # False for NaN
        everywhere = bool(on.all())
        if not everywhere:
            fx, fy = np.where(on, fx, 0.0), np.where(on, fy, 0.0)
        ix, iy = fx.astype(np.intp), fy.astype(np.intp)  # non-negative: floor
        flat = ix * self.ny + iy
        s = self.state.ravel()[flat]
        new = s == _UNKNOWN
        if not everywhere:
            new &= on
        if new.any():
            # the tiles most points fall in first; the points of the others are
            # tested exactly this time
            tiles, counts = np.unique((ix[new] // self.tile) * self.sorted_tiles.shape[1]
                                      + iy[new] // self.tile, return_counts=True)
            for t in tiles[np.argsort(-counts, kind="stable")][: self.tiles_per_call].tolist():
                self._sort_tile(*divmod(t, self.sorted_tiles.shape[1]))
            s = self.state.ravel()[flat]
            s[s == _UNKNOWN] = _BOUNDARY
        if not everywhere:
            s = np.where(on, s, _BOUNDARY)
        out: npt.NDArray[np.bool_] = s == _INSIDE
        exact = s == _BOUNDARY
        if exact.any():
            out[exact] = shapely.contains_xy(self.region, p[exact, 0], p[exact, 1])
        return out

    def _sort_tile(self, a: int, b: int) -> None:
        i0, j0 = a * self.tile, b * self.tile
        i1, j1 = min(i0 + self.tile, self.nx), min(j0 + self.tile, self.ny)
        self.sorted_tiles[a, b] = True
        e = self._eps
        whole = shapely.box(self.x0 + i0 * self.cell - e, self.y0 + j0 * self.cell - e,
                            self.x0 + i1 * self.cell + e, self.y0 + j1 * self.cell + e)
        if shapely.contains_properly(self.region, whole):
            self.state[i0:i1, j0:j1] = _INSIDE
            return
        if not shapely.intersects(self.region, whole):
            self.state[i0:i1, j0:j1] = _OUTSIDE
            return
        ii, jj = np.meshgrid(np.arange(i0, i1), np.arange(j0, j1), indexing="ij")
        x = self.x0 + ii.ravel() * self.cell
        y = self.y0 + jj.ravel() * self.cell
        cells = shapely.box(x - e, y - e, x + self.cell + e, y + self.cell + e)
        inside = np.asarray(shapely.contains_properly(self.region, cells), dtype=bool)
        touches = np.asarray(shapely.intersects(self.region, cells), dtype=bool)
        st = np.where(inside, _INSIDE, np.where(touches, _BOUNDARY, _OUTSIDE))
        self.state[i0:i1, j0:j1] = st.reshape(ii.shape).astype(np.int8)

"""Lanes: where moving objects have been seen driving, remembered for planning.

A forklift that drove along an aisle once is likely to drive along it again, long after
every robot lost sight of it. :class:`Lanes` keeps the centres of the moving objects
whose motion was sure, with their heading and half-width, and gives the planner the
lanes as *dashes*: strips along each lane with gaps across it at a fixed period. A path
that keeps out of the dashes can cross a lane (through a gap) but cannot drive along it
for more than a gap's length, so a robot's time in a moving object's lane is the time to
cross it.

Each lane is one group of remembered points (single linkage); the dashes run along its
mean heading (headings taken undirected: a forklift going and coming back drives one
lane), measured from its first point, so they stay where they were as the lane grows.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import shapely
from scipy.spatial import cKDTree
from shapely.geometry import LineString, Polygon
from shapely.geometry.base import BaseGeometry

from nrobotic.robots.estimate import linked_groups

Array = npt.NDArray[np.float64]


class Lanes:
    """Remembered centres of moving objects (``spacing_m`` apart at least)."""

    def __init__(self, spacing_m: float = 1.0, link_m: float = 3.0,
                 min_points: int = 4, max_points: int = 4000) -> None:
        self.spacing_m = spacing_m
        self.link_m = link_m
        self.min_points = min_points
        self.max_points = max_points
        # x, y, heading angle (undirected, in [0, pi)), half-width
        self._pts = np.zeros((0, 4))
        self._cache: tuple[tuple[int, float, float], list[Polygon]] | None = None
        self._array: tuple[list[Polygon], npt.NDArray[np.object_]] | None = None
        self._strips: tuple[int, list[Polygon]] | None = None

    def __len__(self) -> int:
        return len(self._pts)

    def add(self, x: float, y: float, vx: float, vy: float, half_width: float) -> bool:
        """Remember a moving object's centre and heading; False if one is that near."""
        if not all(math.isfinite(v) for v in (x, y, vx, vy, half_width)):
            return False
        if len(self._pts) >= self.max_points or math.hypot(vx, vy) < 1e-6:
            return False
        if len(self._pts):
            d = np.hypot(self._pts[:, 0] - x, self._pts[:, 1] - y)
            if float(d.min()) < self.spacing_m:
                return False
        ang = math.atan2(vy, vx) % math.pi
        self._pts = np.vstack([self._pts, [x, y, ang, half_width]])
        return True

    def dashes(self, dash_m: float, gap_m: float) -> list[Polygon]:
        """The lanes as strips ``dash_m`` long with ``gap_m`` gaps, across each lane's
        half-width (lanes of fewer than ``min_points`` points are left out)."""
        key = (len(self._pts), dash_m, gap_m)
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        out = self._lanes(dash_m + gap_m, dash_m)
        self._cache = (key, out)
        return out

    def _lanes(self, period: float, dash_m: float) -> list[Polygon]:
        """Each lane's cells whose distance along it, modulo ``period``, is under
        ``dash_m``, merged."""
        out: list[Polygon] = []
        pts = self._pts
        if len(pts):
            pairs = cKDTree(pts[:, :2]).query_pairs(self.link_m, output_type="ndarray")
            label = linked_groups(len(pts), pairs)
            half = self.spacing_m * 0.6
            for lab in np.unique(label):
                idx = np.flatnonzero(label == lab)  # in the order they were seen
                if len(idx) < self.min_points:
                    continue
                lane = pts[idx]
                # mean undirected heading: average the doubled angles
                a2 = math.atan2(float(np.sin(2 * lane[:, 2]).mean()),
                                float(np.cos(2 * lane[:, 2]).mean())) / 2
                u = np.array([math.cos(a2), math.sin(a2)])
                along = (lane[:, :2] - lane[0, :2]) @ u
                keep = np.mod(along, period) < dash_m
                if not keep.any():
                    continue
                cells = [_strip(p[:2], u, half, p[3]) for p in lane[keep]]
                out.extend(_polygons(shapely.union_all(cells)))
        return out

    def strips(self) -> list[Polygon]:
        """The lanes whole (no gaps): where the moving objects were seen driving."""
        if self._strips is None or self._strips[0] != len(self._pts):
            self._strips = (len(self._pts), self._lanes(1.0, math.inf))
        return self._strips[1]

    def dash_array(self, dash_m: float, gap_m: float) -> npt.NDArray[np.object_]:
        """``dashes`` as an array, for shapely's vectorised predicates."""
        dashes = self.dashes(dash_m, gap_m)
        if self._array is None or self._array[0] is not dashes:
            self._array = (dashes, np.asarray(dashes, dtype=object).reshape(-1))
        return self._array[1]

    def along(self, line: LineString, dash_m: float, gap_m: float) -> float:
        """How far ``line`` runs inside the lanes' dashes, metres."""
        total = 0.0
        for d in self.dashes(dash_m, gap_m):
            total += float(line.intersection(d).length)
        return total


def _strip(c: Array, u: Array, half_len: float, half_width: float) -> Polygon:
    n = np.array([-u[1], u[0]])
    a, b = u * half_len, n * half_width
    return Polygon([c - a - b, c + a - b, c + a + b, c - a + b])


def _polygons(g: BaseGeometry) -> list[Polygon]:
    if isinstance(g, Polygon):
        return [] if g.is_empty else [g]
    return [p for p in getattr(g, "geoms", []) if isinstance(p, Polygon) and not p.is_empty]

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

A straight lane in a corridor (walls on both sides) goes on along its heading, both ways,
as far as the map leaves room for the object (:meth:`Lanes.bound`): a forklift seen
driving a few metres along an aisle drives the rest of it too, where nobody has seen it
yet. In an open hall it may turn anywhere, and its lane is where it was seen.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import shapely
from scipy.spatial import cKDTree
from shapely.geometry import LineString, Point, Polygon
from shapely.geometry.base import BaseGeometry

from nrobotic.robots.estimate import linked_groups

Array = npt.NDArray[np.float64]


class Lanes:
    """Remembered centres of moving objects (``spacing_m`` apart at least)."""

    def __init__(self, spacing_m: float = 1.0, link_m: float = 3.0,
                 min_points: int = 4, max_points: int = 4000, side_m: float = 3.0) -> None:
        self.spacing_m = spacing_m
        self.side_m = side_m
        self.link_m = link_m
        self.min_points = min_points
        self.max_points = max_points
        # x, y, heading angle (undirected, in [0, pi)), half-width
        self._pts = np.zeros((0, 4))
        self._cache: tuple[tuple[int, object, float, float], list[Polygon]] | None = None
        self._array: tuple[list[Polygon], npt.NDArray[np.object_]] | None = None
        # key, the strips, each one's heading, and whether it is a straight lane in a
        # corridor
        self._strips: tuple[tuple[int, object], list[Polygon], list[Array],
                            list[bool]] | None = None
        self._walls: BaseGeometry | None = None
        self._walls_key: object = None
        self._far = 0.0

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

    def bound(self, key: object, walls: BaseGeometry | None) -> None:
        """Let each straight lane in a corridor go on along its heading, both ways, up
        to where its strip meets ``walls`` (the map's obstacles and its bounds' outline);
        ``None`` for no such extension. ``key`` names the walls (a map version): the
        lanes are cut again only when it changes."""
        if key == self._walls_key and (walls is None) == (self._walls is None):
            return
        self._walls, self._walls_key = walls, key
        self._far = 0.0
        if walls is not None and not walls.is_empty:
            x0, y0, x1, y1 = walls.bounds
            self._far = math.hypot(x1 - x0, y1 - y0)

    def dashes(self, dash_m: float, gap_m: float) -> list[Polygon]:
        """The lanes as strips ``dash_m`` long with ``gap_m`` gaps, across each lane's
        half-width (lanes of fewer than ``min_points`` points are left out)."""
        key = (len(self._pts), self._walls_key, dash_m, gap_m)
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        out = [g for g, _, _ in self._lanes(dash_m + gap_m, dash_m)]
        self._cache = (key, out)
        return out

    def _lanes(self, period: float, dash_m: float) -> list[tuple[Polygon, Array, bool]]:
        """Each lane's cells whose distance along it, modulo ``period``, is under
        ``dash_m``, merged, each with the lane's (undirected) heading, as a unit vector,
        and whether it is a straight lane in a corridor (:meth:`bound`)."""
        out: list[tuple[Polygon, Array, bool]] = []
        half = self.spacing_m * 0.6
        for idx in self._groups():
            lane = self._pts[idx]
            u, base, hw, goes_on = self._goes_on(lane)
            along = (lane[:, :2] - lane[0, :2]) @ u
            keep = np.mod(along, period) < dash_m
            cells = [_strip(p[:2], u, half, p[3]) for p in lane[keep]]
            if goes_on:
                cells += self._beyond(u, base, hw, along, period, dash_m)
            if cells:
                out.extend((g, u, goes_on) for g in _polygons(shapely.union_all(cells)))
        return out

    def _groups(self) -> list[npt.NDArray[np.intp]]:
        """The lanes, each as the indices of its points in the order they were seen:
        points linked within ``link_m``, groups of fewer than ``min_points`` left out.
        With walls (:meth:`bound`), groups that go on along their line (straight, in a
        corridor) and lie on one line (headings within 10 degrees, strips overlapping
        across) are one lane: going on along the line, each would cut the other's
        gaps with dashes of its own."""
        pts = self._pts
        if not len(pts):
            return []
        pairs = cKDTree(pts[:, :2]).query_pairs(self.link_m, output_type="ndarray")
        label = linked_groups(len(pts), pairs)
        groups = [g for g in (np.flatnonzero(label == lab) for lab in np.unique(label))
                  if len(g) >= self.min_points]
        if self._walls is None or len(groups) < 2:
            return groups
        lines = [self._goes_on(pts[g]) for g in groups]
        parent = list(range(len(groups)))

        def root(i: int) -> int:
            while parent[i] != i:
                i = parent[i]
            return i

        for i, (ui, ci, hi, si) in enumerate(lines):
            for j in range(i + 1, len(groups)):
                uj, cj, hj, sj = lines[j]
                if not (si and sj) or abs(float(ui @ uj)) < math.cos(math.radians(10.0)):
                    continue
                if abs(float((cj - ci) @ np.array([-ui[1], ui[0]]))) < hi + hj:
                    parent[root(j)] = root(i)
        merged: dict[int, list[npt.NDArray[np.intp]]] = {}
        for i, g in enumerate(groups):
            merged.setdefault(root(i), []).append(g)
        return [np.sort(np.concatenate(gs)) for gs in merged.values()]

    def _goes_on(self, lane: Array) -> tuple[Array, Array, float, bool]:
        """:func:`_line`, with ``straight`` true only for a lane in a corridor (with
        walls, :meth:`bound`) too: one that goes on along its line."""
        u, base, hw, straight = _line(lane)
        if not straight or self._walls is None or self._far <= 0.0:
            return u, base, hw, False
        along = (lane[:, :2] - base) @ u
        return u, base, hw, self._in_corridor(base, u, along, hw)

    def _beyond(self, u: Array, base: Array, hw: float, along: Array, period: float,
                dash_m: float) -> list[Polygon]:
        """The cells of a lane that goes on along its line (``base + s * u``, ``base``
        level with its first point; :meth:`_goes_on`) where it was not seen, as far as
        the walls leave room (:meth:`bound`), cut as the seen part is (``period``,
        ``dash_m``; ``along``: its points' distances along the line): the stretches of
        its line that hold a seen point and that a strip of its width runs along without
        meeting a wall."""
        walls = self._walls
        assert walls is not None
        lo, hi = float(along.min()) - self._far, float(along.max()) + self._far
        strip = _strip(base + u * (0.5 * (lo + hi)), u, 0.5 * (hi - lo), 0.75 * hw)
        hit = strip.intersection(walls)
        blocked = sorted(
            (float(a.min()), float(a.max()))
            for a in ((shapely.get_coordinates(g) - base) @ u for g in shapely.get_parts(hit))
            if len(a)
        )
        free: list[tuple[float, float]] = []
        at = lo
        for b0, b1 in blocked:
            if b0 > at:
                free.append((at, b0))
            at = max(at, b1)
        if hi > at:
            free.append((at, hi))
        cells: list[Polygon] = []
        for f0, f1 in free:
            if not ((along >= f0) & (along <= f1)).any():
                continue  # beyond a wall from every point seen
            for s0, s1 in _cut(f0, f1, period, dash_m):
                cells.append(_strip(base + u * (0.5 * (s0 + s1)), u, 0.5 * (s1 - s0), hw))
        return cells

    def _in_corridor(self, base: Array, u: Array, along: Array, hw: float) -> bool:
        """Whether walls flank the seen stretch of a lane on both sides, within
        ``side_m`` of its strip: an aisle, which the object can drive only along. In
        an open hall it may turn anywhere, and its lane is where it was seen."""
        assert self._walls is not None
        n = np.array([-u[1], u[0]])
        a0, a1 = float(along.min()), float(along.max())
        mid = base + u * (0.5 * (a0 + a1))
        half = 0.5 * (a1 - a0) + self.spacing_m
        return all(
            self._walls.intersects(_strip(mid + n * (side * (hw + 0.5 * self.side_m)), u,
                                          half, 0.5 * self.side_m))
            for side in (1.0, -1.0)
        )

    def strips(self) -> list[Polygon]:
        """The lanes whole (no gaps): where the moving objects were seen driving."""
        key = (len(self._pts), self._walls_key)
        if self._strips is None or self._strips[0] != key:
            whole = self._lanes(1.0, math.inf)
            self._strips = (key, [g for g, _, _ in whole], [u for _, u, _ in whole],
                            [on for _, _, on in whole])
        return self._strips[1]

    def crossings(self, line: LineString) -> list[tuple[Polygon, Array]]:
        """The lanes' strips (:meth:`strips`) that ``line`` runs into, each with its
        lane's (undirected) heading as a unit vector."""
        strips = self.strips()
        assert self._strips is not None
        return [(s, u.copy()) for s, u in zip(strips, self._strips[2], strict=True)
                if s.intersects(line)]

    def heading_at(self, x: float, y: float) -> Array | None:
        """The (undirected) heading, as a unit vector, of a straight lane in a corridor
        whose strip holds the point ``(x, y)`` (an object there can drive only along
        it), or None."""
        strips = self.strips()
        assert self._strips is not None
        p = Point(x, y)
        for strip, u, corridor in zip(strips, self._strips[2], self._strips[3], strict=True):
            if corridor and strip.covers(p):
                return u.copy()
        return None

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


def _heading(lane: Array, long_m: float = 12.0) -> Array:
    """A lane's undirected heading, as a unit vector: the mean of the moving objects'
    headings (the doubled angles averaged) or, once its points run ``long_m`` along
    it, their principal axis, which the noise of a few headings no longer turns."""
    a2 = math.atan2(float(np.sin(2 * lane[:, 2]).mean()),
                    float(np.cos(2 * lane[:, 2]).mean())) / 2
    u = np.array([math.cos(a2), math.sin(a2)])
    if len(lane) >= 3:
        xy = lane[:, :2] - lane[:, :2].mean(axis=0)
        axis = np.linalg.eigh(xy.T @ xy)[1][:, 1]
        if float(np.ptp(xy @ axis)) >= long_m:
            u = axis if float(axis @ u) >= 0.0 else -axis
    return u


def _line(lane: Array) -> tuple[Array, Array, float, bool]:
    """A lane's heading, the point of its line (the median across it) level with its
    first point, its half-width (the median) and whether it is straight: nine in ten
    of its points lie within half its half-width of that line. A bent one (a cart
    going round a corner) does not go on along its mean heading, no heading it
    drives."""
    u = _heading(lane)
    n = np.array([-u[1], u[0]])
    across = (lane[:, :2] - lane[0, :2]) @ n
    off = float(np.median(across))
    hw = float(np.median(lane[:, 3]))
    straight = float(np.percentile(np.abs(across - off), 90)) <= hw / 2.0
    return u, lane[0, :2] + n * off, hw, straight


def _cut(lo: float, hi: float, period: float, dash_m: float) -> list[tuple[float, float]]:
    """The stretches of ``[lo, hi]`` whose distance along, modulo ``period``, is under
    ``dash_m``."""
    if not math.isfinite(dash_m) or dash_m >= period:
        return [(lo, hi)] if hi > lo else []
    out = []
    for k in range(math.floor(lo / period), math.ceil(hi / period) + 1):
        s0, s1 = max(lo, k * period), min(hi, k * period + dash_m)
        if s1 > s0:
            out.append((s0, s1))
    return out


def same_side(strip: Polygon, u: Array, a: Array, b: Array) -> bool:
    """Whether the points ``a`` and ``b`` both lie outside ``strip`` and on one side of
    the line along ``u`` (its lane's heading) through its centroid."""
    if strip.covers(Point(*a)) or strip.covers(Point(*b)):
        return False
    c = np.asarray(strip.centroid.coords[0])
    da, db = np.asarray(a, dtype=float) - c, np.asarray(b, dtype=float) - c
    return float(u[0] * da[1] - u[1] * da[0]) * float(u[0] * db[1] - u[1] * db[0]) > 0.0


def _strip(c: Array, u: Array, half_len: float, half_width: float) -> Polygon:
    n = np.array([-u[1], u[0]])
    a, b = u * half_len, n * half_width
    return Polygon([c - a - b, c + a - b, c + a + b, c - a + b])


def _polygons(g: BaseGeometry) -> list[Polygon]:
    if isinstance(g, Polygon):
        return [] if g.is_empty else [g]
    return [p for p in getattr(g, "geoms", []) if isinstance(p, Polygon) and not p.is_empty]

"""Objects estimated from the robot's own sensor returns, and the path-blocked test.

:class:`ObjectEstimator` never looks at the ground truth. It keeps the world hit
points of recent sweeps (a time window), drops those the known map explains,
groups the rest by single linkage (points closer than ``cluster_distance_m``
belong together) and turns each group into a convex polygon that covers every
point's uncertainty:

* a narrow beam (infrared) return is a point known to ``k · sigma`` along its ray;
* a cone (ultrasonic) return is on the arc of ±half-angle at the measured range,
  so its point (on the central direction) is uncertain by the arc's chord,
  ``2 r sin(h / 2)``, as well.

A return *belongs to a known obstacle* when any place it could come from (its
point, or for a cone any point of its arc) lies within ``known_tolerance_m +
k · sigma`` of the known geometry (or of the bounds, the walls): the known map
explains the echo. Returns from other robots are dropped the same way, given
their discs.

:func:`blocks_path` finds where the rest of a path first comes within the robot
radius of a set of polygons.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import numpy.typing as npt
import shapely
from pydantic import BaseModel, ConfigDict, Field
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from shapely.geometry import Polygon, box
from shapely.geometry.base import BaseGeometry
from shapely.geometry.polygon import orient

from nrobotic.planner.scenario import circumscribed_radius
from nrobotic.robots.groundtruth import discs_array
from nrobotic.robots.sensors import Hits

Array = npt.NDArray[np.float64]

#: Points sampled on an ultrasonic arc when testing it against the known map.
_ARC_SAMPLES = 7


class EstimatorOptions(BaseModel):
    """How sensor returns become object polygons."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    window_s: float = Field(default=3.0, gt=0, description="how long a return is kept, seconds")
    max_points: int = Field(default=4000, ge=1, description="most returns kept (oldest dropped)")
    cluster_distance_m: float = Field(
        default=0.6, gt=0, description="returns nearer than this are one object, metres"
    )
    known_tolerance_m: float = Field(
        default=0.15, ge=0, description="a return this near a known obstacle is it, metres"
    )
    margin_m: float = Field(
        default=0.1, ge=0, description="least buffer around every return, metres"
    )
    sigma_k: float = Field(default=3.0, ge=0, description="range uncertainty in noise sigmas (1)")
    min_points: int = Field(default=1, ge=1, description="fewest returns that make an object")
    quad_segs: int = Field(default=2, ge=1, description="segments per quarter circle of buffers")


@dataclass(frozen=True)
class ObjectEstimate:
    """A discovered object: a convex polygon (metres, counter-clockwise, not closed)."""

    polygon: list[tuple[float, float]]
    points: int
    source_sensors: tuple[str, ...]

    def geometry(self) -> Polygon:
        return self._geometry

    @cached_property
    def _geometry(self) -> Polygon:
        return Polygon(self.polygon)


def _arcs(hits: Hits, mask: npt.NDArray[np.bool_]) -> npt.NDArray[np.object_]:
    """The arcs of possible echo positions of the cone returns in ``mask``, as linestrings."""
    h = hits.half_angle[mask]
    t = np.linspace(-1.0, 1.0, _ARC_SAMPLES)
    ang = np.arctan2(hits.directions[mask, 1], hits.directions[mask, 0])[:, None] + h[:, None] * t
    r = hits.ranges[mask, None]
    xy = np.stack([np.cos(ang) * r, np.sin(ang) * r], axis=-1) + hits.origins[mask, None, :]
    return np.asarray(shapely.linestrings(xy), dtype=object)


def _echo_places(hits: Hits) -> npt.NDArray[np.object_]:
    """Where each return could come from: a beam's point, a cone's arc."""
    cone = hits.half_angle > 0
    where = np.empty(len(hits), dtype=object)
    where[~cone] = shapely.points(hits.points[~cone])
    if cone.any():
        where[cone] = _arcs(hits, cone)
    return where


class ObjectEstimator:
    """Accumulates returns over time and estimates the objects the known map lacks.

    ``known`` is the known map's (possibly inflated) obstacle geometry;
    ``bounds`` (``xmin, ymin, xmax, ymax``) adds the walls.
    """

    def __init__(
        self,
        known: BaseGeometry | Sequence[BaseGeometry] | None = None,
        bounds: Sequence[float] | None = None,
        options: EstimatorOptions | None = None,
    ) -> None:
        self.options = options or EstimatorOptions()
        self.bounds = tuple(bounds) if bounds is not None else None
        self._points = np.zeros((0, 2))
        self._radius = np.zeros(0)  # each point's uncertainty radius, metres
        self._time = np.zeros(0)
        self._sensor = np.zeros(0, dtype=object)
        self._moving = np.zeros(0, dtype=bool)  # the sweep showed the return moving
        # the estimates of the kept returns as they are now (made again once they change)
        self._estimates: list[ObjectEstimate] | None = None
        self.set_known(known)

    def set_known(self, known: BaseGeometry | Sequence[BaseGeometry] | None) -> None:
        """Replace the known map (a new map version); drops kept returns it now explains."""
        geoms: list[BaseGeometry] = []
        if isinstance(known, BaseGeometry):
            geoms.append(known)
        elif known is not None:
            geoms.extend(known)
        if self.bounds is not None:
            geoms.append(box(*self.bounds).exterior)
        self.known = shapely.union_all(np.asarray(geoms, dtype=object)) if geoms else None
        if self.known is not None and not self.known.is_empty:
            shapely.prepare(self.known)
        else:
            self.known = None
        if len(self._points) and self.known is not None:
            tol = self.options.known_tolerance_m
            keep = ~np.asarray(
                shapely.dwithin(self.known, shapely.points(self._points), tol), dtype=bool
            )
            self._keep(keep)

    def __len__(self) -> int:
        """Returns kept now."""
        return len(self._points)

    def _keep(self, mask: npt.NDArray[np.bool_]) -> None:
        if mask.all():
            return
        self._estimates = None
        self._points = self._points[mask]
        self._radius = self._radius[mask]
        self._time = self._time[mask]
        self._sensor = self._sensor[mask]
        self._moving = self._moving[mask]

    def explained(self, hits: Hits, discs: npt.ArrayLike | None = None) -> npt.NDArray[np.bool_]:
        """For each return: could the known map (or one of ``discs``) have made it?

        ``discs`` ``(K, 3)`` are other robots (``cx, cy, r``, metres).
        """
        by_map, by_discs = self.explained_by(hits, discs)
        return by_map | by_discs

    def explained_by(
        self, hits: Hits, discs: npt.ArrayLike | None = None
    ) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
        """For each return: could the known map have made it, and could one of ``discs``?"""
        by_map, by_discs, _ = self.explanations(hits, discs)
        return by_map, by_discs

    def explanations(
        self, hits: Hits, discs: npt.ArrayLike | None = None, part: BaseGeometry | None = None
    ) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
        """:meth:`explained_by`, and for each return the known map explains, could
        ``part`` (some of the known map) have made it too (all False without ``part``)?"""
        n = len(hits)
        out = np.zeros(n, dtype=bool)
        by_discs = np.zeros(n, dtype=bool)
        by_part = np.zeros(n, dtype=bool)
        if n == 0:
            return out, by_discs, by_part
        tol = self._tolerance(hits)
        where = _echo_places(hits)
        if self.known is not None:
            out |= np.asarray(shapely.dwithin(self.known, where, tol), dtype=bool)
        if part is not None and out.any() and not part.is_empty:
            by_part[out] = np.asarray(shapely.dwithin(part, where[out], tol[out]), dtype=bool)
        d = discs_array(discs)
        if len(d):
            centres = shapely.points(d[:, :2])
            dist = shapely.distance(where[:, None], centres[None, :]) - d[None, :, 2]
            by_discs = (dist <= tol[:, None]).any(axis=1)
        return out, by_discs, by_part

    def _tolerance(self, hits: Hits) -> Array:
        return self.options.known_tolerance_m + self.options.sigma_k * hits.sigma

    def add(
        self, hits: Hits, t_s: float, discs: npt.ArrayLike | None = None,
        explained: npt.NDArray[np.bool_] | None = None,
        moving: npt.NDArray[np.bool_] | None = None,
    ) -> int:
        """Keep the returns of a sweep at time ``t_s`` (seconds) the known map lacks.

        Returns how many were kept. ``discs`` are other robots to ignore;
        ``explained``, if given, is ``explained(hits, discs)`` already worked out;
        ``moving`` flags the returns the sweep showed moving (:meth:`moving_share`).
        """
        self.prune(t_s)
        if len(hits) == 0:
            return 0
        new = ~(self.explained(hits, discs) if explained is None else explained)
        if not new.any():
            return 0
        opts = self.options
        self._estimates = None
        chord = 2.0 * hits.ranges[new] * np.sin(hits.half_angle[new] / 2.0)
        radius = np.maximum(opts.margin_m, np.hypot(opts.sigma_k * hits.sigma[new], chord))
        self._points = np.vstack([self._points, hits.points[new]])
        self._radius = np.concatenate([self._radius, radius])
        self._time = np.concatenate([self._time, np.full(int(new.sum()), t_s)])
        sensors = np.asarray(hits.sensor, dtype=object)[new]
        self._sensor = np.concatenate([self._sensor, sensors])
        flags = np.zeros(int(new.sum()), dtype=bool) if moving is None else moving[new]
        self._moving = np.concatenate([self._moving, flags])
        if len(self._points) > opts.max_points:
            self._keep(np.arange(len(self._points)) >= len(self._points) - opts.max_points)
        return int(new.sum())

    def persistent(
        self, points: npt.ArrayLike, t_s: float, min_age_s: float = 0.5, radius_m: float = 0.4
    ) -> npt.NDArray[np.bool_]:
        """For each point: is there a kept return at least ``min_age_s`` old within ``radius_m``?

        Returns of a static object pile up where they were; those of a moving one
        do not, so a fresh return with no old neighbour is a sign of motion.
        """
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        old = self._points[self._time <= t_s - min_age_s]
        if len(pts) == 0 or len(old) == 0:
            return np.zeros(len(pts), dtype=bool)
        d, _ = cKDTree(old).query(pts, k=1, distance_upper_bound=radius_m)
        return np.asarray(np.isfinite(d), dtype=bool)

    def moving_share(self, geometry: BaseGeometry, within_m: float = 0.3) -> float:
        """Of the kept returns within ``within_m`` of ``geometry``, the share whose sweep
        showed them moving (0 when there are none)."""
        if len(self._points) == 0:
            return 0.0
        near = np.asarray(
            shapely.dwithin(geometry, shapely.points(self._points), within_m), dtype=bool
        )
        return float(self._moving[near].mean()) if near.any() else 0.0

    def prune(self, t_s: float) -> None:
        """Forget returns older than the window at time ``t_s`` (seconds)."""
        if len(self._time):
            self._keep(self._time >= t_s - self.options.window_s)

    def forget(self, geometry: BaseGeometry) -> None:
        """Drop the kept returns within ``known_tolerance_m`` of ``geometry`` (a reported one)."""
        if len(self._points):
            near = shapely.dwithin(
                geometry, shapely.points(self._points), self.options.known_tolerance_m
            )
            self._keep(~np.asarray(near, dtype=bool))

    def clear(self) -> None:
        """Forget every kept return."""
        self._keep(np.zeros(len(self._points), dtype=bool))

    def clusters(self) -> list[npt.NDArray[np.intp]]:
        """Indices of the kept returns, grouped by single linkage."""
        n = len(self._points)
        if n == 0:
            return []
        pairs = cKDTree(self._points).query_pairs(
            self.options.cluster_distance_m, output_type="ndarray"
        )
        labels = linked_groups(n, pairs)
        order = np.argsort(labels, kind="stable")
        cuts = np.flatnonzero(np.diff(labels[order])) + 1
        return [g for g in np.split(order, cuts) if len(g) >= self.options.min_points]

    def estimates(self, t_s: float | None = None) -> list[ObjectEstimate]:
        """The objects seen in the window (pruned first when ``t_s`` is given)."""
        if t_s is not None:
            self.prune(t_s)
        if self._estimates is None:
            self._estimates = self._estimate()
        return list(self._estimates)

    def _estimate(self) -> list[ObjectEstimate]:
        groups = self.clusters()
        if not groups:
            return []
        q = self.options.quad_segs
        discs = shapely.buffer(
            shapely.points(self._points), circumscribed_radius(1.0, q) * self._radius, quad_segs=q
        )
        out = []
        for g in groups:
            hull = orient(shapely.convex_hull(shapely.geometrycollections(list(discs[g]))))
            ring = np.asarray(shapely.get_coordinates(hull.exterior), dtype=float)[:-1]
            out.append(
                ObjectEstimate(
                    polygon=[(float(x), float(y)) for x, y in ring],
                    points=len(g),
                    source_sensors=tuple(sorted({str(s) for s in self._sensor[g]})),
                )
            )
        return out


@dataclass(frozen=True)
class PathBlock:
    """Where a path first comes within the robot radius of an obstacle.

    ``segment`` indexes the original path's segment ``path[k] -> path[k + 1]``;
    ``point`` is the first such point (metres); ``distance`` the length along the
    remaining path to it (metres); ``obstacle`` indexes the polygons given.
    """

    segment: int
    point: tuple[float, float]
    distance: float
    obstacle: int


def blocks_path(
    path_points: npt.ArrayLike,
    obstacles_polygons: Sequence[BaseGeometry | Sequence[Sequence[float]]],
    robot_radius: float,
    from_index: int = 0,
    position: Sequence[float] | None = None,
) -> PathBlock | None:
    """First point of the remaining path within ``robot_radius`` of a polygon, or ``None``.

    The remaining path is ``path_points[from_index:]``, or with ``position`` (the
    robot, on segment ``from_index``) ``[position, *path_points[from_index + 1:]]``.
    Polygons are shapely geometries or lists of ``(x, y)``; the radius buffer is
    circumscribed so the test never misses a contact.
    """
    pts = np.asarray(path_points, dtype=float).reshape(-1, 2)
    rest = pts[from_index:].copy()
    if position is not None and len(rest):
        rest[0] = np.asarray(position, dtype=float)
    polys = np.asarray(
        [g if isinstance(g, BaseGeometry) else Polygon(g) for g in obstacles_polygons],
        dtype=object,
    )
    if len(rest) == 0 or len(polys) == 0:
        return None
    if robot_radius > 0:
        polys = shapely.buffer(polys, circumscribed_radius(robot_radius, 8), quad_segs=8)
    if len(rest) == 1:
        rest = np.vstack([rest, rest])
    segs = shapely.linestrings(np.stack([rest[:-1], rest[1:]], axis=1))
    touch = np.asarray(shapely.intersects(segs[:, None], polys[None, :]), dtype=bool)
    hit_segments = np.flatnonzero(touch.any(axis=1))
    if len(hit_segments) == 0:
        return None
    k = int(hit_segments[0])
    seg = segs[k]
    which = np.flatnonzero(touch[k])
    inter = shapely.intersection(seg, polys[which])
    firsts = []
    for g in inter:
        xy = np.asarray(shapely.get_coordinates(g), dtype=float)
        firsts.append(float(np.min(shapely.line_locate_point(seg, shapely.points(xy)))))
    j = int(np.argmin(firsts))
    along = firsts[j]
    point = np.asarray(shapely.get_coordinates(shapely.line_interpolate_point(seg, along)))[0]
    seg_len = np.linalg.norm(np.diff(rest, axis=0), axis=1)
    return PathBlock(
        segment=from_index + k,
        point=(float(point[0]), float(point[1])),
        distance=float(seg_len[:k].sum() + along),
        obstacle=int(which[j]),
    )


def linked_groups(n: int, pairs: npt.NDArray[np.intp]) -> npt.NDArray[np.int32]:
    """The group label of each of ``n`` points, two points being in one group when a
    chain of ``pairs`` (index pairs, ``(K, 2)``) links them: single linkage."""
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    return np.asarray(labels, dtype=np.int32)

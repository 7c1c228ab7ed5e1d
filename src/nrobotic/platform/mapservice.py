"""The global map: known obstacles plus everything robots discover, versioned.

Obstacle reports are validated (a bad polygon is rejected with a reason) and
merged: a report that overlaps, or comes within ``merge_distance`` of, a
discovered obstacle grows that obstacle (the union of both, or its convex hull
when the union falls apart); otherwise it becomes a new obstacle. A report that
``clears`` a discovered obstacle (a robot saw free space through it) takes it off
the map, unless it grew since the map version the robot knew it from. Every change
bumps the version.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import shapely
from shapely.geometry import Polygon, box
from shapely.geometry.base import BaseGeometry

from nrobotic.messages import MapMsg, MapObstacle, ObstacleReport
from nrobotic.planner.scenario import Scenario, validity_reason
from nrobotic.planner.world import World

#: Largest number of vertices accepted in one report.
MAX_REPORT_VERTICES = 512


class ReportRejected(ValueError):
    """An obstacle report that cannot be merged; ``str()`` is the reason."""


@dataclass
class MapChange:
    obstacle_id: str
    geometry: BaseGeometry
    created: bool
    #: taken off the map (``geometry`` is the outline it had)
    cleared: bool = False


@dataclass
class GlobalMap:
    bounds: tuple[float, float, float, float]
    obstacles: dict[str, MapObstacle] = field(default_factory=dict)
    version: int = 1
    merge_distance: float = 0.5
    _geoms: dict[str, BaseGeometry] = field(default_factory=dict)
    #: the version at which each obstacle got its outline
    _since: dict[str, int] = field(default_factory=dict)
    _next: int = 1

    @classmethod
    def from_scenario(cls, scenario: Scenario, merge_distance: float = 0.5) -> GlobalMap:
        m = cls(tuple(scenario.bounds), merge_distance=merge_distance)  # type: ignore[arg-type]
        for k, ob in enumerate(scenario.obstacles):
            geom = ob.geometry()
            oid = ob.id or f"K{k + 1}"
            m._add(oid, geom, "known", [])
        return m

    def _add(self, oid: str, geom: BaseGeometry, source: str, by: list[str]) -> None:
        shell = [(float(x), float(y)) for x, y in geom.exterior.coords[:-1]]
        holes = [[(float(x), float(y)) for x, y in r.coords[:-1]] for r in geom.interiors]
        self.obstacles[oid] = MapObstacle(
            id=oid, polygon=shell, holes=holes, source=source, reported_by=by
        )
        self._geoms[oid] = geom
        self._since[oid] = self.version + 1

    def validate(self, report: ObstacleReport) -> Polygon:
        pts = report.polygon
        if len(pts) < 3:
            raise ReportRejected(f"polygon has {len(pts)} points, needs at least 3")
        if len(pts) > MAX_REPORT_VERTICES:
            raise ReportRejected(f"polygon has {len(pts)} points, at most {MAX_REPORT_VERTICES}")
        if not all(math.isfinite(v) for p in pts for v in p):
            raise ReportRejected("polygon has a non-finite coordinate")
        poly = Polygon(pts)
        if poly.convex_hull.area <= 0:
            raise ReportRejected("degenerate polygon (zero area)")
        if not poly.is_valid:
            raise ReportRejected(f"invalid polygon ({validity_reason(poly)})")
        area = box(*self.bounds)
        if poly.intersection(area).area <= 0:  # outside, or touching the edge from outside
            raise ReportRejected("polygon lies outside the map bounds")
        if poly.area > 0.25 * area.area:
            raise ReportRejected("polygon covers more than a quarter of the map")
        return poly

    def clear(self, report: ObstacleReport) -> MapChange:
        """Take the obstacle ``report.clears`` off the map; raises :class:`ReportRejected`
        (no such obstacle, a known one, or one that grew since ``report.map_version``).
        Bumps the version."""
        oid = report.clears
        ob = self.obstacles.get(oid)
        if ob is None:
            raise ReportRejected(f"clears {oid!r}: no such obstacle on the map")
        if ob.source != "discovered":
            raise ReportRejected(f"clears {oid!r}: a known obstacle is never cleared")
        if self._since[oid] > report.map_version:
            raise ReportRejected(
                f"clears {oid!r}: its outline changed at map version {self._since[oid]}, "
                f"after version {report.map_version} that the robot knew it from"
            )
        geom = self._geoms.pop(oid)
        del self.obstacles[oid]
        del self._since[oid]
        self.version += 1
        return MapChange(oid, geom, created=False, cleared=True)

    def merge(self, report: ObstacleReport) -> MapChange:
        """Merge a report; raises :class:`ReportRejected`. Bumps the version."""
        poly = self.validate(report).intersection(box(*self.bounds))
        if not isinstance(poly, Polygon):
            poly = poly.convex_hull
        if isinstance(poly, Polygon) and self._covered_by_known(poly):
            raise ReportRejected("polygon lies on a known obstacle")
        near = [
            oid
            for oid, g in self._geoms.items()
            if self.obstacles[oid].source == "discovered"
            and g.distance(poly) <= self.merge_distance
        ]
        if near:
            oid = near[0]
            merged = shapely.union_all([poly, *(self._geoms[o] for o in near)])
            if not isinstance(merged, Polygon) or merged.interiors:
                merged = merged.convex_hull
            by = sorted({*self.obstacles[oid].reported_by, report.robot_id})
            for other in near[1:]:
                by = sorted({*by, *self.obstacles[other].reported_by})
                del self.obstacles[other]
                del self._geoms[other]
                del self._since[other]
            self._add(oid, merged, "discovered", by)
            created = False
        else:
            oid = f"D{self._next}"
            self._next += 1
            self._add(oid, poly, "discovered", [report.robot_id])
            created = True
        self.version += 1
        return MapChange(oid, self._geoms[oid], created)

    def _covered_by_known(self, poly: Polygon) -> bool:
        known = [g for oid, g in self._geoms.items() if self.obstacles[oid].source == "known"]
        if not known:
            return False
        return bool(shapely.union_all(known).buffer(self.merge_distance).covers(poly))

    def message(self, stamp_ns: int) -> MapMsg:
        return MapMsg(
            stamp_ns=stamp_ns,
            seq=self.version,
            version=self.version,
            bounds=self.bounds,
            obstacles=list(self.obstacles.values()),
        )


def world_from_map(
    msg: MapMsg, radius: float, extra: list[BaseGeometry] | None = None
) -> World:
    """A planning world from a map message (plus extra geometries, e.g. what a robot sensed)."""
    geoms: list[BaseGeometry] = [Polygon(o.polygon, o.holes) for o in msg.obstacles]
    geoms += extra or []
    return World(tuple(msg.bounds), geoms, radius)  # type: ignore[arg-type]

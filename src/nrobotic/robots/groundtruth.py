"""The simulated world as it really is: what the sensors see, never what planners see.

:class:`GroundTruth` holds every static obstacle of a scenario (known and hidden)
and its moving objects. Moving objects are a pure function of the simulated
time ``t_s`` (seconds since the run started), so every process that knows the
scenario and the clock computes the same positions without talking.

For ray casting a :class:`Scene` is the world at one instant as plain arrays:
polygon edges ``(E, 4)`` (``x0, y0, x1, y1``, metres) and exact circles
``(C, 3)`` (``cx, cy, r``, metres). The static part is built once; the moving
objects and the other robots' discs are added per query.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import shapely
from shapely.geometry import box
from shapely.geometry.base import BaseGeometry

from nrobotic.planner.scenario import DynamicObstacle, Obstacle, Scenario

Array = npt.NDArray[np.float64]


def polygon_edges(geom: BaseGeometry) -> Array:
    """Every ring segment of a polygon or multipolygon (shells and holes) as ``(E, 4)``."""
    rings = shapely.get_rings(np.asarray(shapely.get_parts(geom), dtype=object))
    if len(rings) == 0:
        return np.zeros((0, 4))
    parts = []
    for ring in rings:
        xy = np.asarray(shapely.get_coordinates(ring), dtype=float)
        parts.append(np.hstack([xy[:-1], xy[1:]]))
    return np.vstack(parts)


def discs_array(discs: npt.ArrayLike | None) -> Array:
    """Discs given as ``[(cx, cy, r), ...]`` (or ``None``) as a ``(K, 3)`` float array."""
    if discs is None:
        return np.zeros((0, 3))
    a = np.asarray(discs, dtype=float)
    return a.reshape(-1, 3) if a.size else np.zeros((0, 3))


@dataclass(frozen=True, eq=False)
class Scene:
    """The world at one instant, ready for ray casting.

    ``edges`` is ``(E, 4)`` segments ``x0, y0, x1, y1`` and ``circles`` ``(C, 3)``
    discs ``cx, cy, r``; metres.
    """

    edges: Array
    circles: Array
    #: ``edges[:, :2]`` and ``edges[:, 2:] - edges[:, :2]``, kept for the ray caster.
    starts: Array = field(init=False)
    deltas: Array = field(init=False)

    def __post_init__(self) -> None:
        e = np.ascontiguousarray(self.edges, dtype=float).reshape(-1, 4)
        object.__setattr__(self, "edges", e)
        object.__setattr__(self, "circles", discs_array(self.circles))
        object.__setattr__(self, "starts", np.ascontiguousarray(e[:, :2]))
        object.__setattr__(self, "deltas", np.ascontiguousarray(e[:, 2:] - e[:, :2]))

    def near(self, x: float, y: float, reach: float) -> Scene:
        """The part of this scene that can lie within ``reach`` of (x, y): the edges
        whose bounding box and the discs whose extent meet the square round it (a ray
        cast from within that reach no farther than it meets nothing else)."""
        e, c = self.edges, self.circles
        keep_e = (
            (np.minimum(e[:, 0], e[:, 2]) <= x + reach)
            & (np.maximum(e[:, 0], e[:, 2]) >= x - reach)
            & (np.minimum(e[:, 1], e[:, 3]) <= y + reach)
            & (np.maximum(e[:, 1], e[:, 3]) >= y - reach)
        )
        keep_c = (np.abs(c[:, 0] - x) - c[:, 2] <= reach) & (np.abs(c[:, 1] - y) - c[:, 2] <= reach)
        if keep_e.all() and keep_c.all():
            return self
        return Scene(e[keep_e], c[keep_c])

    def with_discs(self, discs: npt.ArrayLike | None) -> Scene:
        """This scene plus more discs (other robots, ``(K, 3)``)."""
        extra = discs_array(discs)
        if len(extra) == 0:
            return self
        return Scene(self.edges, np.vstack([self.circles, extra]))


class MovingObstacle:
    """A scenario's dynamic obstacle: its shape translated along its waypoints.

    The shape as the scenario gives it is where the object is at ``t = 0``; at
    time ``t`` it is translated by ``position(t) - waypoints[0]``. The reference
    point moves at ``speed`` m/s along the waypoint polyline, back and forth
    (``loop = false``) or round the closed polyline back to the first waypoint
    (``loop = true``). One waypoint or zero speed means it stands still.
    """

    def __init__(self, spec: DynamicObstacle) -> None:
        self.spec = spec
        self.id = spec.id
        pts = np.asarray(spec.waypoints, dtype=float).reshape(-1, 2)
        if spec.loop and len(pts) > 1:
            pts = np.vstack([pts, pts[:1]])
        self.waypoints = pts
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        self.cumulative = np.concatenate([[0.0], np.cumsum(seg)])
        self.length = float(self.cumulative[-1])
        #: Arc length of one full cycle, metres (twice the length when going back and forth).
        self.cycle = self.length if spec.loop else 2.0 * self.length
        self.circle = spec.circle
        self._geometry = spec.geometry()
        self._edges = polygon_edges(self._geometry) if spec.circle is None else np.zeros((0, 4))

    @property
    def period_s(self) -> float:
        """Seconds for one full cycle (``inf`` when it does not move)."""
        if self.spec.speed <= 0 or self.length <= 0:
            return float("inf")
        return self.cycle / self.spec.speed

    def position(self, t_s: float) -> Array:
        """Where the reference point (the first waypoint at ``t = 0``) is at ``t_s``, metres."""
        if self.spec.speed <= 0 or self.length <= 0:
            return np.array(self.waypoints[0], dtype=float)
        s = float(np.mod(self.spec.speed * t_s, self.cycle))
        if s > self.length:
            s = self.cycle - s
        k = int(np.searchsorted(self.cumulative, s, side="right")) - 1
        k = min(max(k, 0), len(self.cumulative) - 2)
        span = self.cumulative[k + 1] - self.cumulative[k]
        u = 0.0 if span <= 0 else (s - self.cumulative[k]) / span
        return np.asarray(self.waypoints[k] + u * (self.waypoints[k + 1] - self.waypoints[k]))

    def offset(self, t_s: float) -> Array:
        """Translation of the shape at ``t_s`` from where the scenario draws it, metres."""
        return np.asarray(self.position(t_s) - self.waypoints[0])

    def shape_at(self, t_s: float) -> BaseGeometry:
        """The shape at ``t_s`` as a shapely geometry (a circle as its circumscribed polygon)."""
        dx, dy = self.offset(t_s)
        moved: BaseGeometry = shapely.transform(self._geometry, lambda xy: xy + np.array([dx, dy]))
        return moved

    def edges_at(self, t_s: float) -> Array:
        """Polygon edges at ``t_s`` as ``(E, 4)`` (empty for a circle)."""
        if len(self._edges) == 0:
            return self._edges
        dx, dy = self.offset(t_s)
        return np.asarray(self._edges + np.array([dx, dy, dx, dy]), dtype=float)

    def disc_at(self, t_s: float) -> Array:
        """The exact circle at ``t_s`` as ``(1, 3)`` (empty ``(0, 3)`` for a polygon)."""
        if self.circle is None:
            return np.zeros((0, 3))
        cx, cy = np.asarray(self.circle.center, dtype=float) + self.offset(t_s)
        return np.array([[cx, cy, self.circle.radius]])


class GroundTruth:
    """Every obstacle of a scenario as the simulation sees it.

    ``known`` and ``hidden`` keep the scenario's static obstacles as shapely
    geometries (circles as their circumscribed polygons, for drawing and
    distances); the ray caster uses exact circles instead. When ``walls`` is
    true the bounds rectangle's sides also return echoes.
    """

    def __init__(self, scenario: Scenario, walls: bool = True) -> None:
        self.bounds: tuple[float, float, float, float] = tuple(scenario.bounds)  # type: ignore[assignment]
        self.known: list[BaseGeometry] = [o.geometry() for o in scenario.obstacles]
        self.hidden: list[BaseGeometry] = [o.geometry() for o in scenario.hidden_obstacles]
        self.dynamic = [MovingObstacle(d) for d in scenario.dynamic_obstacles]
        statics: list[Obstacle] = [*scenario.obstacles, *scenario.hidden_obstacles]
        edges = [polygon_edges(o.geometry()) for o in statics if o.circle is None]
        if walls:
            edges.append(polygon_edges(box(*self.bounds)))
        circles = [(*o.circle.center, o.circle.radius) for o in statics if o.circle is not None]
        self.static = Scene(np.vstack(edges) if edges else np.zeros((0, 4)), discs_array(circles))

    @classmethod
    def from_scenario(cls, scenario: Scenario, walls: bool = True) -> GroundTruth:
        return cls(scenario, walls)

    @property
    def statics(self) -> list[BaseGeometry]:
        """Known and hidden static obstacles as shapely geometries."""
        return [*self.known, *self.hidden]

    def at(self, t_s: float) -> list[BaseGeometry]:
        """The moving objects' shapes at ``t_s`` (seconds since the run start)."""
        return [m.shape_at(t_s) for m in self.dynamic]

    def scene(self, t_s: float, robots: npt.ArrayLike | None = None) -> Scene:
        """The world at ``t_s`` for the ray caster: statics, moving objects and ``robots``.

        ``robots`` are the *other* robots' discs ``(K, 3)`` (``cx, cy, r``, metres);
        leave the sensing robot out or its sensors will see its own body.
        """
        discs = [self.static.circles, discs_array(robots)]
        discs += [m.disc_at(t_s) for m in self.dynamic]
        moving_edges = [m.edges_at(t_s) for m in self.dynamic if m.circle is None]
        edges = np.vstack([self.static.edges, *moving_edges]) if moving_edges else self.static.edges
        return Scene(edges, np.vstack(discs))


def discs_of(centers: Sequence[Sequence[float]], radii: Sequence[float]) -> Array:
    """Robot discs from centres ``(K, 2)`` and radii ``(K,)`` as ``(K, 3)``, metres."""
    c = np.asarray(centers, dtype=float).reshape(-1, 2)
    return np.column_stack([c, np.asarray(radii, dtype=float).reshape(-1)])

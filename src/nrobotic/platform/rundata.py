"""What a run is made of, gathered from its messages: trails, plans, events, missions, map.

Filled live by the launcher (from the bus) or later from a recording; the
summary and the run plot are computed from it alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import shapely
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

from nrobotic.messages import (
    TERMINAL_MISSION_STATES,
    Event,
    MapMsg,
    Mission,
    PathMsg,
    Pose,
)
from nrobotic.planner import make_planner
from nrobotic.planner.scenario import Scenario
from nrobotic.planner.world import World
from nrobotic.robots.groundtruth import GroundTruth, MovingObstacle


@dataclass
class RunData:
    trails: dict[str, list[tuple[int, float, float, float]]] = field(default_factory=dict)
    plans: dict[str, list[PathMsg]] = field(default_factory=dict)
    events: dict[str, list[Event]] = field(default_factory=dict)
    missions: dict[str, Mission] = field(default_factory=dict)
    map: MapMsg | None = None
    #: outlines of discovered obstacles taken off the map (robots saw free space
    #: through them), by id
    cleared: dict[str, BaseGeometry] = field(default_factory=dict)

    def add_pose(self, p: Pose) -> None:
        self.trails.setdefault(p.robot_id, []).append((p.stamp_ns, p.x, p.y, p.radius))

    def add_path(self, p: PathMsg) -> None:
        self.plans.setdefault(p.robot_id, []).append(p)

    def add_event(self, e: Event) -> None:
        self.events.setdefault(e.robot_id, []).append(e)

    def add_mission(self, m: Mission) -> None:
        old = self.missions.get(m.id)
        if old is None or m.seq >= old.seq:
            self.missions[m.id] = m

    def add_map(self, m: MapMsg) -> None:
        if self.map is None or m.version >= self.map.version:
            if self.map is not None:
                # gone, and not merged into one still there
                now = [Polygon(o.polygon, o.holes) for o in m.obstacles
                       if o.source == "discovered"]
                ids = {o.id for o in m.obstacles}
                for o in self.map.obstacles:
                    g = Polygon(o.polygon, o.holes)
                    if o.source == "discovered" and o.id not in ids and not any(
                            g.intersects(n) for n in now):
                        self.cleared[o.id] = g
            self.map = m

    def all_missions_done(self, ids: list[str]) -> bool:
        return all(
            i in self.missions and self.missions[i].state in TERMINAL_MISSION_STATES for i in ids
        )


def _distance(trail: list[tuple[int, float, float, float]]) -> float:
    if len(trail) < 2:
        return 0.0
    xy = np.array([(x, y) for _, x, y, _ in trail])
    return float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())


def min_obstacle_clearance(
    truth: GroundTruth, trail: list[tuple[int, float, float, float]], t0_ns: int
) -> float:
    """Smallest distance from the robot's disc to any real object (static or moving), metres."""
    return min(min_static_clearance(truth, trail), min_moving_clearance(truth, trail, t0_ns))


def min_static_clearance(truth: GroundTruth, trail: list[tuple[int, float, float, float]]) -> float:
    """Smallest distance from the robot's disc to a static object (known or hidden), metres."""
    if not trail:
        return math.inf
    statics = truth.statics
    union = shapely.union_all(statics) if statics else Polygon()
    pts = np.array([(x, y) for _, x, y, _ in trail])
    r = trail[0][3]
    d = (
        np.asarray(shapely.distance(union, shapely.points(pts)))
        if not union.is_empty
        else np.full(len(pts), np.inf)
    )
    return float(d.min()) - r


def _seconds(trail: list[tuple[int, float, float, float]], t0_ns: int) -> npt.NDArray[np.float64]:
    """A trail's stamps as seconds since ``t0_ns`` (from the integers: exact to the ns)."""
    return np.array([(s - t0_ns) / 1e9 for s, _, _, _ in trail], dtype=float)


def _moving_gaps(mo: MovingObstacle, t: npt.NDArray[np.float64], a: npt.NDArray[np.float64]
                 ) -> npt.NDArray[np.float64]:
    """Per pose of a trail array ``a`` ``(N, 4)`` (stamp, x, y, radius) at times ``t``
    (simulated s), the gap between the robot's disc and the moving object, metres."""
    # the robot's position relative to the object's shape at 0
    shape0, off0 = mo.shape_at(0.0), mo.offset(0.0)
    off = np.array([mo.offset(float(tt)) for tt in t]).reshape(-1, 2) - off0
    d = np.asarray(shapely.distance(shape0, shapely.points(a[:, 1:3] - off)), dtype=float)
    return np.asarray(d - a[:, 3], dtype=float)


def min_moving_clearance(
    truth: GroundTruth, trail: list[tuple[int, float, float, float]], t0_ns: int
) -> float:
    """Smallest distance from the robot's disc to a moving object where it was, metres."""
    if not trail or not truth.dynamic:
        return math.inf
    a, t = np.array(trail, dtype=float), _seconds(trail, t0_ns)
    return min(float(_moving_gaps(mo, t, a).min()) for mo in truth.dynamic)


def _robot_gaps(
    a: npt.NDArray[np.float64], b: npt.NDArray[np.float64]
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.bool_]]:
    """Per pose of trail array ``a``, the gap between its disc and ``b``'s at the same
    time (``b`` interpolated; held at its ends beyond them), and whether ``b`` was
    recorded then."""
    bx = np.interp(a[:, 0], b[:, 0], b[:, 1])
    by = np.interp(a[:, 0], b[:, 0], b[:, 2])
    gap = np.hypot(a[:, 1] - bx, a[:, 2] - by) - a[:, 3] - b[0, 3]
    return gap, (a[:, 0] >= b[0, 0]) & (a[:, 0] <= b[-1, 0])


def min_robot_clearance(data: RunData) -> dict[str, float]:
    """Per robot, the smallest gap to another robot's disc at matched times, metres."""
    out = {rid: math.inf for rid in data.trails}
    ids = list(data.trails)
    arrays = {
        rid: np.array([(s, x, y, r) for s, x, y, r in data.trails[rid]], dtype=float)
        for rid in ids
    }
    for i, a in enumerate(ids):
        for b in ids[i + 1 :]:
            ta, tb = arrays[a], arrays[b]
            if len(ta) == 0 or len(tb) == 0:
                continue
            g = float(_robot_gaps(ta, tb)[0].min())
            out[a] = min(out[a], g)
            out[b] = min(out[b], g)
    return out


@dataclass(frozen=True)
class Contact:
    """A stretch of a robot's recorded poses at which its disc overlapped something real:
    a static obstacle (known or hidden), a moving object, or another robot's disc."""

    robot: str
    kind: str  #: "static", "moving" or "robot"
    other: str  #: the obstacle's id (or "hidden 2", "obstacle 5"), or the robot's
    start_s: float  #: simulated seconds since the run started
    end_s: float
    #: how far the robot's disc reached into the object at the worst pose, metres (> 0;
    #: with its centre inside an object, its radius: the summary's clearances alike)
    depth: float
    x: float  #: where the robot was at the worst pose
    y: float
    before: str  #: the robot's last event before the contact ("kind: reason"), or ""

    def as_dict(self) -> dict[str, Any]:
        return {"robot": self.robot, "kind": self.kind, "other": self.other,
                "start_s": round(self.start_s, 3), "end_s": round(self.end_s, 3),
                "depth": round(self.depth, 4), "x": round(self.x, 3), "y": round(self.y, 3),
                "before": self.before}


def _runs(mask: npt.NDArray[np.bool_]) -> list[tuple[int, int]]:
    """The ``[start, end)`` index ranges where ``mask`` holds."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def contacts(scenario: Scenario, data: RunData, t0_ns: int,
             truth: GroundTruth | None = None) -> list[Contact]:
    """Every contact in the run, in time order: each stretch of consecutive poses at
    which a robot's disc overlapped one object (static, moving) or one other robot
    (``truth``: the scenario's, if already made)."""
    truth = GroundTruth.from_scenario(scenario) if truth is None else truth
    statics = [*scenario.obstacles, *scenario.hidden_obstacles]
    names = [o.id or f"obstacle {k}" for k, o in enumerate(scenario.obstacles)]
    names += [o.id or f"hidden {k}" for k, o in enumerate(scenario.hidden_obstacles)]
    movers = [o.id or f"moving {k}" for k, o in enumerate(scenario.dynamic_obstacles)]
    geoms = np.array([o.geometry() for o in statics], dtype=object)
    arrays = {rid: np.array(tr, dtype=float).reshape(-1, 4)
              for rid, tr in data.trails.items() if tr}
    out: list[Contact] = []
    for rid, a in arrays.items():
        t = _seconds(data.trails[rid], t0_ns)
        pts = shapely.points(a[:, 1:3])
        gaps: list[tuple[str, str, npt.NDArray[np.float64]]] = []
        if len(geoms):
            d = np.asarray(shapely.distance(geoms[:, None], pts[None, :]), dtype=float)
            gaps += [("static", names[k], d[k] - a[:, 3]) for k in range(len(geoms))]
        gaps += [("moving", movers[k], _moving_gaps(mo, t, a))
                 for k, mo in enumerate(truth.dynamic)]
        for other, b in arrays.items():
            if other <= rid:  # each pair once
                continue
            gap, both = _robot_gaps(a, b)
            gaps.append(("robot", other, np.where(both, gap, np.inf)))
        events = sorted(data.events.get(rid, []), key=lambda e: e.stamp_ns)
        stamps = [e.stamp_ns for e in events]
        for kind, other, g in gaps:
            for i, j in _runs(g < 0):
                w = i + int(np.argmin(g[i:j]))
                k = int(np.searchsorted(stamps, a[i, 0], side="right")) - 1
                before = ": ".join(x for x in (events[k].kind, events[k].reason) if x) \
                    if k >= 0 else ""
                out.append(Contact(rid, kind, other, float(t[i]), float(t[j - 1]),
                                   float(-g[w]), float(a[w, 1]), float(a[w, 2]), before))
    return sorted(out, key=lambda c: (c.start_s, c.robot))


def contact_lines(found: list[dict[str, Any]]) -> list[str]:
    """One line per contact (as in a summary's ``contacts``), for people."""
    what = {"static": "a static object", "moving": "a moving object", "robot": "robot"}
    return [
        f"contact: {c['robot']} touched {what.get(c['kind'], c['kind'])} {c['other']} "
        f"by {c['depth']:.3f} m at ({c['x']:.2f}, {c['y']:.2f}), "
        f"{c['start_s']:.2f}-{c['end_s']:.2f} s"
        + (f"; last event before: {c['before']}" if c["before"] else "")
        for c in found
    ]


def summarize(
    scenario: Scenario, data: RunData, t0_ns: int, mission_ids: list[str]
) -> dict[str, Any]:
    """The launch summary of DESIGN.md: one record per robot."""
    truth = GroundTruth.from_scenario(scenario)
    clear_r = min_robot_clearance(data)
    robots = []
    by_robot: dict[str, list[Mission]] = {}
    for mid in mission_ids:
        m = data.missions.get(mid)
        if m is not None and m.robot:
            by_robot.setdefault(m.robot, []).append(m)
    for spec in scenario.fleet():
        rid = spec.id
        trail = data.trails.get(rid, [])
        ms = by_robot.get(rid, [])
        outcome = "no_mission"
        reason = ""
        if ms:
            states = [m.state for m in ms]
            outcome = "succeeded" if all(s == "succeeded" for s in states) else next(
                s for s in states if s != "succeeded"
            )
            reason = "; ".join(m.reason for m in ms if m.reason and m.state != "succeeded")
        optimum = None
        if ms:
            world = World.from_scenario(scenario, radius=spec.radius, include_hidden=True)
            start = spec.start
            total = 0.0
            for m in ms:
                res = make_planner("visibility", time_limit_s=30.0).plan(world, start, m.goal)
                if not res.success:
                    total = math.nan
                    break
                total += res.length
                start = m.goal
            optimum = None if math.isnan(total) else round(total, 4)
        evs = data.events.get(rid, [])
        replans = sum(1 for e in evs if e.kind == "replanning")
        duration = (trail[-1][0] - trail[0][0]) / 1e9 if len(trail) > 1 else 0.0
        if ms:
            done = [e.stamp_ns for e in evs if e.kind in ("arrived", "failed")]
            first = min(m.created_ns for m in ms)
            if done:
                duration = (max(done) - first) / 1e9
        robots.append(
            {
                "id": rid,
                "outcome": outcome,
                "reason": reason,
                "distance": round(_distance(trail), 4),
                "optimum": optimum,
                "replans": replans,
                "duration_s": round(duration, 3),
                "min_obstacle_clearance": _finite(min_obstacle_clearance(truth, trail, t0_ns)),
                "min_static_clearance": _finite(min_static_clearance(truth, trail)),
                "min_moving_clearance": _finite(min_moving_clearance(truth, trail, t0_ns)),
                "min_robot_clearance": _finite(clear_r.get(rid, math.inf)),
                "plans": len(data.plans.get(rid, [])),
            }
        )
    ok = bool(mission_ids) and all(
        data.missions.get(m) is not None and data.missions[m].state == "succeeded"
        for m in mission_ids
    )
    found = discovered(data)
    return {
        "scenario": scenario.name,
        "ok": ok,
        "robots": robots,
        "map_version": data.map.version if data.map else None,
        "discovered_obstacles": [
            [(round(x, 3), round(y, 3)) for x, y in g.exterior.coords[:-1]] for g in found
        ],
        "contacts": [c.as_dict() for c in contacts(scenario, data, t0_ns, truth)],
    }


def _finite(v: float) -> float | None:
    return round(v, 4) if math.isfinite(v) else None


def discovered(data: RunData) -> list[BaseGeometry]:
    if data.map is None:
        return []
    return [Polygon(o.polygon, o.holes) for o in data.map.obstacles if o.source == "discovered"]

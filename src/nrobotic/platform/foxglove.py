"""Foxglove views of nrobotic messages: the derived ``foxglove.*`` channels of a recording.

Foxglove's stock panels show a JSON channel whose schema is one of its own
(schema name ``foxglove.<Type>``, encoding ``jsonschema``, messages ``json``;
the schema files ship in ``nrobotic/data/foxglove-schemas``). For every
recorded message the :class:`FoxgloveViews` of the recorder adds:

- ``/foxglove/<fleet>/map`` (SceneUpdate): the map, known obstacles grey,
  discovered ones red, the bounds outlined;
- ``/foxglove/<fleet>/tf`` (FrameTransform): each pose, ``map`` -> ``<robot id>``;
- ``/foxglove/<fleet>/robots/<id>/pose`` (PoseInFrame): each pose;
- ``/foxglove/<fleet>/robots`` (SceneUpdate): the robots' discs, each in its own
  frame (sent when a robot first appears);
- ``/foxglove/<fleet>/robots/<id>/path`` (PosesInFrame): each planned path;
- ``/foxglove/<fleet>/robots/<id>/scan/ultrasonic`` and ``.../infrared``
  (LaserScan): each scan, one per sensor kind;
- ``/foxglove/<fleet>/obstacles/reports`` (SceneUpdate): each obstacle report (grey
  when it reports a discovered object gone);
- ``/foxglove/<fleet>/missions`` (SceneUpdate): mission goals, coloured by state;
- ``/foxglove/<fleet>/log`` (Log): events, mission states, mission requests,
  replan requests, robots appearing and disappearing.

Topics start with ``/``: they are no Zenoh keys, so replay never sends them.
Everything is in the ``map`` frame (metres, z = 0). Pose and scan views are
kept at most :data:`MAX_VIEW_RATE_HZ` times per second of the sender's time per
robot; the ``nrobotic.*`` channels beside them keep every message.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import cache
from importlib.resources import files
from typing import Any

import shapely
from pydantic import BaseModel
from shapely.geometry import Polygon

from nrobotic.messages import (
    Event,
    Liveliness,
    MapMsg,
    Mission,
    MissionRequestLog,
    MoversMsg,
    ObstacleReport,
    PathMsg,
    Pose,
    ReplanRequest,
    Scan,
)

#: The Foxglove schemas the views use (files ``<Type>.json``).
FOXGLOVE_TYPES = ("SceneUpdate", "FrameTransform", "PoseInFrame", "PosesInFrame", "LaserScan",
                  "Log")
#: Most pose and scan views per robot and second of recorded time.
MAX_VIEW_RATE_HZ = 50.0
MAP_FRAME = "map"

# foxglove.LogLevel and foxglove.LineType values
INFO, WARNING, ERROR = 2, 3, 4
LINE_STRIP, LINE_LOOP = 0, 1

Json = dict[str, Any]

GREY = (0.55, 0.55, 0.55, 0.9)
RED = (0.9, 0.15, 0.15, 0.55)
BLACK = (0.1, 0.1, 0.1, 1.0)
ORANGE = (1.0, 0.55, 0.0, 0.9)
MISSION_COLOURS = {
    "succeeded": (0.1, 0.7, 0.2, 0.9),
    "failed": (0.9, 0.1, 0.1, 0.9),
    "cancelled": (0.5, 0.5, 0.5, 0.9),
}
ROBOT_COLOURS = [(0.1, 0.6, 0.2, 0.9), (0.1, 0.7, 0.8, 0.9), (0.6, 0.6, 0.1, 0.9),
                 (0.9, 0.4, 0.7, 0.9), (0.2, 0.2, 0.6, 0.9), (0.0, 0.5, 0.5, 0.9)]
EVENT_LEVELS = {"failed": ERROR, "blocked": WARNING, "replanning": WARNING, "yielding": WARNING,
                "cancelled": WARNING}


@dataclass(frozen=True)
class View:
    """One derived message: its topic, schema name (``foxglove.<Type>``) and JSON object."""

    topic: str
    schema: str
    message: Json

    def data(self) -> bytes:
        """The message's JSON bytes (``ValueError`` for a NaN or infinity in it)."""
        return json.dumps(self.message, separators=(",", ":"), allow_nan=False).encode()


@cache
def schema_data(schema: str) -> bytes:
    """The bytes of the official JSON Schema of ``foxglove.<Type>``."""
    name = schema.removeprefix("foxglove.")
    if name not in FOXGLOVE_TYPES:
        raise KeyError(f"no Foxglove schema {schema!r} is shipped")
    path = files("nrobotic").joinpath("data", "foxglove-schemas", f"{name}.json")
    return path.read_bytes()


# -- building blocks ---------------------------------------------------------------------


def stamp(ns: int) -> Json:
    """A Foxglove time ``{sec, nsec}`` from integer nanoseconds (clamped at 0)."""
    ns = max(int(ns), 0)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _vec(x: float, y: float, z: float = 0.0) -> Json:
    return {"x": float(x), "y": float(y), "z": float(z)}


def _quat(theta: float) -> Json:
    return {"x": 0.0, "y": 0.0, "z": math.sin(theta / 2.0), "w": math.cos(theta / 2.0)}


def _pose(x: float = 0.0, y: float = 0.0, theta: float = 0.0, z: float = 0.0) -> Json:
    return {"position": _vec(x, y, z), "orientation": _quat(theta)}


def _colour(rgba: tuple[float, float, float, float]) -> Json:
    r, g, b, a = rgba
    return {"r": r, "g": g, "b": b, "a": a}


def _line(points: list[tuple[float, float]], rgba: tuple[float, float, float, float],
          kind: int = LINE_LOOP, thickness: float = 0.15, z: float = 0.02) -> Json:
    return {
        "type": kind, "pose": _pose(), "thickness": thickness, "scale_invariant": False,
        "points": [_vec(x, y, z) for x, y in points], "color": _colour(rgba), "colors": [],
        "indices": [],
    }


def _triangles(poly: Polygon, rgba: tuple[float, float, float, float]) -> Json:
    tris = shapely.get_parts(shapely.constrained_delaunay_triangles(poly))
    pts: list[Json] = []
    for t in tris:
        pts.extend(_vec(x, y) for x, y in list(t.exterior.coords)[:3])
    return {"pose": _pose(), "points": pts, "color": _colour(rgba), "colors": [], "indices": []}


def _entity(entity_id: str, stamp_ns: int, frame: str = MAP_FRAME, *, frame_locked: bool = False,
            metadata: dict[str, str] | None = None, **primitives: list[Json]) -> Json:
    ent: Json = {
        "timestamp": stamp(stamp_ns), "frame_id": frame, "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": frame_locked,
        "metadata": [{"key": k, "value": v} for k, v in (metadata or {}).items()],
    }
    for kind in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts",
                 "models"):
        ent[kind] = primitives.get(kind, [])
    return ent


def _scene(*entities: Json) -> Json:
    return {"deletions": [], "entities": list(entities)}


def _text(text: str, x: float, y: float, z: float = 0.6, size: float = 14.0) -> Json:
    return {"pose": _pose(x, y, z=z), "billboard": True, "font_size": size,
            "scale_invariant": True, "color": _colour(BLACK), "text": text}


def _log(stamp_ns: int, level: int, message: str, name: str) -> Json:
    return {"timestamp": stamp(stamp_ns), "level": level, "message": message, "name": name,
            "file": "", "line": 0}


# -- one view per message type -----------------------------------------------------------


def map_scene(m: MapMsg) -> Json:
    """The map as one scene entity ``map``: bounds, obstacles filled and outlined."""
    xmin, ymin, xmax, ymax = m.bounds
    lines = [_line([(xmin, ymin), (xmax, ymin), (xmax, ymax), (xmin, ymax)], BLACK)]
    tris = []
    for ob in m.obstacles:
        rgba = RED if ob.source == "discovered" else GREY
        poly = Polygon(ob.polygon, ob.holes)
        if poly.is_valid and not poly.is_empty:
            tris.append(_triangles(poly, rgba))
        lines.append(_line(list(ob.polygon), (*rgba[:3], 1.0), thickness=0.08, z=0.03))
        lines.extend(_line(list(h), (*rgba[:3], 1.0), thickness=0.08, z=0.03) for h in ob.holes)
    meta = {"version": str(m.version), "obstacles": str(len(m.obstacles))}
    return _scene(_entity("map", m.stamp_ns, lines=lines, triangles=tris, metadata=meta))


def frame_transform(p: Pose) -> Json:
    return {"timestamp": stamp(p.stamp_ns), "parent_frame_id": MAP_FRAME,
            "child_frame_id": p.robot_id, "translation": _vec(p.x, p.y),
            "rotation": _quat(p.theta)}


def pose_in_frame(p: Pose) -> Json:
    return {"timestamp": stamp(p.stamp_ns), "frame_id": MAP_FRAME,
            "pose": _pose(p.x, p.y, p.theta)}


def robot_bodies(poses: list[Pose]) -> Json:
    """Each robot's disc and heading in its own frame (they move with the robots' transforms)."""
    entities = []
    for k, p in enumerate(poses):
        d = 2.0 * p.radius if p.radius > 0 else 0.5
        cyl = {"pose": _pose(z=0.15), "size": _vec(d, d, 0.3), "bottom_scale": 1.0,
               "top_scale": 1.0, "color": _colour(ROBOT_COLOURS[k % len(ROBOT_COLOURS)])}
        arrow = {"pose": _pose(z=0.32), "shaft_length": 0.75 * d, "shaft_diameter": 0.08 * d,
                 "head_length": 0.3 * d, "head_diameter": 0.2 * d, "color": _colour(BLACK)}
        entities.append(_entity(p.robot_id, p.stamp_ns, p.robot_id, frame_locked=True,
                                cylinders=[cyl], arrows=[arrow],
                                texts=[_text(p.robot_id, 0, 0)]))
    return _scene(*entities)


def poses_in_frame(path: PathMsg) -> Json:
    pts = list(path.points)
    poses = []
    for k, (x, y) in enumerate(pts):
        nx, ny = pts[k + 1] if k + 1 < len(pts) else (x, y)
        px, py = pts[k - 1] if k > 0 else (x, y)
        heading = math.atan2(ny - y, nx - x) if (nx, ny) != (x, y) else math.atan2(y - py, x - px)
        poses.append(_pose(x, y, heading))
    return {"timestamp": stamp(path.stamp_ns), "frame_id": MAP_FRAME, "poses": poses}


def laser_scans(s: Scan) -> dict[str, Json]:
    """One LaserScan per sensor kind, in the map frame at the robot's pose.

    A beam without a return is drawn at the sensor's maximum range with
    intensity 0; a return has intensity 1.
    """
    out = {}
    for kind, angles, ranges, max_range in (
        ("ultrasonic", s.ultrasonic_angles, s.ultrasonic_ranges, s.ultrasonic_max_range),
        ("infrared", s.infrared_angles, s.infrared_ranges, s.infrared_max_range),
    ):
        if not angles:
            continue
        out[kind] = {
            "timestamp": stamp(s.stamp_ns), "frame_id": MAP_FRAME,
            "pose": _pose(s.x, s.y, s.theta, z=0.1),
            "start_angle": float(angles[0]), "end_angle": float(angles[-1]),
            "ranges": [float(r) if r is not None else float(max_range) for r in ranges],
            "intensities": [0.0 if r is None else 1.0 for r in ranges],
        }
    return out


def report_scene(r: ObstacleReport) -> Json:
    """An obstacle report's outline: orange for an object found, grey for one a robot
    reports gone (``clears``)."""
    meta = {"robot": r.robot_id, "points": str(r.points)}
    if r.clears:
        meta["clears"] = r.clears
    ent = _entity(f"{r.robot_id}-{r.seq}", r.stamp_ns,
                  lines=[_line(list(r.polygon), GREY if r.clears else ORANGE)], metadata=meta)
    return _scene(ent)


def movers_scene(m: MoversMsg) -> Json:
    """The moving objects one robot tracks: a disc each (the face seen) with an arrow
    of its velocity (its length the way covered in one second). An empty message
    empties the robot's entity."""
    cyls, arrows = [], []
    for t in m.movers:
        d = max(2.0 * t.radius, 0.2)
        cyls.append({"pose": _pose(t.x, t.y, z=0.25), "size": _vec(d, d, 0.5),
                     "bottom_scale": 1.0, "top_scale": 1.0, "color": _colour(RED)})
        speed = math.hypot(t.vx, t.vy)
        if speed > 1e-3:
            arrows.append({"pose": _pose(t.x, t.y, math.atan2(t.vy, t.vx), z=0.55),
                           "shaft_length": max(speed - 0.3, 0.05), "shaft_diameter": 0.1,
                           "head_length": 0.3, "head_diameter": 0.3, "color": _colour(RED)})
    ent = _entity(f"movers-{m.robot_id}", m.stamp_ns, cylinders=cyls, arrows=arrows,
                  metadata={"robot": m.robot_id, "tracks": str(len(m.movers))})
    return _scene(ent)


def mission_scene(m: Mission) -> Json:
    rgba = MISSION_COLOURS.get(m.state, (0.2, 0.3, 0.9, 0.9))
    x, y = m.goal
    sphere = {"pose": _pose(x, y, z=0.2), "size": _vec(0.8, 0.8, 0.8), "color": _colour(rgba)}
    text = _text(f"{m.id} {m.state}", x, y, z=0.9)
    return _scene(_entity(f"mission-{m.id}", m.stamp_ns, spheres=[sphere], texts=[text],
                          metadata={"robot": m.robot or "", "state": m.state}))


def event_log(e: Event) -> Json:
    text = f"{e.kind}" + (f": {e.reason}" if e.reason else "")
    if e.mission_id:
        text += f" (mission {e.mission_id})"
    return _log(e.stamp_ns, EVENT_LEVELS.get(e.kind, INFO), text, e.robot_id)


def mission_log(m: Mission) -> Json:
    level = ERROR if m.state == "failed" else INFO
    text = f"mission {m.id} ({m.robot or 'any robot'}): {m.state}"
    return _log(m.stamp_ns, level, text + (f" ({m.reason})" if m.reason else ""), "missions")


def request_log(r: MissionRequestLog) -> Json:
    if r.reply.ok and r.reply.mission is not None:
        m = r.reply.mission
        return _log(r.stamp_ns, INFO, f"mission {m.id} accepted: goal {list(m.goal)}, "
                    f"robot {m.robot or 'any'}", "missions")
    e = r.reply.error
    why = f"{e.code}: {e.message}" if e else "rejected"
    return _log(r.stamp_ns, WARNING, f"mission request rejected ({why})", "missions")


def replan_log(r: ReplanRequest) -> Json:
    return _log(r.stamp_ns, WARNING, f"replan requested: {r.reason}", r.robot_id)


def liveliness_log(a: Liveliness) -> Json:
    text = f"{a.robot_id or 'a token'} {'appeared' if a.alive else 'disappeared'}"
    return _log(a.stamp_ns, INFO if a.alive else WARNING, text, a.robot_id or "liveliness")


# -- the recorder's converter ------------------------------------------------------------


class FoxgloveViews:
    """The Foxglove views of each recorded message (keeps rate limits and robot bodies)."""

    def __init__(self, max_rate_hz: float = MAX_VIEW_RATE_HZ) -> None:
        self.min_gap_ns = int(1e9 / max_rate_hz) if max_rate_hz > 0 else 0
        self._last: dict[str, int] = {}
        self._bodies: dict[str, dict[str, Pose]] = {}  # by fleet, by robot

    def _due(self, key: str, stamp_ns: int) -> bool:
        last = self._last.get(key)
        if last is not None and 0 <= stamp_ns - last < self.min_gap_ns:
            return False
        self._last[key] = stamp_ns
        return True

    def views(self, key: str, msg: BaseModel) -> list[View]:
        """The views of ``msg`` received on ``key``; ``[]`` for none."""
        parts = key.split("/")
        if len(parts) < 3:
            return []
        base = "/foxglove/" + parts[1]
        log = base + "/log"
        if isinstance(msg, Pose):
            if not self._due(key, msg.stamp_ns):
                return []
            out = [View(base + "/tf", "foxglove.FrameTransform", frame_transform(msg)),
                   View(f"{base}/robots/{msg.robot_id}/pose", "foxglove.PoseInFrame",
                        pose_in_frame(msg))]
            bodies = self._bodies.setdefault(base, {})
            known = bodies.get(msg.robot_id)
            if known is None or known.radius != msg.radius:
                # one message with every robot: the latest one alone shows the whole fleet
                bodies[msg.robot_id] = msg
                out.append(View(base + "/robots", "foxglove.SceneUpdate",
                                robot_bodies(list(bodies.values()))))
            return out
        if isinstance(msg, Scan):
            if not self._due(key, msg.stamp_ns):
                return []
            return [View(f"{base}/robots/{msg.robot_id}/scan/{kind}", "foxglove.LaserScan", m)
                    for kind, m in laser_scans(msg).items()]
        if isinstance(msg, MapMsg):
            return [View(base + "/map", "foxglove.SceneUpdate", map_scene(msg))]
        if isinstance(msg, PathMsg):
            return [View(f"{base}/robots/{msg.robot_id}/path", "foxglove.PosesInFrame",
                         poses_in_frame(msg))]
        if isinstance(msg, Event):
            return [View(log, "foxglove.Log", event_log(msg))]
        if isinstance(msg, Mission):
            return [View(base + "/missions", "foxglove.SceneUpdate", mission_scene(msg)),
                    View(log, "foxglove.Log", mission_log(msg))]
        if isinstance(msg, MissionRequestLog):
            return [View(log, "foxglove.Log", request_log(msg))]
        if isinstance(msg, ObstacleReport):
            return [View(base + "/obstacles/reports", "foxglove.SceneUpdate", report_scene(msg))]
        if isinstance(msg, MoversMsg):
            return [View(f"{base}/robots/{msg.robot_id}/movers", "foxglove.SceneUpdate",
                         movers_scene(msg))]
        if isinstance(msg, ReplanRequest):
            return [View(log, "foxglove.Log", replan_log(msg))]
        if isinstance(msg, Liveliness):
            return [View(log, "foxglove.Log", liveliness_log(msg))]
        return []

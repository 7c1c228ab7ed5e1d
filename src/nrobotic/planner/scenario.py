"""Scenario files: the pydantic models of DESIGN.md's scenario format and their loader.

Units are metres. A scenario is validated completely when it is built: every
invalid file raises one :class:`~nrobotic.errors.ScenarioError` naming the
field (``obstacles[2].polygon``) and the reason.
"""

from __future__ import annotations

import difflib
import json
import math
import re
import types
import typing
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import numpy.typing as npt
import shapely
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    ValidationError,
    model_validator,
)
from shapely.geometry import Point, Polygon
from shapely.geometry.base import BaseGeometry

from nrobotic.errors import ScenarioError


def _number(value: Any) -> Any:
    """Refuse what pydantic would quietly turn into a number: booleans and strings."""
    if isinstance(value, bool | str):
        raise ValueError(f"must be a number, got {_kind(value)}")
    return value


#: A float given as a number in the file (not ``true``, not ``"5"``).
Num = Annotated[float, BeforeValidator(_number)]
Coord = Annotated[tuple[Num, Num], Field(description="x, y in metres")]

#: Segments per quarter circle used when a circle or a rounded corner becomes a polygon.
DEFAULT_QUAD_SEGS = 8


def circumscribed_radius(radius: float, quad_segs: int) -> float:
    """Radius whose ``quad_segs`` polygon contains the true circle of ``radius``.

    Shapely's buffer puts the polygon's vertices on the circle, so its edges cut
    inside; scaling by ``1/cos(pi / (4 quad_segs))`` moves every edge out to touch it.
    """
    return radius / math.cos(math.pi / (4 * quad_segs))


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class Circle(_Model):
    center: Coord
    radius: Num = Field(gt=0, description="metres")


class Obstacle(_Model):
    """A polygon (with optional holes) or a circle."""

    id: str | None = None
    polygon: list[Coord] | None = None
    holes: list[list[Coord]] | None = None
    circle: Circle | None = None

    @model_validator(mode="after")
    def _one_shape(self) -> Obstacle:
        if (self.polygon is None) == (self.circle is None):
            raise ValueError("give exactly one of 'polygon' or 'circle'")
        if self.holes is not None and self.polygon is None:
            raise ValueError("'holes' needs a 'polygon'")
        if self.polygon is not None:
            _check_polygon(self.polygon, self.holes or [])
        return self

    def geometry(self, quad_segs: int = DEFAULT_QUAD_SEGS) -> BaseGeometry:
        """The obstacle as a shapely polygon (a circle as its circumscribed polygon)."""
        if self.circle is not None:
            r = circumscribed_radius(self.circle.radius, quad_segs)
            return Point(self.circle.center).buffer(r, quad_segs=quad_segs)
        assert self.polygon is not None
        return Polygon(self.polygon, self.holes or [])


def _check_polygon(shell: list[Coord], holes: list[list[Coord]]) -> None:
    """Raise a :class:`_FieldError` (``polygon`` or ``holes[k]``) for a ring that is no area."""
    _check_ring("polygon", shell)
    for k, hole in enumerate(holes):
        _check_ring(f"holes[{k}]", hole)
    poly = Polygon(shell, holes)
    if not poly.is_valid:
        what, where = _geos_reason(poly)
        field = "holes" if holes else "polygon"
        raise _FieldError(field, f"{what}{where}")
    if poly.area <= 0:
        raise _FieldError("polygon", "degenerate: zero area")


def _check_ring(field: str, ring: list[Coord]) -> None:
    pts = np.asarray(ring, dtype=float).reshape(-1, 2)
    distinct = len(np.unique(pts, axis=0))
    if distinct < 3:
        raise _FieldError(field, f"degenerate: needs at least 3 distinct points, got {distinct}")
    centred = pts - pts.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    if sv[1] <= 1e-12 * sv[0]:
        raise _FieldError(field, "degenerate: all its points are collinear (zero area)")
    alone = Polygon(pts)
    if not alone.is_valid:
        what, where = _geos_reason(alone)
        raise _FieldError(field, f"{what}{where}")


_GEOS_REASONS = {
    "Self-intersection": "self-intersecting: two edges cross",
    "Ring Self-intersection": "self-intersecting: the boundary touches itself",
    "Hole lies outside shell": "a hole lies outside the polygon",
    "Nested holes": "a hole lies inside another hole",
    "Interior is disconnected": "the holes cut the polygon in pieces",
    "Too few points": "degenerate: too few distinct points",
}


def validity_reason(poly: Polygon) -> str:
    """GEOS's reason why ``poly`` is invalid (or "Valid Geometry"), without numpy's
    overflow warnings for huge coordinates."""
    with np.errstate(over="ignore", invalid="ignore"):
        return str(shapely.is_valid_reason(poly))


def _geos_reason(poly: Polygon) -> tuple[str, str]:
    """GEOS's validity reason as (what, " at [x, y]")."""
    reason = validity_reason(poly)
    m = re.fullmatch(r"(.*?)\s*\[([-+0-9.eE]+) ([-+0-9.eE]+)\]", reason)
    if m is None:
        return _GEOS_REASONS.get(reason, f"invalid polygon ({reason})"), ""
    what = _GEOS_REASONS.get(m.group(1), f"invalid polygon ({m.group(1)})")
    return what, f" at [{float(m.group(2)):g}, {float(m.group(3)):g}]"


class DynamicObstacle(Obstacle):
    """An object that moves along ``waypoints`` at ``speed`` (m/s), unknown until sensed."""

    waypoints: list[Coord] = Field(min_length=1)
    speed: Num = Field(ge=0, description="metres per second")
    loop: bool = False


class RobotSpec(_Model):
    id: str = Field(min_length=1, pattern=r"^[A-Za-z0-9_\-]+$")
    start: Coord
    theta: Num = Field(default=0.0, description="initial heading, radians")
    radius: Num = Field(default=0.0, ge=0, description="metres")
    max_speed: Num = Field(default=1.0, gt=0, description="metres per second")
    max_accel: Num = Field(default=2.0, gt=0, description="metres per second squared")


class MissionSpec(_Model):
    robot: str | None = None
    goal: Coord
    id: str | None = None
    priority: int = 0


class Scenario(_Model):
    name: str = "unnamed"
    note: str | None = None
    meta: dict[str, Any] | None = None
    bounds: tuple[Num, Num, Num, Num] = Field(description="xmin, ymin, xmax, ymax")
    robot_radius: Num = Field(default=0.0, ge=0, description="metres")
    obstacles: list[Obstacle] = Field(default_factory=list)
    hidden_obstacles: list[Obstacle] = Field(default_factory=list)
    dynamic_obstacles: list[DynamicObstacle] = Field(default_factory=list)
    start: Coord | None = None
    goal: Coord | None = None
    robots: list[RobotSpec] = Field(default_factory=list)
    missions: list[MissionSpec] = Field(default_factory=list)

    @model_validator(mode="after")
    def _consistent(self) -> Scenario:
        xmin, ymin, xmax, ymax = self.bounds
        if not (xmin < xmax and ymin < ymax):
            raise _FieldError(
                "bounds", f"need xmin < xmax and ymin < ymax, got {list(self.bounds)}"
            )
        if (self.start is None) != (self.goal is None):
            given, absent = ("goal", "start") if self.start is None else ("start", "goal")
            raise _FieldError(absent, f"required field is missing ({given} is given)")
        seen: dict[str, str] = {}
        for group in ("obstacles", "hidden_obstacles", "dynamic_obstacles"):
            for k, ob in enumerate(getattr(self, group)):
                if ob.id is None:
                    continue
                if ob.id in seen:
                    raise _FieldError(
                        f"{group}[{k}].id", f"duplicate id {ob.id!r} (also {seen[ob.id]})"
                    )
                seen[ob.id] = f"{group}[{k}]"
        robot_ids: dict[str, int] = {}
        for k, rob in enumerate(self.robots):
            if rob.id in robot_ids:
                raise _FieldError(f"robots[{k}].id", f"duplicate robot id {rob.id!r}")
            robot_ids[rob.id] = k
        mission_ids: set[str] = set()
        for k, mis in enumerate(self.missions):
            if (
                mis.robot is not None
                and mis.robot not in robot_ids
                and not (mis.robot == "r1" and not self.robots and self.start is not None)
            ):
                ids = ", ".join(robot_ids) or "none"
                raise _FieldError(
                    f"missions[{k}].robot", f"unknown robot {mis.robot!r} (robots: {ids})"
                )
            if mis.id is not None:
                if mis.id in mission_ids:
                    raise _FieldError(f"missions[{k}].id", f"duplicate mission id {mis.id!r}")
                mission_ids.add(mis.id)
        known = np.array([ob.geometry() for ob in self.obstacles], dtype=object)
        names = [
            f"obstacles[{k}]" + (f" ({ob.id})" if ob.id else "")
            for k, ob in enumerate(self.obstacles)
        ]
        for field, point, radius in self._points():
            _check_point(field, point, self.bounds, known, names, radius)
        return self

    def _points(self) -> list[tuple[str, tuple[float, float], float]]:
        pts: list[tuple[str, tuple[float, float], float]] = []
        if self.start is not None and self.goal is not None:
            pts += [
                ("start", self.start, self.robot_radius),
                ("goal", self.goal, self.robot_radius),
            ]
        radius = {r.id: r.radius for r in self.robots}
        for k, rob in enumerate(self.robots):
            pts.append((f"robots[{k}].start", rob.start, rob.radius))
        for k, mis in enumerate(self.missions):
            r = radius.get(mis.robot or "", max(radius.values(), default=self.robot_radius))
            pts.append((f"missions[{k}].goal", mis.goal, r))
        return pts

    # -- derived views ---------------------------------------------------------------

    def fleet(self) -> list[RobotSpec]:
        """The robots; the start/goal shorthand means one robot ``r1``."""
        if self.robots:
            return list(self.robots)
        if self.start is None:
            return []
        return [RobotSpec(id="r1", start=self.start, radius=self.robot_radius, max_speed=2.0)]

    def mission_list(self) -> list[MissionSpec]:
        if self.missions:
            return list(self.missions)
        if self.goal is None or self.robots:
            return []
        return [MissionSpec(robot="r1", goal=self.goal)]

    def problem(self) -> tuple[tuple[float, float], tuple[float, float], float]:
        """The single planning problem (start, goal, radius) of ``nrobotic plan``."""
        if self.start is not None and self.goal is not None:
            return self.start, self.goal, self.robot_radius
        fleet, missions = self.fleet(), self.mission_list()
        if not fleet or not missions:
            raise ScenarioError(self.name, "start", "the scenario has no start/goal and no mission")
        mis = missions[0]
        rob = next((r for r in fleet if r.id == mis.robot), fleet[0])
        return rob.start, mis.goal, rob.radius


class _FieldError(ValueError):
    """Raised inside validators to name a field other than the model itself."""

    def __init__(self, field: str, reason: str) -> None:
        self.field = field
        self.reason = reason
        super().__init__(f"{field}: {reason}")


def _check_point(
    field: str,
    point: tuple[float, float],
    bounds: tuple[float, float, float, float],
    obstacles: npt.NDArray[np.object_],
    names: list[str],
    radius: float,
) -> None:
    """Raise when ``point`` is outside the bounds, inside an obstacle or nearer than ``radius``."""
    x, y = point
    xmin, ymin, xmax, ymax = bounds
    if not (xmin <= x <= xmax and ymin <= y <= ymax):
        raise _FieldError(field, f"{[x, y]} is outside the bounds {list(bounds)}")
    if len(obstacles) == 0:
        return
    inside = np.flatnonzero(shapely.contains_xy(obstacles, x, y))
    if len(inside):
        raise _FieldError(field, f"{[x, y]} is inside the obstacle {names[inside[0]]}")
    if radius > 0:
        dist = np.asarray(shapely.distance(obstacles, Point(x, y)), dtype=float)
        near = np.flatnonzero(dist < radius - 1e-9)
        if len(near):
            k = near[np.argmin(dist[near])]
            raise _FieldError(
                field,
                f"{[x, y]} is {dist[k]:.6g} m from the obstacle {names[k]},"
                f" closer than the robot radius {radius:g} m",
            )


def _name(part: str) -> str:
    """A field name as a message shows it: JSON-quoted unless it is a plain word."""
    return part if re.fullmatch(r"\w+", part, re.ASCII) else json.dumps(part)


def _loc(loc: tuple[int | str, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif not out:
            out = _name(str(part))
        else:
            out += f".{_name(str(part))}"
    return out or "scenario"


def _kind(value: Any) -> str:
    """A value as an error message shows it."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"the boolean {str(value).lower()}"
    if isinstance(value, str):
        return f"the string {value!r}"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, dict):
        return "an object"
    if isinstance(value, list | tuple):
        return f"a list of {len(value)}"
    return type(value).__name__


#: Fields whose value is a point, with the number of list levels above the point.
_POINT_DEPTH = {"start": 0, "goal": 0, "center": 0, "polygon": 1, "waypoints": 1, "holes": 2}
_AXES = ("x", "y")
_BOUNDS = ("xmin", "ymin", "xmax", "ymax")


def _split_component(loc: tuple[int | str, ...]) -> tuple[tuple[int | str, ...], str]:
    """Cut a trailing number index off a point or the bounds: ``(loc of the value, "x ")``."""
    if len(loc) < 2 or not isinstance(loc[-1], int):
        return loc, ""
    last = max(k for k, part in enumerate(loc) if isinstance(part, str))
    key, ints = loc[last], len(loc) - last - 1
    if key == "bounds" and ints == 1 and 0 <= loc[-1] < 4:
        return loc[:-1], f"{_BOUNDS[loc[-1]]} "
    if _POINT_DEPTH.get(str(key), -1) + 1 == ints and 0 <= loc[-1] < 2:
        return loc[:-1], f"{_AXES[loc[-1]]} "
    return loc, ""


def _shape_of(loc: tuple[int | str, ...]) -> str:
    """The number list a tuple field expects, for messages."""
    return "[xmin, ymin, xmax, ymax]" if loc and loc[-1] == "bounds" else "[x, y]"


def _model_at(loc: tuple[int | str, ...]) -> type[BaseModel] | None:
    """The model class that holds the value at ``loc`` (for listing its fields)."""
    model: type[BaseModel] = Scenario
    for part in loc:
        if isinstance(part, int):
            continue
        info = model.model_fields.get(part)
        if info is None:
            return None
        found = _inner_model(info.annotation)
        if found is None:
            return None
        model = found
    return model


def _inner_model(tp: Any) -> type[BaseModel] | None:
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return tp
    origin = typing.get_origin(tp)
    if origin in (list, typing.Union, types.UnionType):
        for arg in typing.get_args(tp):
            found = _inner_model(arg)
            if found is not None:
                return found
    return None


def _reason(kind: str, loc: tuple[int | str, ...], first: Any) -> str:
    """A short, plain reason for one pydantic error."""
    value = first.get("input")
    ctx: dict[str, Any] = first.get("ctx") or {}
    got = _kind(value)
    if kind == "extra_forbidden":
        model = _model_at(loc[:-1])
        if model is None:
            return "unknown field"
        names = list(model.model_fields)
        close = difflib.get_close_matches(str(loc[-1]), names, n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        return f"unknown field ({hint}known: {', '.join(names)})"
    if kind == "missing":
        return "required field is missing"
    if kind == "finite_number":
        return f"must be a finite number, got {got}"
    if kind in ("float_parsing", "float_type"):
        return f"must be a number, got {got}"
    if kind in ("int_parsing", "int_type", "int_from_float"):
        return f"must be an integer, got {got}"
    if kind in ("bool_parsing", "bool_type"):
        return f"must be true or false, got {got}"
    if kind in ("string_type", "string_sub_type"):
        return f"must be a string, got {got}"
    if kind == "string_too_short":
        return "must not be empty"
    if kind == "string_pattern_mismatch":
        return f"may hold only letters, digits, '_' and '-', got {got}"
    if kind == "greater_than":
        limit = ctx.get("gt")
        what = "positive" if limit == 0 else f"greater than {limit}"
        return f"must be {what}, got {got}"
    if kind == "greater_than_equal":
        limit = ctx.get("ge")
        what = "not be negative" if limit == 0 else f"be at least {limit}"
        return f"must {what}, got {got}"
    if kind in ("list_type", "too_short") and "min_length" in ctx and isinstance(value, list):
        return f"needs at least {ctx['min_length']} item(s), got {len(value)}"
    if kind == "list_type":
        return f"must be a list, got {got}"
    if kind == "tuple_type":
        return f"must be a list {_shape_of(loc)}, got {got}"
    if kind in ("model_type", "model_attributes_type", "dict_type"):
        return f"must be an object, got {got}"
    msg = str(first["msg"])
    if msg.startswith("Value error, "):
        return msg[len("Value error, ") :]
    if value is not None and not isinstance(value, dict | list):
        return f"{msg}, got {got}"
    return msg


def _from_validation_error(source: str, err: ValidationError) -> ScenarioError:
    """The first error pydantic found, as one :class:`ScenarioError` naming the field."""
    first = err.errors(include_url=False)[0]
    ctx = first.get("ctx") or {}
    inner = ctx.get("error")
    loc = tuple(p for p in first["loc"] if not (isinstance(p, str) and p.startswith("function-")))
    if isinstance(inner, _FieldError):
        field = inner.field if not loc else f"{_loc(loc)}.{inner.field}"
        return ScenarioError(source, field, inner.reason)
    kind = str(first["type"])
    if kind == "missing" and loc and isinstance(loc[-1], int):
        # a number list ([x, y] or the bounds) that is too short
        value_loc, given = loc[:-1], loc[-1]
        need = 4 if value_loc and value_loc[-1] == "bounds" else 2
        return ScenarioError(
            source, _loc(value_loc), f"needs {need} numbers {_shape_of(value_loc)}, got {given}"
        )
    if kind == "too_long":
        return ScenarioError(
            source,
            _loc(loc),
            f"needs {ctx.get('max_length')} numbers {_shape_of(loc)},"
            f" got {ctx.get('actual_length')}",
        )
    value_loc, component = _split_component(loc)
    return ScenarioError(source, _loc(value_loc), _one_line(component + _reason(kind, loc, first)))


def _one_line(text: str) -> str:
    return " ".join(text.split())


def parse_scenario(data: Any, source: str = "") -> Scenario:
    """Validate a decoded scenario document; raises :class:`ScenarioError`."""
    if not isinstance(data, dict):
        raise ScenarioError(source, "scenario", f"must be an object of fields, got {_kind(data)}")
    try:
        return Scenario.model_validate(data)
    except ValidationError as err:
        raise _from_validation_error(source, err) from None
    except RecursionError:  # a document nested thousands deep, or one that contains itself
        raise ScenarioError(source, "scenario", "nested too deeply") from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file (JSON, or YAML by its extension)."""
    p = Path(path)
    source = str(p)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as err:
        raise ScenarioError(source, "file", f"cannot read it ({err.strerror or err})") from None
    except UnicodeDecodeError:
        raise ScenarioError(source, "file", "not UTF-8 text") from None
    if not text.strip():
        raise ScenarioError(source, "file", "the file is empty")
    try:
        data = _decode(text, p, source)
    except RecursionError:
        raise ScenarioError(source, "file", "nested too deeply") from None
    if isinstance(data, dict) and "name" not in data:
        data = {"name": p.stem, **data}
    return parse_scenario(data, source)


def _decode(text: str, p: Path, source: str) -> Any:
    """The document in a scenario file's text: YAML by its extension, else JSON."""
    if p.suffix.lower() in (".yaml", ".yml"):
        import yaml

        try:
            return yaml.safe_load(text)
        except yaml.YAMLError as err:
            mark = getattr(err, "problem_mark", None)
            problem = getattr(err, "problem", None) or str(err)
            where = f" at line {mark.line + 1} column {mark.column + 1}" if mark else ""
            raise ScenarioError(
                source, "file", _one_line(f"not valid YAML ({problem}{where})")
            ) from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as err:
        raise ScenarioError(
            source,
            "file",
            f"not valid JSON ({err.msg} at line {err.lineno} column {err.colno})",
        ) from None

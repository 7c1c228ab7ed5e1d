"""A holonomic robot with speed and acceleration limits, and a path follower for it.

The robot integrates exactly under piecewise-constant acceleration: each tick
its velocity moves towards the command by at most ``max_accel · dt`` (a vector
limit, so turning costs acceleration too) and its position advances by the
mean of the old and new velocities. Braking from ``v`` at ``a`` therefore covers
:func:`stopping_distance` ``v² / (2a)`` (to within one tick when ``v`` is not a
multiple of ``a · dt``).

:class:`PathFollower` aims at a carrot ``lookahead_m`` ahead on the current
segment, never past the segment's end, so the robot does not cut corners (a
planner's path may graze an obstacle at a vertex). It slows down before each
vertex to a speed at which the turn overshoots by about ``corner_tolerance_m``
at most, and to zero at the goal, with a speed profile that accounts for the
tick length so the robot stops on the goal instead of passing it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field

from nrobotic.planner.scenario import RobotSpec

Array = npt.NDArray[np.float64]


def stopping_distance(v: float, a_max: float) -> float:
    """Distance (metres) to stop from speed ``v`` (m/s) braking at ``a_max`` (m/s²)."""
    return v * v / (2.0 * a_max)


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@dataclass
class HolonomicRobot:
    """Pose (``x``, ``y`` metres, ``theta`` radians), velocity (m/s) and limits.

    ``max_speed`` m/s, ``max_accel`` m/s², ``max_yaw_rate`` rad/s (the heading
    turns towards the direction of motion; it does not constrain the motion).
    """

    x: float
    y: float
    theta: float = 0.0
    vx: float = 0.0
    vy: float = 0.0
    max_speed: float = 1.0
    max_accel: float = 2.0
    max_yaw_rate: float = 3.0

    @classmethod
    def from_spec(cls, spec: RobotSpec) -> HolonomicRobot:
        return cls(
            spec.start[0],
            spec.start[1],
            spec.theta,
            max_speed=spec.max_speed,
            max_accel=spec.max_accel,
        )

    @property
    def position(self) -> Array:
        return np.array([self.x, self.y])

    @property
    def velocity(self) -> Array:
        return np.array([self.vx, self.vy])

    @property
    def speed(self) -> float:
        return float(math.hypot(self.vx, self.vy))

    @property
    def pose(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.theta)

    def step(self, dt: float, v_cmd: Sequence[float] | Array) -> None:
        """Advance ``dt`` seconds towards the commanded velocity ``v_cmd`` (m/s)."""
        self.step_xy(dt, float(v_cmd[0]), float(v_cmd[1]))

    def step_xy(self, dt: float, cx: float, cy: float) -> None:
        """:meth:`step` with the command as two floats (no arrays: the path rollout
        steps a copy of the robot tens of times a tick)."""
        n = math.hypot(cx, cy)
        if n > self.max_speed:
            cx, cy = cx * (self.max_speed / n), cy * (self.max_speed / n)
        ox, oy = self.vx, self.vy
        dx, dy = cx - ox, cy - oy
        n = math.hypot(dx, dy)
        limit = self.max_accel * dt
        if n > limit:
            dx, dy = dx * (limit / n), dy * (limit / n)
        nx, ny = ox + dx, oy + dy
        self.x += (ox + nx) / 2.0 * dt
        self.y += (oy + ny) / 2.0 * dt
        self.vx, self.vy = nx, ny
        if math.hypot(nx, ny) > 1e-6:
            turn = _wrap(math.atan2(ny, nx) - self.theta)
            limit = self.max_yaw_rate * dt
            self.theta = _wrap(self.theta + max(-limit, min(limit, turn)))


class FollowerOptions(BaseModel):
    """How :class:`PathFollower` tracks a path."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    lookahead_m: float = Field(default=0.5, gt=0, description="carrot distance ahead, metres")
    corner_tolerance_m: float = Field(
        default=0.05, gt=0, description="allowed overshoot at a vertex, metres"
    )
    goal_tolerance_m: float = Field(default=0.02, gt=0, description="arrived within, metres")
    stop_speed: float = Field(default=1e-3, gt=0, description="below this it is stopped, m/s")
    accel_fraction: float = Field(
        default=0.9, gt=0, le=1, description="share of max_accel the speed profile plans with"
    )


def _reach_speed(v0: float, d: float, v_end: float, a: float, dt: float) -> float:
    """Largest speed for the next tick from which ``v_end`` is still reachable within ``d``.

    Solves ``(v0 + v) dt / 2 + (v² - v_end²) / (2a) <= d`` for ``v >= 0``; when no
    such speed exists, the speed that lands on ``d`` this tick (at least ``v_end``).
    """
    c = v0 * dt / 2.0 - d - v_end * v_end / (2.0 * a)
    disc = dt * dt / 4.0 - 2.0 * c / a
    if disc >= 0:
        v = a * (-dt / 2.0 + math.sqrt(disc))
        if v >= 0:
            return v
    return max(v_end, 2.0 * d / dt - v0)


class PathFollower:
    """Velocity commands that drive a :class:`HolonomicRobot` along ``path`` to its end."""

    def __init__(self, path: npt.ArrayLike, options: FollowerOptions | None = None) -> None:
        self.options = options or FollowerOptions()
        self.set_path(path)

    def set_path(self, path: npt.ArrayLike) -> None:
        """Follow ``path`` (``(n, 2)`` metres) from its first segment; ends any braking."""
        pts = np.asarray(path, dtype=float).reshape(-1, 2)
        if len(pts) == 0:
            raise ValueError("a path needs at least one point")
        keep = np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-12])
        pts = pts[keep]
        if len(pts) == 1:
            pts = np.vstack([pts, pts])
        self.path = pts
        seg = np.diff(pts, axis=0)
        self.lengths = np.linalg.norm(seg, axis=1)
        self.units = seg / np.maximum(self.lengths, 1e-300)[:, None]
        self.cumulative = np.concatenate([[0.0], np.cumsum(self.lengths)])
        # 2 sin(phi / 2) at each vertex (phi the turn angle): the share of the speed
        # that a turn there must change; infinite at the goal, where the robot stops.
        cos_phi = np.clip(np.sum(self.units[:-1] * self.units[1:], axis=1), -1.0, 1.0)
        chord = np.sqrt(2.0 * (1.0 - cos_phi))
        self._turn = np.concatenate([[0.0], chord, [np.inf]])
        # the same as plain floats, for the per-tick command
        self._xy: list[tuple[float, float]] = [(float(x), float(y)) for x, y in pts]
        self._u: list[tuple[float, float]] = [(float(x), float(y)) for x, y in self.units]
        self._len: list[float] = self.lengths.tolist()
        self._cum: list[float] = self.cumulative.tolist()
        #: Index of the segment being followed: ``path[segment] -> path[segment + 1]``.
        self.segment = 0
        self.braking = False
        self._corner_cache: tuple[float, list[float]] | None = None

    def rejoin(self, x: float, y: float) -> None:
        """Follow on from the segment nearest (x, y), before or after the one followed
        so far (a robot pushed back along its path, behind a vertex it had turned at,
        would otherwise head for the stretch after that vertex and cut the corner)."""
        best = math.inf
        for k, ((ax, ay), (ux, uy), seg_len) in enumerate(
            zip(self._xy, self._u, self._len, strict=False)
        ):
            along = min(max((x - ax) * ux + (y - ay) * uy, 0.0), seg_len)
            gap = math.hypot(ax + ux * along - x, ay + uy * along - y)
            if gap < best - 1e-12:
                best, self.segment = gap, k

    @property
    def goal(self) -> Array:
        return np.asarray(self.path[-1], dtype=float)

    def stop(self) -> None:
        """Brake at the robot's full deceleration from now on (commands are zero)."""
        self.braking = True

    def done(self, robot: HolonomicRobot) -> bool:
        """At the goal (within tolerance) and stopped."""
        g = self.path[-1]
        near = math.hypot(robot.x - g[0], robot.y - g[1]) <= self.options.goal_tolerance_m
        return near and robot.speed <= self.options.stop_speed

    def remaining(self, robot: HolonomicRobot) -> Array:
        """The path still to drive: the robot's position, then the vertices ahead ``(n, 2)``."""
        return np.vstack([robot.position, self.path[self.segment + 1 :]])

    def _corners(self, a: float) -> list[float]:
        """Speed limit (m/s) at every vertex for a planning deceleration ``a`` (m/s²)."""
        cached = self._corner_cache
        if cached is None or cached[0] != a:
            tol = self.options.corner_tolerance_m
            with np.errstate(divide="ignore"):
                limits = np.sqrt(2.0 * a * tol) / self._turn
            cached = (a, [float(v) for v in limits])
            self._corner_cache = cached
        return cached[1]

    def command(self, robot: HolonomicRobot, dt: float) -> Array:
        """The velocity (m/s, world frame) to command for the next ``dt`` seconds."""
        return np.array(self.command_xy(robot, dt))

    def command_xy(self, robot: HolonomicRobot, dt: float) -> tuple[float, float]:
        """:meth:`command` as two floats."""
        if self.braking or self.done(robot):
            return 0.0, 0.0
        px, py = robot.x, robot.y
        opts = self.options
        pts, units, lengths = self._xy, self._u, self._len
        last = len(lengths) - 1
        v0 = math.hypot(robot.vx, robot.vy)
        switch = max(opts.corner_tolerance_m, v0 * dt)
        while self.segment < last:
            k = self.segment
            (ax, ay), (ux, uy) = pts[k], units[k]
            t = ((px - ax) * ux + (py - ay) * uy) / lengths[k]
            nx, ny = pts[k + 1]
            if t < 1.0 and math.hypot(nx - px, ny - py) > switch:
                break
            self.segment += 1
        k = self.segment
        (ax, ay), (ux, uy), seg_len = pts[k], units[k], lengths[k]
        along = min(max((px - ax) * ux + (py - ay) * uy, 0.0), seg_len)
        reach = min(along + opts.lookahead_m, seg_len)
        hx, hy = ax + ux * reach - px, ay + uy * reach - py
        norm = math.hypot(hx, hy)
        if norm < 1e-9:
            if k == last:
                return 0.0, 0.0
            hx, hy, norm = ux, uy, 1.0
        # the vertices ahead: distances from the robot and speed limits
        nx, ny = pts[k + 1]
        first = math.hypot(nx - px, ny - py)
        cum = self._cum
        a_plan = opts.accel_fraction * robot.max_accel
        limits = self._corners(a_plan)
        # no more than the robot can reach this tick, so the acceleration it has
        # goes to turning onto the path rather than to speeding up across it
        speed = min(robot.max_speed, v0 + a_plan * dt)
        horizon = stopping_distance(robot.max_speed, a_plan) + robot.max_speed * dt
        for j in range(k + 1, len(pts)):
            d = first + (cum[j] - cum[k + 1])
            if d > horizon:
                break  # a vertex farther than a full-speed stop cannot limit the speed
            v_end = limits[j]
            if v_end < speed:
                speed = min(speed, _reach_speed(v0, d, v_end, a_plan, dt))
        speed = max(speed, 0.0)
        return hx / norm * speed, hy / norm * speed

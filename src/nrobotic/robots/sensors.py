"""Simulated range sensors: an ultrasonic ring and a front infrared array.

Both ray-cast against a :class:`~nrobotic.robots.groundtruth.Scene` (polygon
edges and exact circles at one instant). :func:`cast_rays` tests every ray
against every edge in one numpy expression (rays × edges) and against every
circle analytically.

Conventions (metres, radians, world frame unless said otherwise):

* A sensor sits on the robot's rim at ``mount_radius`` from its centre, at
  bearing ``b`` from the heading, and looks radially outwards along ``b``. So a
  range measured from the sensor plus ``mount_radius`` is the range from the
  robot's centre along the same bearing (:attr:`Scan.ranges_from_center`, what a
  ``foxglove.LaserScan`` in the robot's frame wants).
* ``ranges`` holds ``inf`` where a sensor got no return within its maximum
  range. A real return nearer than the minimum range reads as the minimum range
  (the sensor is saturated: something is at most that close).
* Noise is Gaussian with a standard deviation proportional to the true range
  (``noise_frac``); noisy readings are clipped to ``[min_range, max_range]``.
* An ultrasonic cone of half-angle ``h`` is several rays; it reports the
  nearest of them. Its hit point is taken on the cone's central direction at the
  measured range; the true echo lies somewhere on the arc of ±``h`` at that
  range, so :class:`Hits` keeps ``half_angle`` for consumers.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field

from nrobotic.robots.groundtruth import Scene

Array = npt.NDArray[np.float64]

#: Tolerance on the segment parameter so a ray through a shared vertex hits one of its edges.
_EDGE_EPS = 1e-12


def cast_rays(origins: Array, directions: Array, scene: Scene) -> Array:
    """Distance along each ray to the first edge or circle it meets (``inf`` if none).

    ``origins`` and ``directions`` are ``(R, 2)``; directions must be unit
    vectors. A ray starting inside a circle returns 0.
    """
    return cast_rays_each(origins, directions, [scene])[0]


def cast_rays_each(origins: Array, directions: Array, scenes: Sequence[Scene]) -> list[Array]:
    """:func:`cast_rays` against each of ``scenes`` (one pass over all of them)."""
    o = np.asarray(origins, dtype=float).reshape(-1, 2)
    d = np.asarray(directions, dtype=float).reshape(-1, 2)
    best = [np.full(len(o), np.inf) for _ in scenes]
    starts = [sc.starts for sc in scenes]
    if sum(len(x) for x in starts):
        p = np.vstack(starts)
        e = np.vstack([sc.deltas for sc in scenes])
        ox, oy = o[:, 0:1], o[:, 1:2]
        dx, dy = d[:, 0:1], d[:, 1:2]
        wx = p[None, :, 0] - ox  # (R, E): edge start relative to the ray origin
        wy = p[None, :, 1] - oy
        ex, ey = e[None, :, 0], e[None, :, 1]
        denom = dx * ey - dy * ex  # cross(d, e)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (wx * ey - wy * ex) / denom  # distance along the ray
            u = (wx * dy - wy * dx) / denom  # parameter along the edge
        hit = (s >= 0) & (u >= -_EDGE_EPS) & (u <= 1 + _EDGE_EPS)
        _split_min(np.where(hit, s, np.inf), [len(x) for x in starts], best)
    circles = [sc.circles for sc in scenes]
    if sum(len(x) for x in circles):
        c = np.vstack(circles)
        ocx = o[:, 0:1] - c[None, :, 0]
        ocy = o[:, 1:2] - c[None, :, 1]
        b = d[:, 0:1] * ocx + d[:, 1:2] * ocy
        q = ocx * ocx + ocy * ocy - c[None, :, 2] ** 2
        disc = b * b - q
        with np.errstate(invalid="ignore"):
            near = -b - np.sqrt(disc)
        s_c = np.where(q <= 0, 0.0, np.where((disc >= 0) & (near >= 0), near, np.inf))
        _split_min(s_c, [len(x) for x in circles], best)
    return best


def _split_min(values: Array, counts: list[int], best: list[Array]) -> None:
    """Lower each ``best[i]`` ``(S,)`` to the row minimum of its ``counts[i]`` columns of
    ``values`` ``(S, sum(counts))``."""
    start = 0
    for i, n in enumerate(counts):
        if n:
            best[i] = np.minimum(best[i], values[:, start:start + n].min(axis=1))
        start += n


def cast_cones(origins: Array, axes: Array, half_angle: float, scene: Scene) -> Array:
    """Distance from each cone's apex to the nearest point of an edge or circle
    within the cone (``inf`` if none): an echo comes back from whatever the cone's
    sound reaches first, anywhere across it.

    ``origins`` and ``axes`` are ``(S, 2)``, the axes unit vectors; ``half_angle``
    in radians. The nearest point of a segment within a cone is one of its ends,
    where it crosses one of the cone's two edges, or the foot of the perpendicular
    from the apex; of a disc, see :func:`nearest_on_discs`. An apex inside a circle
    gives 0.
    """
    return cast_cones_each(origins, axes, half_angle, [scene])[0]


def cast_cones_each(
    origins: Array, axes: Array, half_angle: float, scenes: Sequence[Scene]
) -> list[Array]:
    """:func:`cast_cones` against each of ``scenes`` (one pass over all of them)."""
    o = np.asarray(origins, dtype=float).reshape(-1, 2)
    a = np.asarray(axes, dtype=float).reshape(-1, 2)
    cos_h, sin_h = math.cos(half_angle), math.sin(half_angle)
    best = [np.full(len(o), np.inf) for _ in scenes]

    def within(vx: Array, vy: Array) -> Array:
        """Points relative to the apex (S, N) inside the cone."""
        along = vx * a[:, 0:1] + vy * a[:, 1:2]
        return np.asarray(along >= np.hypot(vx, vy) * cos_h - 1e-12)

    starts = [sc.starts for sc in scenes]
    if sum(len(x) for x in starts):
        # the cone's two edges, as unit directions (S, 2)
        sides = [np.column_stack([cos_h * a[:, 0] - s * a[:, 1], s * a[:, 0] + cos_h * a[:, 1]])
                 for s in (sin_h, -sin_h)]
        p0 = np.vstack(starts)[None, :, :] - o[:, None, :]  # (S, E, 2)
        e = np.vstack([sc.deltas for sc in scenes])[None, :, :]
        p1 = p0 + e
        cand = []
        for q in (p0, p1):
            d = np.hypot(q[..., 0], q[..., 1])
            cand.append(np.where(within(q[..., 0], q[..., 1]), d, np.inf))
        ee = np.einsum("sek,sek->se", e, e)
        with np.errstate(divide="ignore", invalid="ignore"):
            u = -np.einsum("sek,sek->se", p0, e) / ee
        foot = p0 + np.clip(np.nan_to_num(u), 0.0, 1.0)[..., None] * e
        on = (u >= 0) & (u <= 1) & within(foot[..., 0], foot[..., 1])
        cand.append(np.where(on, np.hypot(foot[..., 0], foot[..., 1]), np.inf))
        for b in sides:
            bx, by = b[:, 0:1], b[:, 1:2]
            denom = bx * e[..., 1] - by * e[..., 0]
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (p0[..., 0] * e[..., 1] - p0[..., 1] * e[..., 0]) / denom
                w = (p0[..., 0] * by - p0[..., 1] * bx) / denom
            hit = (t >= 0) & (w >= -_EDGE_EPS) & (w <= 1 + _EDGE_EPS)
            cand.append(np.where(hit, t, np.inf))
        _split_min(np.min(np.stack(cand), axis=0), [len(x) for x in starts], best)
    circles = [sc.circles for sc in scenes]
    if sum(len(x) for x in circles):
        c = np.vstack(circles)
        rel = c[:, None, :2] - o[None, :, :]  # (C, S, 2)
        near = nearest_on_discs(rel, c[:, 2:3], a, half_angle)
        _split_min(near.T, [len(x) for x in circles], best)
    return best


def nearest_on_discs(
    rel: Array, radii: Array | float, axes: Array, half_angle: Array | float
) -> Array:
    """Distance from the apex of each of ``S`` cones to the nearest point of a disc
    within the cone: ``inf`` where the disc misses the cone, 0 from inside it.

    ``rel`` is ``(..., S, 2)``, disc centres relative to each cone's apex; ``radii``
    broadcasts against ``rel[..., 0]``; ``axes`` ``(S, 2)`` unit vectors;
    ``half_angle`` radians, one or ``(S,)``. The nearest point is the one towards the
    centre when that lies within the cone, else where the disc meets one of the
    cone's edges.
    """
    vx, vy = rel[..., 0], rel[..., 1]
    dist2 = vx * vx + vy * vy
    dist = np.sqrt(dist2)
    r = np.asarray(radii, dtype=float)
    r2 = r * r
    cos_h, sin_h = np.cos(half_angle), np.sin(half_angle)
    ax, ay = axes[:, 0], axes[:, 1]
    inside = vx * ax + vy * ay >= dist * cos_h - 1e-12
    out = np.where(inside, np.maximum(dist - r, 0.0), np.inf)
    for sign in (-1.0, 1.0):
        s = sign * sin_h
        t = vx * (cos_h * ax - s * ay) + vy * (s * ax + cos_h * ay)  # along the edge
        perp2 = np.maximum(dist2 - t * t, 0.0)
        half = np.sqrt(np.maximum(r2 - perp2, 0.0))
        hit = (perp2 < r2) & (t + half > 0)
        out = np.minimum(out, np.where(hit, np.maximum(t - half, 0.0), np.inf))
    return np.asarray(out, dtype=float)


class _SensorOptions(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    min_range_m: float = Field(gt=0, description="nearest range the sensor reads, metres")
    max_range_m: float = Field(gt=0, description="farthest range the sensor reads, metres")
    range_scale: float = Field(
        default=1.0,
        gt=0,
        description="factor on min_range_m and max_range_m (for maps drawn at a larger scale)",
    )
    noise_frac: float = Field(
        ge=0, description="standard deviation of the range noise as a fraction of the range"
    )

    @property
    def min_range(self) -> float:
        """Effective minimum range, metres."""
        return self.min_range_m * self.range_scale

    @property
    def max_range(self) -> float:
        """Effective maximum range, metres."""
        return self.max_range_m * self.range_scale


class UltrasonicOptions(_SensorOptions):
    """A ring of wide-cone range-only sonars evenly spaced around the robot."""

    count: int = Field(default=12, ge=1, description="sensors, evenly spaced over 360°")
    cone_deg: float = Field(
        default=30.0, ge=0, lt=180, description="full opening angle of each cone, degrees"
    )
    exact_cone: bool = Field(
        default=True, description="read the nearest point anywhere in the cone (false: the "
        "nearest that one of rays_per_cone rays meets)",
    )
    rays_per_cone: int = Field(default=7, ge=1, description="rays sampling each cone when "
                               "not exact_cone")
    min_range_m: float = Field(default=0.05, gt=0, description="nearest range read, metres")
    max_range_m: float = Field(default=5.0, gt=0, description="farthest range read, metres")
    noise_frac: float = Field(default=0.02, ge=0, description="noise sigma / range (1)")


class InfraredOptions(_SensorOptions):
    """Narrow-beam infrared range finders spread over the front of the robot."""

    count: int = Field(default=5, ge=1, description="sensors over the front sector")
    fov_deg: float = Field(
        default=120.0, ge=0, le=360, description="front sector they span (±fov/2), degrees"
    )
    min_range_m: float = Field(default=0.03, gt=0, description="nearest range read, metres")
    max_range_m: float = Field(default=2.5, gt=0, description="farthest range read, metres")
    noise_frac: float = Field(default=0.005, ge=0, description="noise sigma / range (1)")


@dataclass(frozen=True)
class Scan:
    """One reading of every sensor of one kind, at one pose.

    ``bearings`` (radians, from the heading, evenly spaced) and ``ranges``
    (metres from each sensor's mount point, ``inf`` = no return) are ``(S,)``;
    ``origins`` and ``directions`` ``(S, 2)`` are the mount points and the
    central unit directions in the world frame.
    """

    sensor: str
    bearings: Array
    ranges: Array
    origins: Array
    directions: Array
    half_angle: float
    noise_frac: float
    min_range: float
    max_range: float
    mount_radius: float

    @property
    def ranges_from_center(self) -> Array:
        """Ranges from the robot's centre along each bearing, metres (``inf`` kept)."""
        return np.asarray(self.ranges + self.mount_radius, dtype=float)

    def points(self) -> Array:
        """World hit points ``(K, 2)`` of the sensors that got a return, in sensor order."""
        ok = np.isfinite(self.ranges)
        return np.asarray(self.origins[ok] + self.directions[ok] * self.ranges[ok, None])

    def hits(self) -> Hits:
        """The returns of this scan as world points."""
        ok = np.isfinite(self.ranges)
        r = self.ranges[ok]
        return Hits(
            points=self.points(),
            ranges=r,
            sigma=r * self.noise_frac,
            half_angle=np.full(len(r), self.half_angle),
            origins=self.origins[ok],
            directions=self.directions[ok],
            sensor=(self.sensor,) * len(r),
        )


@dataclass(frozen=True)
class Hits:
    """Returns of a sweep as world points, with what a consumer needs to weigh them.

    ``points`` ``(K, 2)`` metres; ``ranges`` ``(K,)`` metres from the sensor;
    ``sigma`` ``(K,)`` the range noise's standard deviation, metres;
    ``half_angle`` ``(K,)`` the cone half-angle, radians (0 for a narrow beam);
    ``origins`` and ``directions`` ``(K, 2)``; ``sensor`` the kind of each.
    """

    points: Array
    ranges: Array
    sigma: Array
    half_angle: Array
    origins: Array
    directions: Array
    sensor: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.points)

    def subset(self, keep: npt.NDArray[np.bool_]) -> Hits:
        """The returns where ``keep`` is true."""
        return Hits(self.points[keep], self.ranges[keep], self.sigma[keep],
                    self.half_angle[keep], self.origins[keep], self.directions[keep],
                    tuple(n for n, k in zip(self.sensor, keep, strict=True) if k))

    @staticmethod
    def concat(parts: list[Hits]) -> Hits:
        """All ``parts`` in order, as one :class:`Hits`."""
        return Hits(
            points=np.vstack([h.points for h in parts]).reshape(-1, 2),
            ranges=np.concatenate([h.ranges for h in parts]),
            sigma=np.concatenate([h.sigma for h in parts]),
            half_angle=np.concatenate([h.half_angle for h in parts]),
            origins=np.vstack([h.origins for h in parts]).reshape(-1, 2),
            directions=np.vstack([h.directions for h in parts]).reshape(-1, 2),
            sensor=tuple(name for h in parts for name in h.sensor),
        )


def _unit(angles: Array) -> Array:
    return np.column_stack([np.cos(angles), np.sin(angles)])


class _RangeSensors:
    """Sensors at fixed bearings on the rim; each reads the nearest of its rays, or
    (``exact``) the nearest point anywhere in its cone."""

    name = ""

    def __init__(
        self, options: _SensorOptions, bearings: Array, spread: Array, mount_radius: float,
        exact: bool = False,
    ) -> None:
        self.options = options
        self.exact = exact
        #: Central bearing of each sensor from the heading, radians ``(S,)``.
        self.bearings = bearings
        #: Offsets of each sensor's rays from its central bearing, radians ``(n,)``.
        self.spread = spread
        self.half_angle = float(np.max(np.abs(spread))) if len(spread) else 0.0
        self.mount_radius = mount_radius

    def measure(
        self,
        pose: tuple[float, float, float],
        scene: Scene,
        rng: np.random.Generator | None = None,
    ) -> Scan:
        """Read every sensor at ``pose`` (``x, y`` metres, ``theta`` radians).

        Without ``rng`` the readings are exact (no noise).
        """
        return self.measure_each(pose, [scene], rng)[0]

    def measure_each(
        self,
        pose: tuple[float, float, float],
        scenes: Sequence[Scene],
        rng: np.random.Generator | None = None,
    ) -> tuple[Scan, list[Array]]:
        """:meth:`measure` against ``scenes[0]``, and the exact readings (no noise) the
        sensors would give against each further scene (one cast for them all)."""
        x, y, theta = pose
        central = theta + self.bearings
        units = _unit(central)
        origins = np.array([x, y]) + self.mount_radius * units
        n = len(self.spread)
        opts = self.options
        # nothing farther than the range from the rim counts: cast against what is near
        reach = opts.max_range + self.mount_radius + 1e-6
        near = [sc.near(x, y, reach) for sc in scenes]
        if self.exact and self.half_angle > 0:
            trues = cast_cones_each(origins, units, self.half_angle, near)
        else:
            rays = (central[:, None] + self.spread[None, :]).reshape(-1)
            cast = cast_rays_each(np.repeat(origins, n, axis=0), _unit(rays), near)
            trues = [c.reshape(-1, n).min(axis=1) for c in cast]
        out = []
        for i, true in enumerate(trues):
            ranges = true.copy()
            seen = true <= opts.max_range
            if i == 0 and rng is not None and opts.noise_frac > 0:
                noise = rng.standard_normal(len(true))
                ranges[seen] = true[seen] * (1.0 + opts.noise_frac * noise[seen])
            ranges[seen] = np.clip(ranges[seen], opts.min_range, opts.max_range)
            ranges[~seen] = np.inf
            out.append(ranges)
        scan = Scan(
            sensor=self.name,
            bearings=self.bearings.copy(),
            ranges=out[0],
            origins=origins,
            directions=units,
            half_angle=self.half_angle,
            noise_frac=opts.noise_frac,
            min_range=opts.min_range,
            max_range=opts.max_range,
            mount_radius=self.mount_radius,
        )
        return scan, out[1:]


class UltrasonicRing(_RangeSensors):
    """``count`` sonars evenly around the robot, bearing 0 facing forwards."""

    name = "ultrasonic"

    def __init__(self, options: UltrasonicOptions | None = None, mount_radius: float = 0.0) -> None:
        opts = options or UltrasonicOptions()
        bearings = 2.0 * np.pi * np.arange(opts.count) / opts.count
        half = np.radians(opts.cone_deg) / 2.0
        n = opts.rays_per_cone
        spread = np.linspace(-half, half, n) if n > 1 else np.zeros(1)
        if opts.exact_cone:
            spread = np.array([-half, half])
        super().__init__(opts, bearings, spread, mount_radius, exact=opts.exact_cone)


class InfraredArray(_RangeSensors):
    """``count`` single-ray infrared sensors spread evenly over ±``fov/2`` ahead."""

    name = "infrared"

    def __init__(self, options: InfraredOptions | None = None, mount_radius: float = 0.0) -> None:
        opts = options or InfraredOptions()
        half = np.radians(opts.fov_deg) / 2.0
        bearings = np.linspace(-half, half, opts.count) if opts.count > 1 else np.zeros(1)
        super().__init__(opts, bearings, np.zeros(1), mount_radius)


@dataclass(frozen=True)
class Sweep:
    """One reading of the whole sensor suite at ``pose`` (``x, y, theta``)."""

    pose: tuple[float, float, float]
    ultrasonic: Scan
    infrared: Scan

    def hits(self) -> Hits:
        """Every return of the sweep as world points."""
        return Hits.concat([self.ultrasonic.hits(), self.infrared.hits()])


class SensorSuite:
    """The robot's ultrasonic ring and infrared array, with one seeded noise generator."""

    def __init__(
        self,
        ultrasonic: UltrasonicOptions | None = None,
        infrared: InfraredOptions | None = None,
        mount_radius: float = 0.0,
        seed: int | None = 1,
        noise: bool = True,
    ) -> None:
        self.ultrasonic = UltrasonicRing(ultrasonic, mount_radius)
        self.infrared = InfraredArray(infrared, mount_radius)
        self.rng = np.random.default_rng(seed)
        self.noise = noise

    @property
    def max_range(self) -> float:
        """The farthest any sensor of the suite reads, metres."""
        return max(self.ultrasonic.options.max_range, self.infrared.options.max_range)

    def sweep(self, pose: tuple[float, float, float], scene: Scene) -> Sweep:
        """Read every sensor at ``pose`` against ``scene``."""
        return self.sweep_expecting(pose, scene, None)[0]

    def sweep_expecting(
        self, pose: tuple[float, float, float], scene: Scene, expected: Scene | None
    ) -> tuple[Sweep, tuple[Array, Array] | None]:
        """:meth:`sweep`, and the exact readings (ultrasonic, infrared) the sensors would
        give if the world were ``expected`` (a map of it, say)."""
        rng = self.rng if self.noise else None
        scenes = [scene] if expected is None else [scene, expected]
        us, us_exp = self.ultrasonic.measure_each(pose, scenes, rng)
        ir, ir_exp = self.infrared.measure_each(pose, scenes, rng)
        return Sweep(pose, us, ir), None if expected is None else (us_exp[0], ir_exp[0])

    def detect(self, pose: tuple[float, float, float], scene: Scene) -> Hits:
        """The hit points of one full sweep at ``pose``, world frame."""
        return self.sweep(pose, scene).hits()

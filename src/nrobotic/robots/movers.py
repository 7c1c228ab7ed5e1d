"""Moving objects seen by one robot: tracks over several sweeps, and a way out of theirs.

:class:`MoverTracks` follows groups of fresh returns (:class:`Sighting`) from sweep to
sweep: each track is a constant-velocity Kalman filter whose measurements carry the
returns' own covariance (:func:`return_covariances`): a sonar cone's range is sure to
centimetres but its bearing only to the cone's width, metres to the side at range,
so the filter learns an object's motion along the line of sight within a few sweeps
and across it only as the evidence comes. Sightings are matched to tracks by
Mahalanobis distance, nearest pairs first.

:func:`escape` chooses what the robot does when a moving object's predicted motion
comes near its own: it rolls out, with the robot's acceleration limit, a set of
candidate motions (brake, keep to the path, drive to and stop at points around it),
drops those that leave the free space, puts first those that keep clear of the other
robots (whose motion is known far better), and keeps the one whose smallest
predicted gap to every moving object is largest, preferring the path's direction
when several keep the full margin. An object's heading is only as sure as its
track: the gap counts it turned by its uncertainty to either side too
(``Disc.spread``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]

#: fastest motion a track is given (a noisy fit over few sweeps can exceed it), m/s
MAX_SPEED = 8.0
#: a track's velocity is "known" once its standard deviation is under this, m/s
KNOWN_SIGMA = 1.0


@dataclass(frozen=True)
class Sighting:
    """One group of fresh returns in one sweep: a centre, a radius, and the centre's
    covariance (metres²). A sonar cone's return lies anywhere on its arc, so a group
    seen by the sonar only is uncertain across the line of sight and sure along it."""

    x: float
    y: float
    radius: float
    cov: Array = field(default_factory=lambda: np.eye(2) * 0.09)


def return_covariances(
    directions: Array, ranges: Array, sigma: Array, half_angle: Array, floor_m: float = 0.05
) -> Array:
    """Covariance ``(K, 2, 2)`` of each return's position: ``sigma`` along its ray, and
    across it the spread of a point uniform on its cone's arc (``range·tan h / √3``)."""
    d = np.asarray(directions, dtype=float).reshape(-1, 2)
    n = np.column_stack([-d[:, 1], d[:, 0]])
    radial = np.maximum(np.asarray(sigma, dtype=float), floor_m)
    lateral = np.maximum(np.asarray(ranges) * np.tan(np.asarray(half_angle)) / math.sqrt(3.0),
                         floor_m)
    cov: Array = (radial[:, None, None] ** 2 * d[:, :, None] * d[:, None, :]
                  + lateral[:, None, None] ** 2 * n[:, :, None] * n[:, None, :])
    return cov


@dataclass
class Track:
    """One moving object as this robot saw it: a constant-velocity Kalman filter over
    the centres of its sightings (state x, y, vx, vy; covariance ``cov``)."""

    radius: float
    state: Array
    cov: Array
    t: float  # time of the state, s
    last_seen: float
    hits: int = 1

    @property
    def velocity(self) -> Array:
        return self.state[2:].copy()

    @property
    def known(self) -> bool:
        """The velocity is known to about ``KNOWN_SIGMA`` m/s."""
        return self.hits >= 3 and float(np.linalg.eigvalsh(self.cov[2:, 2:])[-1]) \
            <= KNOWN_SIGMA**2

    def at(self, t: float) -> Array:
        return self.state[:2] + self.state[2:] * (t - self.t)

    def predicted(self, t: float, accel_sigma: float) -> tuple[Array, Array]:
        dt = max(0.0, t - self.t)
        f = np.eye(4)
        f[0, 2] = f[1, 3] = dt
        g = np.array([[dt * dt / 2, 0], [0, dt * dt / 2], [dt, 0], [0, dt]])
        q = accel_sigma**2 * (g @ g.T)
        return f @ self.state, f @ self.cov @ f.T + q

    def correct(self, t: float, s: Sighting, accel_sigma: float) -> None:
        x, p = self.predicted(t, accel_sigma)
        h = np.zeros((2, 4))
        h[0, 0] = h[1, 1] = 1.0
        innov = np.array([s.x, s.y]) - x[:2]
        sc = p[:2, :2] + s.cov
        k = p[:, :2] @ np.linalg.inv(sc)
        self.state = x + k @ innov
        self.cov = (np.eye(4) - k @ h) @ p
        self.cov = (self.cov + self.cov.T) / 2
        speed = float(np.linalg.norm(self.state[2:]))
        if speed > MAX_SPEED:
            self.state[2:] *= MAX_SPEED / speed
        self.t = self.last_seen = t
        self.hits += 1
        self.radius = max(s.radius, 0.7 * self.radius + 0.3 * s.radius)


class MoverTracks:
    """Tracks of moving objects; each sweep's sightings are matched to the tracks by
    Mahalanobis distance to their predicted centres (nearest pairs first)."""

    def __init__(
        self, memory_s: float = 1.0, gate_m: float = 6.0, gate_chi2: float = 16.0,
        accel_sigma: float = 2.0, initial_speed_sigma: float = 4.0,
    ) -> None:
        self.memory_s = memory_s
        self.gate_m = gate_m
        self.gate_chi2 = gate_chi2
        self.accel_sigma = accel_sigma
        self.initial_speed_sigma = initial_speed_sigma
        self.tracks: list[Track] = []

    def update(
        self, t: float, sightings: Sequence[Sighting | tuple[float, float, float]]
    ) -> None:
        seen = [s if isinstance(s, Sighting) else Sighting(*s) for s in sightings]
        pairs: list[tuple[float, int, int]] = []
        for j, trk in enumerate(self.tracks):
            if t <= trk.t:
                continue
            x, p = trk.predicted(t, self.accel_sigma)
            for i, s in enumerate(seen):
                innov = np.array([s.x, s.y]) - x[:2]
                if float(np.linalg.norm(innov)) > self.gate_m + s.radius:
                    continue
                d2 = float(innov @ np.linalg.solve(p[:2, :2] + s.cov, innov))
                if d2 <= self.gate_chi2:
                    pairs.append((d2, i, j))
        used_s: set[int] = set()
        used_t: set[int] = set()
        for _d2, i, j in sorted(pairs):
            if i in used_s or j in used_t:
                continue
            used_s.add(i)
            used_t.add(j)
            self.tracks[j].correct(t, seen[i], self.accel_sigma)
        kept = [
            trk for j, trk in enumerate(self.tracks)
            if j in used_t or t - trk.last_seen <= self.memory_s
        ]
        v0 = self.initial_speed_sigma**2
        for i, s in enumerate(seen):
            if i in used_s:
                continue
            cov = np.zeros((4, 4))
            cov[:2, :2] = s.cov
            cov[2:, 2:] = np.eye(2) * v0
            kept.append(Track(s.radius, np.array([s.x, s.y, 0.0, 0.0]), cov, t, t))
        self.tracks = kept


@dataclass(frozen=True)
class Disc:
    """A moving disc to keep clear of: where it is, its velocity, and how its
    uncertainty grows (metres of radius per second, up to ``grow_s``)."""

    x: float
    y: float
    vx: float
    vy: float
    radius: float
    grow: float = 0.0
    grow_s: float = 1e9
    #: its motion is sure: the speed, less two standard deviations, is still 0.5 m/s
    sure: bool = False
    #: standard deviation of its velocity across its heading, m/s: :func:`min_gap` also
    #: tries the velocity turned that far (times ``FAN_SIGMAS``) to either side
    spread: float = 0.0


#: how many standard deviations of ``Disc.spread`` the velocity hypotheses lie apart
FAN_SIGMAS = 1.5


def rollout_targets(
    p: Array, v: Array, targets: Array, vmax: float, amax: float, dt: float, steps: int
) -> Array:
    """Positions ``(C, steps, 2)`` of the robot driving to each target and stopping there."""
    c = len(targets)
    pos = np.repeat(p[None].astype(float), c, axis=0)
    vel = np.repeat(v[None].astype(float), c, axis=0)
    out = np.empty((c, steps, 2))
    for k in range(steps):
        d = targets - pos
        dist = np.linalg.norm(d, axis=1)
        speed = np.minimum(vmax, np.sqrt(2.0 * amax * 0.8 * np.maximum(dist - 0.05, 0.0)))
        unit = d / np.maximum(dist, 1e-9)[:, None]
        cmd = unit * speed[:, None]
        dv = cmd - vel
        n = np.linalg.norm(dv, axis=1)
        lim = amax * dt
        dv = dv * np.minimum(1.0, lim / np.maximum(n, 1e-12))[:, None]
        new = vel + dv
        pos = pos + 0.5 * (vel + new) * dt
        vel = new
        out[:, k] = pos
    return out


def rollout_path(
    p: Array, speed: float, path: Array, vmax: float, amax: float, dt: float, steps: int
) -> Array:
    """Positions ``(steps, 2)`` along ``path`` (starting near ``p``), speeding up to ``vmax``."""
    pts = np.vstack([p[None], path])
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    t = dt * np.arange(1, steps + 1)
    t_full = max(vmax - speed, 0.0) / amax
    s = np.where(
        t < t_full, speed * t + 0.5 * amax * t**2,
        speed * t_full + 0.5 * amax * t_full**2 + vmax * (t - t_full),
    )
    s = np.minimum(s, cum[-1])
    x = np.interp(s, cum, pts[:, 0])
    y = np.interp(s, cum, pts[:, 1])
    return np.column_stack([x, y])


def min_gap(
    traj: Array, discs: list[Disc], own_radius: float, dt: float, discount: float = 0.0
) -> Array:
    """Smallest predicted gap (metres) of each trajectory ``(C, T, 2)`` to every disc,
    a gap ``t`` seconds ahead counted ``discount · t`` metres more."""
    c, steps, _ = traj.shape
    best = np.full(c, np.inf)
    t = dt * np.arange(1, steps + 1)
    for d in discs:
        rad = d.radius + d.grow * np.minimum(t, d.grow_s)
        for vx, vy in _velocity_fan(d):
            cx = d.x + vx * t
            cy = d.y + vy * t
            gap = np.hypot(traj[:, :, 0] - cx, traj[:, :, 1] - cy) - rad - own_radius
            best = np.minimum(best, (gap + discount * t).min(axis=1))
    return best


def _velocity_fan(d: Disc) -> list[tuple[float, float]]:
    """The disc's velocity, and with a ``spread`` also the velocity moved
    ``FAN_SIGMAS`` standard deviations across its heading to either side (the
    speed kept): a sonar pins an object's motion along the line of sight long
    before the motion across it."""
    speed = math.hypot(d.vx, d.vy)
    if d.spread <= 0 or speed < 1e-6:
        return [(d.vx, d.vy)]
    ang = min(math.atan2(FAN_SIGMAS * d.spread, speed), math.pi / 3)
    out = [(d.vx, d.vy)]
    for a in (ang, -ang):
        ca, sa = math.cos(a), math.sin(a)
        out.append((d.vx * ca - d.vy * sa, d.vx * sa + d.vy * ca))
    return out


@dataclass(frozen=True)
class Escape:
    command: Array
    gap: float
    kind: str
    target: Array | None = None


def escape(
    p: Array,
    v: Array,
    path_ahead: Array | None,
    discs: list[Disc],
    free: object,
    own_radius: float,
    vmax: float,
    amax: float,
    margin: float,
    horizon_s: float = 4.0,
    dt: float = 0.1,
    keep: Array | None = None,
    keep_bonus: float = 0.5,
    robots: list[Disc] | None = None,
    robot_gap: float = 0.2,
    discount: float = 0.0,
    prefer_end: Callable[[Array], npt.NDArray[np.bool_]] | None = None,
) -> Escape:
    """The candidate motion that stays in free space and keeps the largest gap.

    ``free`` is a callable taking ``(n, 2)`` points and returning which are free.
    ``robots`` (other robots, whose motion is known far better than a moving
    object's) come first: a candidate that keeps ``robot_gap`` from every robot
    beats any that does not; among those, the largest gap to ``discs`` wins. A gap
    predicted ``t`` seconds ahead counts ``discount · t`` metres more: a contact in
    half a second is worse than one in four, which there is time to see better.
    ``keep`` is the target chosen last time: it gets ``keep_bonus`` so that the
    robot sticks to one way out rather than dithering between two. ``prefer_end``
    (a callable taking ``(n, 2)`` points, returning which are good places to end up,
    such as out of a moving object's way) puts first, after the robots, the
    candidates that end at such a place.
    """
    steps = max(round(horizon_s / dt), 1)
    speed = float(np.linalg.norm(v))
    stop = p + (v * speed / (2 * amax) if speed > 1e-6 else np.zeros(2))
    ang = np.linspace(0.0, 2 * np.pi, 24, endpoint=False)
    dirs = np.column_stack([np.cos(ang), np.sin(ang)])
    targets = [stop[None]]
    for r in (1.5, 3.0, 5.0, 8.0):
        targets.append(p + r * dirs)
    if keep is not None:
        targets.append(keep[None])
    tg = np.vstack(targets)
    traj = rollout_targets(p, v, tg, vmax, amax, dt, steps)
    kinds = ["brake"] + ["aside"] * (len(tg) - 1)
    if path_ahead is not None and len(path_ahead) >= 1:
        along = rollout_path(p, speed, path_ahead, vmax, amax, dt, steps)
        traj = np.concatenate([traj, along[None]], axis=0)
        kinds.append("path")
    assert callable(free)
    ok = np.asarray(free(traj.reshape(-1, 2)), dtype=bool).reshape(len(traj), steps).all(axis=1)
    gaps = min_gap(traj, discs, own_radius, dt, discount)
    if robots:
        r_gaps = min_gap(traj, robots, own_radius, dt, discount)
        gaps = np.minimum(gaps, r_gaps)
        clear = r_gaps >= robot_gap
        if (clear & ok).any():
            ok = ok & clear
    if prefer_end is not None:
        good = np.asarray(prefer_end(traj[:, -1]), dtype=bool)
        if (good & ok).any():
            ok = ok & good
    # direction preference: where the path goes (or where the robot moves)
    if path_ahead is not None and len(path_ahead) >= 1:
        ref = path_ahead[min(len(path_ahead) - 1, 1)] - p
    else:
        ref = v.copy()
    rn = float(np.linalg.norm(ref))
    ref = ref / rn if rn > 1e-9 else np.zeros(2)
    disp = traj[:, -1] - p
    dn = np.maximum(np.linalg.norm(disp, axis=1), 1e-9)
    cos = (disp @ ref) / dn
    cos = np.where(np.linalg.norm(disp, axis=1) < 0.3, 0.0, cos)
    score = np.minimum(gaps, margin) + 0.05 * cos
    if keep is not None:
        score[len(tg) - 1] += keep_bonus
    score = np.where(ok, score, -np.inf)
    if not np.isfinite(score).any():
        return Escape(np.zeros(2), float(gaps[0]), "none")
    k = int(np.argmax(score))
    if kinds[k] == "path":
        # the command is to go on along the path: the caller's follower gives it
        return Escape(np.full(2, np.nan), float(gaps[k]), "path")
    # the first-step command of the rollout towards target k
    tgt = tg[k]
    d = tgt - p
    dist = float(np.linalg.norm(d))
    sp = min(vmax, math.sqrt(2.0 * amax * 0.8 * max(dist - 0.05, 0.0)))
    cmd = d / max(dist, 1e-9) * sp
    return Escape(np.asarray(cmd, dtype=float), float(gaps[k]), kinds[k], tgt.copy())


def nominal_gap(
    p: Array, speed: float, path_ahead: Array | None, discs: list[Disc], own_radius: float,
    vmax: float, amax: float, horizon_s: float, dt: float = 0.1,
) -> float:
    """Smallest predicted gap if the robot goes on along its path."""
    steps = max(round(horizon_s / dt), 1)
    if path_ahead is None or len(path_ahead) == 0:
        traj = np.repeat(p[None, None], steps, axis=1)
    else:
        traj = rollout_path(p, speed, path_ahead, vmax, amax, dt, steps)[None]
    return float(min_gap(traj, discs, own_radius, dt)[0])

"""Moving objects seen by one robot: tracks over several sweeps, and a way out of theirs.

:func:`fit_disc` places the object a group of returns came from: the disc, of
several sizes, that every sensor's reading of the sweep allows (none of it nearer
than any sensor read, the nearest part of it where the sensors that saw it read).
A sonar cone's return alone says nothing of where on its arc the object is, but the
neighbouring cones that read farther say where it is not, and the object's centre
lies behind the face they saw.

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
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import numpy.typing as npt

from nrobotic.robots.kinematics import HolonomicRobot, PathFollower, stopping_distance
from nrobotic.robots.sensors import Hits, Sweep, nearest_on_discs

Array = npt.NDArray[np.float64]

#: fastest motion a track is given (a noisy fit over few sweeps can exceed it), m/s
MAX_SPEED = 8.0
#: a track's velocity is "known" once its standard deviation is under this, m/s
KNOWN_SIGMA = 1.0
#: sweeps a track has been seen over before another disc overlapping it is taken as
#: a part of its object
SURE_HITS = 3
#: ... and seen within this long, s (three sweeps: where the object turns back, its
#: old track, drifting on, holds off a new one no longer)
OVERLAP_SEEN_S = 0.3


@dataclass(frozen=True)
class Sighting:
    """One group of fresh returns in one sweep: a centre, a radius, and the centre's
    covariance (metres²). A sonar cone's return lies anywhere on its arc, so a group
    seen by the sonar only is uncertain across the line of sight and sure along it."""

    x: float
    y: float
    radius: float
    cov: Array = field(default_factory=lambda: np.eye(2) * 0.09)
    #: where a fitted disc's centre is ``x, y``: the returns' own centre on the face
    #: turned to the robot, and its covariance (sure along the line of sight)
    face: Array | None = None
    face_cov: Array | None = None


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
    #: a second filter, of the face the sensors saw (its range is sure where the
    #: depth behind it is not): whether the object moves along the line of sight
    face_state: Array | None = None
    face_cov: Array | None = None
    #: a disc was fitted to a sighting of it (one with a ``face``): its size is the fits'
    fitted: bool = False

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
        return _predict(self.state, self.cov, max(0.0, t - self.t), accel_sigma)

    def start_face(self, s: Sighting) -> None:
        """Begin the face's filter at ``s``'s face, with the centre's velocity."""
        if s.face is None or s.face_cov is None:
            return
        self.face_state = np.array([*s.face, *self.state[2:]])
        self.face_cov = self.cov.copy()
        self.face_cov[:2, :2] = s.face_cov

    def face_velocity(self) -> tuple[Array, Array]:
        """The face's velocity and its covariance (the centre's, without a face)."""
        if self.face_state is None or self.face_cov is None:
            return self.state[2:].copy(), self.cov[2:, 2:].copy()
        return self.face_state[2:].copy(), self.face_cov[2:, 2:].copy()

    def correct(self, t: float, s: Sighting, accel_sigma: float) -> None:
        dt = max(0.0, t - self.t)
        self.state, self.cov = _kalman(self.state, self.cov, dt, np.array([s.x, s.y]), s.cov,
                                       accel_sigma)
        if self.face_state is None or self.face_cov is None:
            self.start_face(s)
        elif s.face is not None and s.face_cov is not None:
            self.face_state, self.face_cov = _kalman(
                self.face_state, self.face_cov, dt, s.face, s.face_cov, accel_sigma)
        self.t = self.last_seen = t
        self.hits += 1
        # a group no disc explains (its radius the returns' spread) can hold returns of
        # something beside the object, a shelf's corner: it says nothing of the size of
        # an object fitted before
        if s.face is not None or not self.fitted:
            self.radius = max(s.radius, 0.7 * self.radius + 0.3 * s.radius)
        self.fitted = self.fitted or s.face is not None


def _predict(x: Array, p: Array, dt: float, accel_sigma: float) -> tuple[Array, Array]:
    """A constant-velocity state ``x`` and covariance ``p`` moved on by ``dt``."""
    f = np.eye(4)
    f[0, 2] = f[1, 3] = dt
    g = np.array([[dt * dt / 2, 0], [0, dt * dt / 2], [dt, 0], [0, dt]])
    return f @ x, f @ p @ f.T + accel_sigma**2 * (g @ g.T)


def _kalman(
    x: Array, p: Array, dt: float, z: Array, r: Array, accel_sigma: float
) -> tuple[Array, Array]:
    """One constant-velocity predict (``dt``) and position update (``z``, ``r``)."""
    x, p = _predict(x, p, dt, accel_sigma)
    h = np.zeros((2, 4))
    h[0, 0] = h[1, 1] = 1.0
    k = p[:, :2] @ np.linalg.inv(p[:2, :2] + r)
    x = x + k @ (z - x[:2])
    p = (np.eye(4) - k @ h) @ p
    p = (p + p.T) / 2
    speed = float(np.linalg.norm(x[2:]))
    if speed > MAX_SPEED:
        x[2:] *= MAX_SPEED / speed
    return x, p


class MoverTracks:
    """Tracks of moving objects; each sweep's sightings are matched to the tracks by
    Mahalanobis distance to their predicted centres (nearest pairs first)."""

    def __init__(
        self, memory_s: float = 1.0, gate_m: float = 6.0, gate_chi2: float = 16.0,
        accel_sigma: float = 2.0, initial_speed_sigma: float = 4.0, overlap_m: float = 0.5,
    ) -> None:
        """``overlap_m``: a sighting or a new track whose disc overlaps by more than
        this (metres) a track seen over ``SURE_HITS`` sweeps, the last within
        ``OVERLAP_SEEN_S``, is taken as a part of that object (``inf``: never)."""
        self.overlap_m = overlap_m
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
            if i in used_s or self._part_of(kept, t, s.x, s.y, s.radius):
                continue
            cov = np.zeros((4, 4))
            cov[:2, :2] = s.cov
            cov[2:, 2:] = np.eye(2) * v0
            trk = Track(s.radius, np.array([s.x, s.y, 0.0, 0.0]), cov, t, t,
                        fitted=s.face is not None)
            trk.start_face(s)
            kept.append(trk)
        self.tracks = self._one_per_object(kept, t)

    def _part_of(self, tracks: list[Track], t: float, x: float, y: float, r: float) -> bool:
        """Whether a disc at ``x, y`` of radius ``r`` overlaps by more than
        ``overlap_m`` one of ``tracks`` seen within ``OVERLAP_SEEN_S`` and over
        ``SURE_HITS`` sweeps: two solid objects cannot overlap, so it is a part of
        that object, not one of its own."""
        for trk in tracks:
            if trk.hits >= SURE_HITS and t - trk.last_seen <= OVERLAP_SEEN_S:
                c = trk.at(t)
                if math.hypot(x - c[0], y - c[1]) < trk.radius + r - self.overlap_m:
                    return True
        return False

    def _one_per_object(self, tracks: list[Track], t: float) -> list[Track]:
        """``tracks`` less each new one (seen over fewer than ``SURE_HITS`` sweeps) that
        is a part of a sure one seen lately (:meth:`_part_of`): one object's second
        track, begun from a piece of its face."""
        out = []
        for k in tracks:
            c = k.at(t)
            if k.hits >= SURE_HITS or not self._part_of(tracks, t, float(c[0]), float(c[1]),
                                                        k.radius):
                out.append(k)
        return out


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
    #: how much of ``radius`` is a margin for the part of the object nobody saw (the
    #: rest is its fitted size): :func:`escape` keeps clear of the whole radius if it
    #: can, and of the seen part before all else
    extent: float = 0.0
    #: more velocities it may have, each tried as the fan's (an object whose motion is
    #: not known yet, in a corridor's lane, may drive along the lane either way)
    also: tuple[tuple[float, float], ...] = ()
    #: its velocity is assumed (its track is not known yet), not measured
    assumed: bool = False

    def seen(self) -> Disc:
        """This disc without its ``extent``."""
        return replace(self, radius=max(self.radius - self.extent, 0.0), extent=0.0)


#: how many standard deviations of ``Disc.spread`` the velocity hypotheses lie apart
FAN_SIGMAS = 1.5


def rollout_targets(
    p: Array, v: Array, targets: Array, vmax: float, amax: float, dt: float, steps: int
) -> Array:
    """Positions ``(C, steps, 2)`` of the robot driving to each target and stopping there."""
    c = len(targets)
    tx, ty = targets[:, 0].astype(float), targets[:, 1].astype(float)
    px, py = np.full(c, float(p[0])), np.full(c, float(p[1]))
    vx, vy = np.full(c, float(v[0])), np.full(c, float(v[1]))
    out = np.empty((c, steps, 2))
    lim = amax * dt
    for k in range(steps):
        dx, dy = tx - px, ty - py
        dist = np.hypot(dx, dy)
        speed = np.minimum(vmax, np.sqrt(2.0 * amax * 0.8 * np.maximum(dist - 0.05, 0.0)))
        f = speed / np.maximum(dist, 1e-9)
        ax, ay = dx * f - vx, dy * f - vy  # the change of velocity commanded
        g = np.minimum(1.0, lim / np.maximum(np.hypot(ax, ay), 1e-12))
        nvx, nvy = vx + ax * g, vy + ay * g
        px = px + 0.5 * (vx + nvx) * dt
        py = py + 0.5 * (vy + nvy) * dt
        vx, vy = nvx, nvy
        out[:, k, 0] = px
        out[:, k, 1] = py
    return out


def rollout_path(
    p: Array, v: Array, path: Array, vmax: float, amax: float, dt: float, steps: int,
    cap: float = math.inf,
) -> Array:
    """Positions ``(steps, 2)`` of the robot at ``p`` moving at ``v`` as the path follower
    drives it along ``path`` (starting at ``p``), its commands no faster than ``cap``: a
    robot moving against the path's way brakes before it goes along it, and it stops at
    the path's end."""
    robot = HolonomicRobot(float(p[0]), float(p[1]), vx=float(v[0]), vy=float(v[1]),
                           max_speed=vmax, max_accel=amax)
    follower = PathFollower(np.vstack([p[None], path]))
    out = np.empty((steps, 2))
    for k in range(steps):
        cx, cy = follower.command_xy(robot, dt)
        n = math.hypot(cx, cy)
        if n > cap:
            cx, cy = cx * (cap / n), cy * (cap / n)
        if n == 0.0 and robot.vx == 0.0 and robot.vy == 0.0:
            out[k:] = (robot.x, robot.y)  # stopped for good
            break
        robot.step_xy(dt, cx, cy)
        out[k] = (robot.x, robot.y)
    return out


def min_gap(
    traj: Array, discs: list[Disc], own_radius: float, dt: float, discount: float = 0.0
) -> Array:
    """Smallest predicted gap (metres) of each trajectory ``(C, T, 2)`` to every disc,
    a gap ``t`` seconds ahead counted ``discount · t`` metres more."""
    return gaps_and_contact(traj, discs, own_radius, dt, discount)[0]


def gaps_and_contact(
    traj: Array, discs: list[Disc], own_radius: float, dt: float, discount: float = 0.0
) -> tuple[Array, Array]:
    """As :func:`min_gap`, and for each trajectory the time (seconds) of its first
    predicted contact with a disc (``inf`` if none within the trajectory)."""
    c, steps, _ = traj.shape
    best = np.full(c, np.inf)
    first = np.full(c, steps)
    t = dt * np.arange(1, steps + 1)
    for d in discs:
        rad = d.radius + d.grow * np.minimum(t, d.grow_s)
        for vx, vy in _velocity_fan(d):
            cx = d.x + vx * t
            cy = d.y + vy * t
            gap = np.hypot(traj[:, :, 0] - cx, traj[:, :, 1] - cy) - rad - own_radius
            best = np.minimum(best, (gap + discount * t).min(axis=1))
            touch = gap < 0
            first = np.minimum(first, np.where(touch.any(axis=1), touch.argmax(axis=1), steps))
    contact = np.where(first < steps, dt * (first + 1), np.inf)
    return best, contact


def _velocity_fan(d: Disc) -> list[tuple[float, float]]:
    """The disc's velocity, and with a ``spread`` also the velocity moved
    ``FAN_SIGMAS`` standard deviations across its heading to either side (the
    speed kept): a sonar pins an object's motion along the line of sight long
    before the motion across it; then its ``also`` velocities."""
    speed = math.hypot(d.vx, d.vy)
    out = [(d.vx, d.vy)]
    if d.spread > 0 and speed >= 1e-6:
        ang = min(math.atan2(FAN_SIGMAS * d.spread, speed), math.pi / 3)
        for a in (ang, -ang):
            ca, sa = math.cos(a), math.sin(a)
            out.append((d.vx * ca - d.vy * sa, d.vx * sa + d.vy * ca))
    return out + list(d.also)


#: points an escape's free space is checked at per step of its rollout
FREE_SUBSTEPS = 3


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
    depth_s_per_m: float = 1.0,
    robots: list[Disc] | None = None,
    robot_gap: float = 0.2,
    discount: float = 0.0,
    prefer_end: Callable[[Array], npt.NDArray[np.bool_]] | None = None,
    path_cap: float = math.inf,
    path_rollout: Array | None = None,
) -> Escape:
    """The candidate motion that stays in free space and keeps the largest gap.

    The candidates: braking; driving to and stopping at points on rings of 1.5-8 m
    round the robot; dashing (full speed all the horizon, towards points beyond
    reach, the way on free until the robot could stop); keeping to the path.

    ``free`` is a callable taking ``(n, 2)`` points and returning which are free.
    ``robots`` (other robots, whose motion is known far better than a moving
    object's) come first: a candidate that keeps ``robot_gap`` from every robot
    beats any that does not; among those, the largest gap to ``discs`` wins. A gap
    predicted ``t`` seconds ahead counts ``discount · t`` metres more: a contact in
    half a second is worse than one in four, which there is time to see better.
    When every candidate is predicted to touch a disc, those that keep clear of the
    discs less their ``extent`` (the part of the object seen) come first, the larger
    that gap the better; when none does, the one whose first contact comes latest
    and shallowest wins (:func:`gaps_and_contact`): each metre of depth counts as
    ``depth_s_per_m`` seconds of contact brought forward, and ``keep_bonus`` as
    seconds put off.
    ``keep`` is the target chosen last time: it gets ``keep_bonus`` so that the
    robot sticks to one way out rather than dithering between two. ``prefer_end``
    (a callable taking ``(n, 2)`` points, returning which are good places to end up,
    such as out of a moving object's way) puts first, after the robots, the
    candidates that end at such a place, among those that keep clear best (of the
    discs, else of their seen part): fleeing along a forklift's way beats stepping
    out of it into the forklift. Keeping to the path is rolled out as the
    path follower drives it, no faster than ``path_cap`` (or given, as
    ``path_rollout``, by a caller that rolled it out already: the first ``horizon_s``
    of it are used).
    """
    steps = max(round(horizon_s / dt), 1)
    speed = float(np.linalg.norm(v))
    stop = p + (v * speed / (2 * amax) if speed > 1e-6 else np.zeros(2))
    ang = np.linspace(0.0, 2 * np.pi, 24, endpoint=False)
    dirs = np.column_stack([np.cos(ang), np.sin(ang)])
    targets = [stop[None]]
    for r in (1.5, 3.0, 5.0, 8.0):
        targets.append(p + r * dirs)
    # dashes: at full speed the whole horizon, with room to stop beyond it (outrunning
    # an object ahead of it, where every place to stop within the horizon is caught)
    reach = vmax * horizon_s + stopping_distance(vmax, amax)
    targets.append(p + (reach + 5.0) * dirs)
    if keep is not None:
        targets.append(keep[None])
    tg = np.vstack(targets)
    far = np.linalg.norm(tg - p, axis=1) > reach
    traj = rollout_targets(p, v, tg, vmax, amax, dt, steps)
    kinds = ["brake"] + ["aside"] * (len(tg) - 1)
    if path_ahead is not None and len(path_ahead) >= 1:
        if path_rollout is not None and len(path_rollout) >= steps:
            along = path_rollout[:steps]
        else:
            along = rollout_path(p, v, path_ahead, vmax, amax, dt, steps, path_cap)
        traj = np.concatenate([traj, along[None]], axis=0)
        kinds.append("path")
    assert callable(free)
    # free at every step and between steps (at 5 m/s a step is half a metre, and the
    # chord past a corner between two free steps can cut it by centimetres)
    full = np.concatenate([np.repeat(p[None, None], len(traj), axis=0), traj], axis=1)
    w = np.arange(1, FREE_SUBSTEPS + 1, dtype=float)[:, None, None, None] / FREE_SUBSTEPS
    pts = full[None, :, :-1] + w * (full[None, :, 1:] - full[None, :, :-1])  # (K, C, T, 2)
    at = np.asarray(free(pts.reshape(-1, 2)), dtype=bool)
    ok = np.asarray(at.reshape(FREE_SUBSTEPS, len(traj), steps).all(axis=(0, 2)), dtype=bool)
    dash = np.flatnonzero(far & ok[: len(tg)])
    if len(dash):
        # a dash ends at speed: the way on until it could stop must be free too
        end = traj[dash, -1]
        before = traj[dash, -2] if steps > 1 else np.repeat(p[None], len(dash), axis=0)
        vel = (end - before) / dt
        run = np.linalg.norm(vel, axis=1) ** 2 / (2.0 * amax) + 0.5
        unit = vel / np.maximum(np.linalg.norm(vel, axis=1), 1e-9)[:, None]
        w = np.linspace(0.0, 1.0, 2 * FREE_SUBSTEPS + 1)[None, :, None]
        on = end[:, None, :] + w * (run[:, None, None] * unit[:, None, :])
        ok[dash] = np.asarray(free(on.reshape(-1, 2)), dtype=bool).reshape(len(dash), -1).all(1)
    gaps, contact = gaps_and_contact(traj, discs, own_radius, dt, discount)
    if any(d.extent > 0 for d in discs):
        seen_gaps, seen_contact = gaps_and_contact(traj, [d.seen() for d in discs],
                                                   own_radius, dt, discount)
    else:
        seen_gaps, seen_contact = gaps, contact
    if robots:
        r_gaps, r_contact = gaps_and_contact(traj, robots, own_radius, dt, discount)
        gaps = np.minimum(gaps, r_gaps)
        contact = np.minimum(contact, r_contact)
        seen_gaps = np.minimum(seen_gaps, r_gaps)
        seen_contact = np.minimum(seen_contact, r_contact)
        clear = r_gaps >= robot_gap
        if (clear & ok).any():
            ok = ok & clear
    # how far each candidate keeps clear: 0 of the discs, 1 of what was seen of the
    # objects only, 2 of neither
    tier = np.where(gaps >= 0, 0, np.where(seen_gaps >= 0, 1, 2))
    if prefer_end is not None and ok.any() and tier[ok].min() < 2:
        # ending in a good place counts among the candidates that keep clear best, if
        # they keep clear at least of what was seen of the objects: when every
        # candidate touches, the latest contact counts, wherever it ends (traced: with
        # the whole main aisle in a forklift's way, the one way out ending out of it
        # led past the forklift's front, and the robot met it there)
        good = np.asarray(prefer_end(traj[:, -1]), dtype=bool)
        best = ok & (tier == tier[ok].min())
        if (good & best).any():
            ok = ok & ~(best & ~good)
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
    # a candidate predicted to touch ranks below every one that does not; of those,
    # the ones clear of what was seen of the objects first, the larger that gap the
    # better; then the later the first contact the better (there is time to see the
    # object better) and the shallower: a metre of depth counts as ``depth_s_per_m``
    # seconds of contact brought forward. A graze of the disc grown for what is not
    # sure may be no contact at all; a path through its middle is one. Traced in an
    # open-loop replay of a warehouse6 launch (r5, the forklift 4 m off along the main
    # aisle, the robot at its north edge): with a metre counting 0.05 s, a way back
    # across the lane, 3.7 m deep into the disc seen, beat one along the edge 0.8 m
    # deep for touching 0.1 s later, and the robot met the forklift
    extent = max((d.extent for d in discs), default=0.0)
    score = np.where(tier == 1, -50.0 + np.minimum(seen_gaps, extent) + 0.05 * cos, score)
    score = np.where(tier == 2, -100.0 + np.minimum(seen_contact, horizon_s)
                     + depth_s_per_m * np.maximum(seen_gaps, -10.0), score)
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
    return Escape(toward(p, tgt, vmax, amax), float(gaps[k]), kinds[k], tgt.copy())


def toward(p: Array, target: Array, vmax: float, amax: float) -> Array:
    """The velocity command of :func:`rollout_targets` at ``p``: straight at ``target``,
    as fast as stopping there (at 80 % of ``amax``) allows."""
    d = target - p
    dist = float(np.linalg.norm(d))
    sp = min(vmax, math.sqrt(2.0 * amax * 0.8 * max(dist - 0.05, 0.0)))
    return np.asarray(d / max(dist, 1e-9) * sp, dtype=float)


def going_on(
    p: Array, v: Array, path_ahead: Array | None, vmax: float, amax: float,
    horizon_s: float, dt: float = 0.1, cap: float = math.inf,
) -> Array:
    """Positions ``(steps, 2)`` over ``horizon_s`` if the robot goes on along its path
    (without one, brakes): :func:`rollout_path`."""
    steps = max(round(horizon_s / dt), 1)
    path = p[None] if path_ahead is None or len(path_ahead) == 0 else path_ahead
    return rollout_path(p, v, path, vmax, amax, dt, steps, cap)


def nominal_gap(
    p: Array, v: Array, path_ahead: Array | None, discs: list[Disc], own_radius: float,
    vmax: float, amax: float, horizon_s: float, dt: float = 0.1, cap: float = math.inf,
) -> float:
    """Smallest predicted gap if the robot goes on along its path (without one, brakes)."""
    traj = going_on(p, v, path_ahead, vmax, amax, horizon_s, dt, cap)
    return float(min_gap(traj[None], discs, own_radius, dt)[0])


@dataclass(frozen=True)
class Cones:
    """Every sensor of one sweep, returns or none: mount points and axes ``(S, 2)``,
    half-angles, ranges (``inf``: nothing within ``max_range``), range noise (one
    standard deviation) and the farthest range, ``(S,)`` each."""

    origins: Array
    axes: Array
    half_angle: Array
    ranges: Array
    sigma: Array
    max_range: Array

    @staticmethod
    def from_sweep(sweep: Sweep) -> Cones:
        """The ultrasonic ring's cones, then the infrared beams (half-angle 0)."""
        scans = (sweep.ultrasonic, sweep.infrared)
        ranges = np.concatenate([s.ranges for s in scans])
        far = np.concatenate([np.full(len(s.ranges), s.max_range) for s in scans])
        frac = np.concatenate([np.full(len(s.ranges), s.noise_frac) for s in scans])
        return Cones(
            origins=np.vstack([s.origins for s in scans]),
            axes=np.vstack([s.directions for s in scans]),
            half_angle=np.concatenate([np.full(len(s.ranges), s.half_angle) for s in scans]),
            ranges=ranges,
            sigma=np.maximum(np.where(np.isfinite(ranges), ranges, far) * frac, 0.05),
            max_range=far,
        )

    @staticmethod
    def of_hits(sweep: Sweep) -> npt.NDArray[np.intp]:
        """For each return of ``sweep.hits()``, the index of its sensor here."""
        us, ir = sweep.ultrasonic.ranges, sweep.infrared.ranges
        return np.concatenate(
            [np.flatnonzero(np.isfinite(us)), len(us) + np.flatnonzero(np.isfinite(ir))]
        )

    def subset(self, keep: npt.NDArray[np.bool_]) -> Cones:
        return Cones(self.origins[keep], self.axes[keep], self.half_angle[keep],
                     self.ranges[keep], self.sigma[keep], self.max_range[keep])

    def nearest(self, centres: Array, radii: Array) -> Array:
        """Distance ``(N, S)`` along each sensor to the nearest point of the disc
        ``centres[n]`` ``radii[n]`` within its cone (``inf`` where the disc misses it)."""
        return self.nearest_grid(centres, np.asarray(radii, dtype=float)[:, None])[:, 0]

    def nearest_grid(self, centres: Array, radii: Array) -> Array:
        """As :meth:`nearest`, ``(N, R, S)``, for every centre with every one of
        ``radii`` (``(R,)``, or ``(N, R)`` per centre)."""
        rel = centres[:, None, None, :] - self.origins[None, None, :, :]  # (N, 1, S, 2)
        r = np.asarray(radii, dtype=float)
        r = (r[None, :] if r.ndim == 1 else r)[:, :, None]  # (N or 1, R, 1)
        return nearest_on_discs(rel, r, self.axes, self.half_angle)


#: object radii a sighting's disc is fitted over, metres
FIT_RADII = (0.3, 0.6, 1.0, 1.5, 2.0, 2.5)


def fit_disc(
    cones: Cones, members: npt.NDArray[np.intp], start: Array, viewer: Array,
    step_m: float = 0.2, cap: float = 4.0, radii: Sequence[float] = FIT_RADII,
) -> tuple[Array, Array, float] | None:
    """Where a disc must lie to give this sweep's readings: centre, covariance and
    radius of the object that the sensors ``members`` saw, ``None`` if no disc near
    ``start`` (the returns' centre) explains them.

    Every sensor, returns or none, bounds the object: none of its cone lies nearer
    than what the sensor read (or than its range, if it read nothing), and the
    sensors that saw it read the nearest point of it in their cones. A sonar that
    sees an object its neighbours do not puts it inside its own cone, which is far
    more than a return placed on the cone's axis says. The disc's centre lies behind
    the face the sensors saw. Each hypothesis (a grid of centres around ``start``,
    from just before the face to the largest radius behind it, times ``radii``) is
    weighed by the readings' likelihood, each sensor's term capped at ``cap``
    standard deviations; the centre and radius are the weighted means, the
    centre's covariance the weighted spread. One sonar's return alone fits a small
    disc at the face about as well as a large one behind it: the face's range is
    sure, the depth behind it is not, and the covariance says so."""
    los = start - viewer
    dist = float(np.linalg.norm(los))
    if dist < 1e-6 or len(members) == 0:
        return None
    u = los / dist
    n = np.array([-u[1], u[0]])
    rmax = max(radii)
    along = np.arange(-0.4, rmax + 0.5 + 1e-9, step_m)
    across = np.arange(-3.0, 3.0 + 1e-9, step_m)
    aa, cc = np.meshgrid(along, across, indexing="ij")
    grid = start + aa.reshape(-1, 1) * u + cc.reshape(-1, 1) * n
    rs = np.asarray(radii, dtype=float)
    centres = np.repeat(grid, len(rs), axis=0)
    rad = np.tile(rs, len(grid))
    # only the sensors whose cones reach the searched region can tell hypotheses apart
    mid = grid.mean(axis=0)
    reach = float(np.linalg.norm(grid - mid, axis=1).max()) + rmax
    keep = np.isfinite(cones.nearest(mid[None], np.array([reach]))[0])
    keep[members] = True
    cones = cones.subset(keep)
    members = np.searchsorted(np.flatnonzero(keep), members)
    d = cones.nearest_grid(grid, rs).reshape(len(centres), -1)
    read = np.where(np.isfinite(cones.ranges), cones.ranges, cones.max_range)
    sig = cones.sigma[None, :]
    # nothing of the object nearer than any sensor read
    closer = np.clip((read[None, :] - d) / sig, 0.0, cap)
    cost = np.sum(closer**2, axis=1)
    # the sensors that saw it read its nearest point
    far = d[:, members] - read[None, members]
    far = np.where(np.isfinite(far), np.clip(far / sig[:, members], 0.0, cap), cap)
    cost += np.sum(far**2, axis=1)
    best = float(cost.min())
    if best > 2.0 * len(members) + 4.0:
        return None
    w = np.exp(-(cost - best) / 2.0)
    w /= w.sum()
    c = w @ centres
    e = centres - c
    cov = (e * w[:, None]).T @ e + np.eye(2) * step_m**2 / 12.0
    return c, cov, float(w @ rad)


#: points across a sonar's cone where the object behind a return may lie
ARC_SAMPLES = 7


def _arcs(hits: Hits) -> Array:
    """``(K, ARC_SAMPLES, 2)``: where on each return's arc (its range, across its cone)
    the object behind it may lie."""
    frac = np.linspace(-1.0, 1.0, ARC_SAMPLES)
    base = np.arctan2(hits.directions[:, 1], hits.directions[:, 0])
    ang = base[:, None] + hits.half_angle[:, None] * frac[None, :]
    return np.stack([hits.origins[:, None, 0] + hits.ranges[:, None] * np.cos(ang),
                     hits.origins[:, None, 1] + hits.ranges[:, None] * np.sin(ang)], axis=-1)


@dataclass
class FreeSpace:
    """Where the last sweeps saw nothing, and what they saw.

    A sensor's free space is its cone (a narrow beam's line, ``beam_width_m`` either
    side) from its mount out to what it read, less ``sigmas`` standard deviations of its
    noise and ``margin_m``; out to its range where it read nothing. The object
    behind a return lies somewhere on the return's arc (its range, across its
    cone). Motion shows two ways (:meth:`moving`): the object came into space an
    earlier sweep saw free (every place on its arc lay there), or an object seen
    near it earlier has left (every place on that earlier arc is free now). A
    static object's surface never lies in free space, however the robot drives
    round it and however its returns shift across a wide cone's face. What a sweep
    saw counts once it is ``min_age_s`` old; it is kept ``memory_s``."""

    memory_s: float = 1.0
    min_age_s: float = 0.15
    margin_m: float = 0.3
    sigmas: float = 3.0
    beam_width_m: float = 0.02
    #: how near a return an earlier one that has left shows it moves, metres
    left_near_m: float = 2.0
    _sweeps: deque[tuple[float, Cones, Array]] = field(default_factory=deque)

    def add(self, t: float, cones: Cones, hits: Hits | None = None) -> None:
        """A sweep's cones, and the returns of it to watch (``hits``)."""
        arcs = _arcs(hits) if hits is not None and len(hits) else np.zeros((0, ARC_SAMPLES, 2))
        self._sweeps.append((t, cones, arcs))
        while self._sweeps and self._sweeps[0][0] < t - self.memory_s:
            self._sweeps.popleft()

    def _free(self, points: Array, cones: list[Cones]) -> npt.NDArray[np.bool_]:
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        if not cones or len(pts) == 0:
            return np.zeros(len(pts), dtype=bool)
        origins = np.vstack([c.origins for c in cones])
        axes = np.vstack([c.axes for c in cones])
        tan_h = np.tan(np.concatenate([c.half_angle for c in cones]))
        read = np.concatenate([np.where(np.isfinite(c.ranges), c.ranges, c.max_range)
                               for c in cones])
        sigma = np.concatenate([c.sigma for c in cones])
        free_to = read - self.sigmas * sigma - self.margin_m
        v = pts[:, None, :] - origins[None, :, :]  # (N, S, 2)
        along = v[:, :, 0] * axes[None, :, 0] + v[:, :, 1] * axes[None, :, 1]
        perp = np.abs(v[:, :, 0] * axes[None, :, 1] - v[:, :, 1] * axes[None, :, 0])
        width = np.where(tan_h > 0, along * tan_h[None, :], self.beam_width_m)
        inside = (along > 0) & (perp <= width + 1e-6)
        inside &= np.hypot(v[:, :, 0], v[:, :, 1]) < free_to[None, :]
        return np.asarray(inside.any(axis=1), dtype=bool)

    def covers(self, points: Array, t: float) -> npt.NDArray[np.bool_]:
        """Which ``points`` ``(N, 2)`` lay in the free space of a sweep at least
        ``min_age_s`` before ``t``."""
        return self._free(points, [c for ts, c, _ in self._sweeps if ts <= t - self.min_age_s])

    @staticmethod
    def _whole_arc(
        free: npt.NDArray[np.bool_], can: npt.NDArray[np.bool_]
    ) -> npt.NDArray[np.bool_]:
        """Per arc ``(K, A)``: every place where an object can be is free, and one can."""
        return np.asarray((free | ~can).all(axis=1) & can.any(axis=1), dtype=bool)

    def moving(
        self, hits: Hits, cones: Cones, t: float,
        possible: Callable[[Array], npt.NDArray[np.bool_]] | None = None,
    ) -> npt.NDArray[np.bool_]:
        """For each return of ``hits`` (of the sweep ``cones`` at ``t``): does it show
        motion? Places where no object can be (``possible`` false, such as within
        the known obstacles) are left out of every arc."""
        k = len(hits.ranges)
        if k == 0 or not self._sweeps:
            return np.zeros(k, dtype=bool)

        def can(pts: Array) -> npt.NDArray[np.bool_]:
            flat = pts.reshape(-1, 2)
            ok = np.ones(len(flat), dtype=bool) if possible is None else possible(flat)
            return np.asarray(ok, dtype=bool).reshape(pts.shape[:-1])

        arcs = _arcs(hits)
        entered = self._whole_arc(self.covers(arcs.reshape(-1, 2), t).reshape(k, -1), can(arcs))
        old = [a for ts, _, a in self._sweeps if ts <= t - self.min_age_s and len(a)]
        if old:
            before = np.concatenate(old)
            gone = self._whole_arc(
                self._free(before.reshape(-1, 2), [cones]).reshape(len(before), -1),
                can(before))
            if gone.any():
                left = before[gone, ARC_SAMPLES // 2]
                d = np.hypot(hits.points[:, None, 0] - left[None, :, 0],
                             hits.points[:, None, 1] - left[None, :, 1]).min(axis=1)
                entered |= d <= self.left_near_m
        return entered

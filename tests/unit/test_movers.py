"""Moving-object tracks and the way out of their motion (robots/movers.py)."""

from __future__ import annotations

import numpy as np
from shapely.geometry import Point, Polygon

from nrobotic.robots.movers import (
    Disc,
    MoverTracks,
    Sighting,
    escape,
    min_gap,
    nominal_gap,
    return_covariances,
    rollout_targets,
)


def test_track_velocity_fitted_over_several_sweeps() -> None:
    rng = np.random.default_rng(3)
    tracks = MoverTracks(memory_s=1.0)
    for k in range(12):
        t = 0.1 * k
        noise = rng.normal(0.0, 0.3, 2)
        tracks.update(t, [(10.0 + 3.0 * t + noise[0], 5.0 + noise[1], 0.5)])
    (trk,) = tracks.tracks
    assert trk.known
    assert abs(trk.velocity[0] - 3.0) < 0.8 and abs(trk.velocity[1]) < 0.8


def test_track_forgotten_after_memory_and_far_jump_is_a_new_track() -> None:
    tracks = MoverTracks(memory_s=0.5)
    tracks.update(0.0, [(0.0, 0.0, 0.3)])
    tracks.update(0.1, [(5.0, 0.0, 0.3)])  # beyond the gate: not the same object
    assert len(tracks.tracks) == 2
    tracks.update(1.0, [])
    assert tracks.tracks == []


def test_escape_leaves_the_line_of_a_head_on_object() -> None:
    p, v = np.array([0.0, 0.0]), np.array([3.0, 0.0])
    path = np.array([[0.0, 0.0], [40.0, 0.0]])
    disc = [Disc(12.0, 0.0, -3.0, 0.0, 2.0)]
    assert nominal_gap(p, 3.0, path, disc, 0.8, 5.0, 2.0, 3.0) < 0  # going on would hit it
    room = Polygon([(-20, -20), (40, -20), (40, 20), (-20, 20)])

    def free(pts: np.ndarray) -> np.ndarray:
        return np.array([room.contains(Point(x, y)) for x, y in pts])

    out = escape(p, v, path, disc, free, 0.8, 5.0, 2.0, 1.0)
    assert out.kind == "aside" and out.gap > 0
    assert abs(out.command[1]) > abs(out.command[0])  # sideways, not on along the line


def test_escape_stays_in_free_space() -> None:
    # a wall just south: the way out is north
    p, v = np.array([0.0, 0.0]), np.array([0.0, 0.0])
    disc = [Disc(8.0, -0.5, -3.0, 0.0, 1.5)]
    south_wall = Polygon([(-20, -1.0), (40, -1.0), (40, -10), (-20, -10)])

    def free(pts: np.ndarray) -> np.ndarray:
        return np.array([south_wall.distance(Point(x, y)) > 0.8 for x, y in pts])

    out = escape(p, v, None, disc, free, 0.8, 5.0, 2.0, 1.0)
    assert out.command[1] > 0


def test_kalman_track_pins_the_line_of_sight_speed_despite_sonar_spread() -> None:
    """An object coming head-on at 3 m/s, seen by sonar only: its range is sure to a few
    centimetres, its bearing to metres. The filter gets the approach speed right in well
    under a second, and the cross speed does not run away with the lateral scatter."""
    rng = np.random.default_rng(5)
    tracks = MoverTracks(memory_s=1.0)
    d = np.array([[1.0, 0.0]])  # line of sight along +x from a robot at the origin
    for k in range(8):
        t = 0.1 * k
        r = 12.0 - 3.0 * t
        lateral = rng.uniform(-1.0, 1.0) * r * np.tan(np.radians(15))
        cov = return_covariances(d, np.array([r]), np.array([0.02 * r]),
                                 np.array([np.radians(15)]))[0]
        tracks.update(t, [Sighting(r + rng.normal(0, 0.02 * r), lateral, 0.5, cov)])
    (trk,) = tracks.tracks
    assert abs(trk.velocity[0] + 3.0) < 0.6
    assert abs(trk.velocity[1]) < 3.0
    # its uncertainty says which way it is sure: along the line of sight
    assert trk.cov[2, 2] < trk.cov[3, 3]


def test_escape_puts_other_robots_first() -> None:
    """The way out of a moving object's path that another robot is driving into is not
    taken while one that keeps clear of every robot exists."""
    p, v = np.array([0.0, 0.0]), np.array([3.0, 0.0])
    path = np.array([[0.0, 0.0], [40.0, 0.0]])
    mover = [Disc(12.0, 0.0, -3.0, 0.0, 2.0)]
    room = Polygon([(-20, -20), (40, -20), (40, 20), (-20, 20)])

    def free(pts: np.ndarray) -> np.ndarray:
        return np.array([room.contains(Point(x, y)) for x, y in pts])

    alone = escape(p, v, path, mover, free, 0.8, 5.0, 2.0, 1.0)
    assert alone.kind == "aside" and alone.target is not None
    side = 1.0 if alone.target[1] > 0 else -1.0
    # a robot coming down (or up) to where that way out leads
    robot = [Disc(3.0, side * 8.0, 0.0, -side * 2.0, 1.0)]
    out = escape(p, v, path, mover, free, 0.8, 5.0, 2.0, 1.0, robots=robot)
    assert out.target is not None and out.target[1] * side < 0
    traj = rollout_targets(p, v, out.target[None], 5.0, 2.0, 0.1, 40)
    assert min_gap(traj, robot, 0.8, 0.1)[0] >= 0.2


def test_neighbouring_sonar_cones_give_one_sighting_centred_by_the_infrared() -> None:
    from nrobotic.robots.agent import _clusters

    # one object 10 m ahead seen by two neighbouring cones (their centres 5 m apart)
    # and one infrared beam; a separate object far off
    pts = np.array([[10.0, -2.5], [10.0, 2.5], [9.8, 0.4], [30.0, 30.0]])
    dirs = pts / np.linalg.norm(pts, axis=1)[:, None]
    rng = np.linalg.norm(pts, axis=1)
    half = np.radians([15.0, 15.0, 0.0, 15.0])
    covs = return_covariances(dirs, rng, np.where(half > 0, 0.02, 0.005) * rng, half)
    seen = _clusters(pts, 3.0, np.ones(4, dtype=bool), 0.3, covs, rng * np.tan(half))
    assert len(seen) == 2
    near = min(seen, key=lambda s: s.x)
    # across the line of sight the beam decides; along it, every return's range counts
    assert abs(near.y - 0.4) < 0.3 and 9.7 < near.x < 10.4

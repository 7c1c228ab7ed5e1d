"""Moving-object tracks and the way out of their motion (robots/movers.py)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Point, Polygon

from nrobotic.bus import MemoryBus
from nrobotic.config import ManualClock
from nrobotic.keys import Keys
from nrobotic.messages import MoversMsg, MoverTrack, decode, encode
from nrobotic.planner.scenario import parse_scenario
from nrobotic.platform.recorder import model_for_key
from nrobotic.robots.agent import AgentOptions, RobotAgent
from nrobotic.robots.movers import (
    Disc,
    Escape,
    MoverTracks,
    Sighting,
    Track,
    escape,
    min_gap,
    nominal_gap,
    return_covariances,
    rollout_path,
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
    assert nominal_gap(p, v, path, disc, 0.8, 5.0, 2.0, 3.0) < 0  # going on would hit it
    room = Polygon([(-20, -20), (40, -20), (40, 20), (-20, 20)])

    def free(pts: np.ndarray) -> np.ndarray:
        return np.array([room.contains(Point(x, y)) for x, y in pts])

    out = escape(p, v, path, disc, free, 0.8, 5.0, 2.0, 1.0)
    assert out.kind == "aside" and out.gap > 0
    assert abs(out.command[1]) > abs(out.command[0])  # sideways, not on along the line


def test_an_escape_that_cannot_keep_clear_puts_the_contact_off_the_longest() -> None:
    """In an aisle too narrow to let a big object by, with that object coming head-on
    (its disc as large as an uncertain track makes it), every way out touches it
    within the horizon. The least bad is to flee back along the aisle, which puts the
    contact off longest, not to brake or drive on towards the object (whose smallest
    gap can look no worse, every candidate being caught)."""
    p, v = np.array([0.0, 0.0]), np.array([-3.0, 0.0])
    path = np.array([[0.0, 0.0], [-40.0, 0.0]])
    disc = [Disc(-14.0, 0.0, 3.0, 0.0, 4.0, grow=0.15)]
    aisle = Polygon([(-60, -1.2), (60, -1.2), (60, 1.2), (-60, 1.2)])

    def free(pts: np.ndarray) -> np.ndarray:
        return np.asarray(shapely.contains_xy(aisle, pts[:, 0], pts[:, 1]), dtype=bool)

    out = escape(p, v, path, disc, free, 0.8, 5.0, 2.0, 1.0, horizon_s=6.0)
    assert out.gap < 0  # nothing keeps clear
    assert out.kind == "aside" and out.target is not None and out.target[0] > 4.0
    assert out.command[0] > 0  # back the way it came


def test_gaps_and_first_contact_of_trajectories_against_a_disc() -> None:
    """A disc of radius 2 coming at 3 m/s at a robot (radius 0.8) 12 m off: standing,
    the robot is touched when the gap of 9.2 m has closed, after 3.1 s (the first
    0.1 s step at or after it); fleeing at the disc's speed it never is."""
    from nrobotic.robots.movers import gaps_and_contact

    t = 0.1 * np.arange(1, 61)
    stand = np.zeros((60, 2))
    flee = np.column_stack([3.0 * t, np.zeros(60)])
    gaps, contact = gaps_and_contact(np.stack([stand, flee]), [Disc(-12.0, 0.0, 3.0, 0.0, 2.0)],
                                     0.8, 0.1)
    assert contact[0] == pytest.approx(3.1) and gaps[0] == pytest.approx(-2.8)  # through it
    assert np.isinf(contact[1]) and gaps[1] == pytest.approx(9.2)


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


def test_a_second_disc_overlapping_a_sure_track_is_a_part_of_its_object() -> None:
    """A forklift tracked over three sweeps, then a sweep that sees its face and, beside
    it, a piece of its side fitted as a disc of its own that overlaps it by 1.4 m
    (traced in warehouse6: such a second track, its velocity not known, was taken as
    coming at the robot, and a robot getting out of the forklift's way turned back and
    forth between ways out until it stood in the way). Two solid objects cannot overlap:
    the piece starts no track. A second object clear of the first does, and so does
    the piece when the overlap allowed is unbounded."""
    def run(overlap_m: float, side: tuple[float, float, float]) -> MoverTracks:
        tracks = MoverTracks(memory_s=1.0, overlap_m=overlap_m)
        for k in range(4):
            t = 0.1 * k
            seen = [Sighting(20.0 + 0.3 * k, 36.0, 2.0, np.eye(2) * 0.04)]
            if k == 3:
                seen.append(Sighting(*side, np.eye(2) * 0.04))
            tracks.update(t, seen)
        tracks.update(0.4, [Sighting(21.2, 36.0, 2.0, np.eye(2) * 0.04)])
        return tracks

    piece = (21.5, 39.4, 3.2)  # 3.4 m off the forklift's centre, radii 2.0 + 3.2
    assert len(run(0.5, piece).tracks) == 1
    assert len(run(math.inf, piece).tracks) == 2
    other = (21.5, 42.0, 1.5)  # 6 m off: clear of it
    assert len(run(0.5, other).tracks) == 2


def test_a_sure_track_unseen_for_three_sweeps_holds_off_no_new_track() -> None:
    """Where an object turns back, its old track drifts on unseen while the object's
    sightings fall outside its gate: a sighting overlapping it starts a track once the
    old one went unseen over three sweeps (0.3 s), and not before."""
    def after(unseen_s: float) -> list[int]:
        tracks = MoverTracks(memory_s=1.0)
        for k in range(4):
            tracks.update(0.1 * k, [Sighting(20.0 + 0.3 * k, 36.0, 2.0, np.eye(2) * 0.04)])
        t = 0.3 + unseen_s
        c = tracks.tracks[0].at(t)
        tracks.update(t, [Sighting(float(c[0]), 39.0, 2.0, np.eye(2) * 0.04)])
        return [k.hits for k in tracks.tracks]

    assert after(0.2) == [4]  # a piece of it: no track of its own, nor a match
    assert after(0.4) == [4, 1]


def test_a_fitted_tracks_size_is_not_blown_up_by_a_group_the_fit_cannot_explain() -> None:
    """A forklift fitted at 1.5 m, then one sweep's returns of it and of a shelf's
    corner beside it, linked into one group no disc explains (its radius the returns'
    spread, 5.8 m; traced in warehouse6, where the whole main aisle then seemed
    taken and the escape flipped between ways out). The track keeps the size its
    fits gave; a track never fitted takes the spread, as before."""
    tracks = MoverTracks(memory_s=1.0)
    face = np.array([0.0, 0.0])
    for k in range(3):
        tracks.update(0.1 * k, [Sighting(20.0 - 0.3 * k, 0.0, 1.5, np.eye(2) * 0.04,
                                         face=face, face_cov=np.eye(2) * 0.01)])
    tracks.update(0.3, [Sighting(19.2, 3.0, 5.8, np.eye(2) * 2.0)])
    (trk,) = tracks.tracks
    assert trk.radius < 2.0, trk.radius
    unfitted = MoverTracks(memory_s=1.0)
    for k in range(3):
        unfitted.update(0.1 * k, [Sighting(20.0 - 0.3 * k, 0.0, 1.5, np.eye(2) * 0.04)])
    unfitted.update(0.3, [Sighting(19.2, 3.0, 5.8, np.eye(2) * 2.0)])
    assert unfitted.tracks[0].radius >= 5.8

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


def _agent_pair(
    obstacles: list[dict[str, Any]] | None = None,
) -> tuple[RobotAgent, MemoryBus, ManualClock]:
    """Robot "a" on an open floor (or with ``obstacles``), and a bus on which robot
    "b" can speak."""
    scn = parse_scenario({
        "name": "open", "bounds": [0, 0, 60, 20], "obstacles": obstacles or [],
        "robots": [{"id": "a", "start": [10, 10], "radius": 0.5, "max_speed": 3.0},
                   {"id": "b", "start": [50, 18], "radius": 0.5, "max_speed": 3.0}],
    })
    bus, clock, keys = MemoryBus(), ManualClock(), Keys()
    agent = RobotAgent(bus, scn, scn.fleet()[0], keys, clock, AgentOptions())
    agent.start()
    return agent, bus, clock


def _share(bus: MemoryBus, clock: ManualClock, x: float, y: float, vx: float, vy: float,
           age_s: float = 0.0, sigma_v: float = 0.3) -> None:
    cov = np.diag([0.05, 0.05, sigma_v**2, sigma_v**2]).reshape(-1).tolist()
    msg = MoversMsg(stamp_ns=clock.now_ns(), seq=1, robot_id="b", movers=[
        MoverTrack(x=x, y=y, vx=vx, vy=vy, radius=1.0, cov=cov,
                   seen_ns=clock.now_ns() - round(age_s * 1e9), hits=20)])
    bus.put(Keys().movers("b"), encode(msg))


def test_shared_track_is_kept_clear_of_before_this_robot_sees_it() -> None:
    agent, bus, clock = _agent_pair()
    try:
        clock.advance(2.0)
        assert agent._mover_discs() == []
        _share(bus, clock, 30.0, 10.0, -3.0, 0.0, age_s=0.5)
        (disc,) = agent._mover_discs()
        # the sender's state moved on by its velocity to now, with its own velocity
        assert disc.x == pytest.approx(28.5) and disc.vx == pytest.approx(-3.0)
        # too old: dropped
        clock.advance(agent.opts.shared_mover_memory_s)
        assert agent._mover_discs() == []
    finally:
        agent.stop()


def test_an_object_not_known_yet_in_a_lane_drives_along_it() -> None:
    """Its velocity not known yet, an object is taken to come straight at the robot;
    standing in a lane in a corridor, it drives along the lane instead: the way that
    comes nearer when its range surely falls and the line of sight runs along the
    lane, else either way. A place along the lane ahead of it, off the line to the
    robot, is then predicted to be reached. In an open hall it may turn anywhere."""
    # a corridor 4 m wide between a wall (y 14-16, x 14-50) and the floor's north edge
    wall = {"id": "wall", "polygon": [[14, 14], [50, 14], [50, 16], [14, 16]]}
    for obstacles, corridor in (([wall], True), ([], False)):
        agent, _, clock = _agent_pair(obstacles)
        try:
            _check_lane_guess(agent, clock, corridor)
        finally:
            agent.stop()


def _check_lane_guess(agent: RobotAgent, clock: ManualClock, corridor: bool) -> None:
    clock.advance(1.0)
    t = agent.sim_s()
    # 8 m up and 8 m along from the robot at (10, 10), driving west at 3 m/s
    trk = Track(1.0, np.array([18.0, 18.0, -3.0, 0.0]), np.diag([0.05, 0.05, 4.0, 4.0]),
                t, t, hits=2, face_state=np.array([17.3, 17.3, -3.0, 0.0]),
                face_cov=np.diag([0.05, 0.05, 0.04, 0.04]))
    agent.tracks.tracks.append(trk)
    speed = agent.opts.mover_speed
    (plain,) = agent._mover_discs()
    assert not plain.sure and plain.also == ()
    assert (plain.vx, plain.vy) == pytest.approx((-speed / 2**0.5, -speed / 2**0.5))
    for x in np.arange(8.0, 30.0, 1.0):
        agent.lanes.add(float(x), 18.0, 3.0, 0.0, 1.0)
    (disc,) = agent._mover_discs()
    if not corridor:
        assert disc == plain
        return
    assert (disc.vx, disc.vy) == pytest.approx((-speed, 0.0)) and disc.also == ()
    ahead = np.repeat(np.array([[9.0, 18.0]]), 40, axis=0)[None]
    assert min_gap(ahead, [plain], 0.5, 0.1)[0] > 1.0
    assert min_gap(ahead, [disc], 0.5, 0.1)[0] < 0.0
    # its range not surely falling: either way along the lane
    trk.face_state[2] = -1.0
    trk.face_cov[2:, 2:] = np.diag([4.0, 4.0])
    (either,) = agent._mover_discs()
    ways = sorted([(either.vx, either.vy), *either.also])
    assert np.allclose(ways, [(-speed, 0.0), (speed, 0.0)])
    # out of the lane: straight at the robot
    trk.state[:2] = trk.face_state[:2] = (18.0, 13.0)
    trk.face_state[2] = -3.0
    trk.face_cov[2:, 2:] = np.diag([0.04, 0.04])
    (off,) = agent._mover_discs()
    assert off.also == () and off.vx < -2.0 and off.vy < -1.0


def test_a_known_object_crossing_the_line_of_sight_is_not_taken_to_stand() -> None:
    """The face an object turns to a wide cone keeps to the cone's axis, so the face
    of one crossing the line of sight seems to stand; a known track whose centre
    surely moves is still fled from, one whose motion is not sure is left to the
    blocking-object rule."""
    agent, _, clock = _agent_pair()
    try:
        clock.advance(1.0)
        t = agent.sim_s()
        # 8 m east of the robot at (10, 10), crossing north at 3 m/s, its face still
        trk = Track(1.0, np.array([18.0, 10.0, 0.0, 3.0]), np.diag([0.05, 0.05, 0.25, 0.25]),
                    t, t, hits=8, face_state=np.array([17.2, 10.0, 0.1, 0.0]),
                    face_cov=np.diag([0.05, 0.05, 0.04, 0.04]))
        agent.tracks.tracks.append(trk)
        assert trk.known
        (disc,) = agent._mover_discs()
        assert disc.sure and (disc.vx, disc.vy) == pytest.approx((0.0, 3.0))
        # its centre's motion not sure (1.2 m/s, give or take 0.8): standing, by its face
        trk.state[3] = 1.2
        trk.cov[2:, 2:] = np.diag([0.64, 0.64])
        assert trk.known
        assert agent._mover_discs() == []
    finally:
        agent.stop()


def test_a_known_object_in_a_corridors_lane_drives_along_it() -> None:
    """A known track driving within 45 degrees of a lane in a corridor drives along
    the lane at its speed, whatever its heading across it; in an open hall, or
    heading more across the lane than along it, its own velocity stands."""
    wall = {"id": "wall", "polygon": [[14, 14], [50, 14], [50, 16], [14, 16]]}
    for obstacles, corridor in (([wall], True), ([], False)):
        agent, _, clock = _agent_pair(obstacles)
        try:
            clock.advance(1.0)
            t = agent.sim_s()
            # in the lane along y = 18, driving east, its heading 17 degrees south of it
            trk = Track(1.0, np.array([18.0, 18.0, 4.4, -1.36]),
                        np.diag([0.05, 0.05, 0.35, 0.35]), t, t, hits=8)
            agent.tracks.tracks.append(trk)
            for x in np.arange(8.0, 30.0, 1.0):
                agent.lanes.add(float(x), 18.0, 3.0, 0.0, 1.0)
            (disc,) = agent._mover_discs()
            speed = float(np.hypot(4.4, -1.36))
            if corridor:
                assert (disc.vx, disc.vy) == pytest.approx((speed, 0.0))
                assert disc.spread == 0.0 and disc.sure
            else:
                assert (disc.vx, disc.vy) == pytest.approx((4.4, -1.36)) and disc.spread > 0
            # heading more across than along the lane: its own velocity
            trk.state[2:] = (1.0, -3.0)
            (disc,) = agent._mover_discs()
            assert (disc.vx, disc.vy) == pytest.approx((1.0, -3.0))
        finally:
            agent.stop()


def test_shared_track_on_this_robot_itself_is_ignored() -> None:
    """Another robot that took this robot for a moving object: not an object to flee."""
    agent, bus, clock = _agent_pair()
    try:
        clock.advance(1.0)
        _share(bus, clock, 10.2, 10.0, 0.0, 0.0 + 0.6)
        assert agent._mover_discs() == []
    finally:
        agent.stop()


def test_shared_known_track_stands_in_for_an_own_unsure_one() -> None:
    """This robot's own new track of the object (velocity unknown: assumed to come at
    it) gives way to the other robot's track of it, whose velocity is known."""
    agent, bus, clock = _agent_pair()
    try:
        clock.advance(1.0)
        t = agent.sim_s()
        agent.tracks.update(t, [Sighting(20.0, 10.5, 1.0)])
        (own,) = agent._mover_discs()
        assert own.vx == pytest.approx(-agent.opts.mover_speed, rel=0.05)  # assumed
        _share(bus, clock, 20.0, 10.0, 0.0, 2.5)  # crossing, not approaching
        (disc,) = agent._mover_discs()
        assert disc.vx == pytest.approx(0.0) and disc.vy == pytest.approx(2.5)
        # with sharing off the robot keeps its own guess
        agent.opts = agent.opts.model_copy(update={"share_movers": False})
        (disc,) = agent._mover_discs()
        assert disc.vx == pytest.approx(-agent.opts.mover_speed, rel=0.05)
    finally:
        agent.stop()


def test_agent_publishes_the_tracks_it_knows() -> None:
    agent, bus, clock = _agent_pair()
    got: list[MoversMsg] = []
    h = bus.subscribe(Keys().movers("a"), lambda _k, p: got.append(decode(MoversMsg, p)))
    try:
        for k in range(6):
            clock.advance(0.1)
            t = agent.sim_s()
            agent.tracks.update(t, [Sighting(30.0 - 0.3 * k, 10.0, 1.0, np.eye(2) * 0.01)])
            agent._publish_movers(t)
        assert got, "no movers message"
        last = got[-1].movers[0]
        assert last.vx == pytest.approx(-3.0, abs=0.8) and last.hits == 6
        # out of sight: one empty message, then silence
        n = len(got)
        for _ in range(3):
            clock.advance(0.1)
            agent.tracks.update(agent.sim_s(), [])
            agent._publish_movers(agent.sim_s())
        assert len(got) == n + 1 and got[-1].movers == []
    finally:
        h.undeclare()
        agent.stop()


def test_movers_key_is_recorded_with_its_model() -> None:
    assert model_for_key(Keys().movers("r1")) is MoversMsg


def test_escape_prefers_to_end_out_of_a_way() -> None:
    """An object coming head-on, a little above the robot's line: left to itself the
    robot dodges below; told that below is in the way of something (``prefer_end``),
    it ends above instead, as long as that also keeps clear."""
    p, v = np.array([0.0, 0.0]), np.array([0.0, 0.0])
    disc = [Disc(10.0, 0.4, -3.0, 0.0, 1.5)]

    def free(pts: np.ndarray) -> np.ndarray:
        return np.ones(len(pts), dtype=bool)

    plain = escape(p, v, None, disc, free, 0.5, 3.0, 2.0, 1.0)
    assert plain.target is not None and plain.target[1] < 0
    above = escape(p, v, None, disc, free, 0.5, 3.0, 2.0, 1.0,
                   prefer_end=lambda q: q[:, 1] > 0.5)
    assert above.target is not None and above.target[1] > 0.5 and above.gap > 0


def test_escape_outruns_an_object_from_behind_in_a_corridor() -> None:
    """In a corridor 3 m wide, open far ahead, an object comes from behind at 3 m/s;
    the robot, standing, reaches 5 m/s. Every place to stop within 8 m is caught
    within the horizon; driving on at full speed is not, and the way on is free until
    the robot could stop."""
    p, v = np.array([20.0, 0.0]), np.array([0.0, 0.0])
    disc = [Disc(14.0, 0.0, 3.0, 0.0, 1.0)]

    def free(pts: np.ndarray) -> np.ndarray:
        return np.asarray((np.abs(pts[:, 1]) <= 1.0) & (pts[:, 0] >= 0) & (pts[:, 0] <= 200))

    out = escape(p, v, None, disc, free, 0.5, 5.0, 2.0, 1.0)
    assert out.kind == "aside" and out.gap > 0
    assert out.target is not None and out.target[0] > 40
    # with a wall 18 m ahead a dash has no room to stop beyond the horizon: none is taken
    def walled(pts: np.ndarray) -> np.ndarray:
        return free(pts) & (pts[:, 0] <= 38.0)

    out = escape(p, v, None, disc, walled, 0.5, 5.0, 2.0, 1.0)
    assert out.target is None or out.target[0] < 38


def test_a_sighting_of_a_wide_face_is_no_surer_than_part_of_its_width() -> None:
    """Precise infrared returns spread over a 3 m face: the face is sure, its centre is
    not, since the part the beams catch shifts from sweep to sweep. A track of an object
    standing still, caught on one end of its face and then the other, does not take
    that shift for a velocity it knows."""
    from nrobotic.robots.agent import _clusters

    def sighting(ys: list[float]) -> Sighting:
        pts = np.array([[10.0, y] for y in ys])
        dirs = pts / np.linalg.norm(pts, axis=1)[:, None]
        rng = np.linalg.norm(pts, axis=1)
        covs = return_covariances(dirs, rng, 0.005 * rng, np.zeros(len(pts)))
        (s,) = _clusters(pts, 3.0, np.ones(len(pts), dtype=bool), 0.3, covs,
                         np.zeros(len(pts)), viewer=np.zeros(2))
        return s

    s = sighting([-1.5, -0.5, 0.5, 1.5])
    # across the line of sight (y) at least the floor; along it (x) the ranges decide
    assert s.cov[1, 1] >= (0.3 * (s.radius - 0.3)) ** 2 - 1e-9 and s.cov[0, 0] < 0.01
    tracks = MoverTracks(memory_s=1.0)
    for k in range(12):
        tracks.update(0.1 * k, [sighting([-1.5, -0.5, 0.5] if k % 4 < 2 else [-0.5, 0.5, 1.5])])
    (trk,) = tracks.tracks
    assert not (trk.known and float(np.linalg.norm(trk.velocity)) >= 0.5)


def test_gap_counts_the_motion_turned_by_its_spread() -> None:
    """An object heading past the robot, its heading known to ``spread`` only: the
    gap is the smaller one of the headings turned that much to either side."""
    traj = np.tile(np.array([5.0, 3.0]), (1, 40, 1))  # standing at (5, 3) for 4 s
    sure = min_gap(traj, [Disc(10.0, 0.0, -3.0, 0.0, 1.0)], 0.5, 0.1)
    fan = min_gap(traj, [Disc(10.0, 0.0, -3.0, 0.0, 1.0, spread=1.5)], 0.5, 0.1)
    assert sure[0] == pytest.approx(1.5, abs=0.05)
    assert fan[0] < sure[0] - 1.0


def test_escape_does_not_run_into_a_tracked_object_standing_still() -> None:
    """A pallet the robot took for a moving object (its track is known and still) is
    somewhere the escape does not end or pass, even though the map is free there."""
    agent, _bus, clock = _agent_pair()
    try:
        clock.advance(1.0)
        t0 = agent.sim_s()
        for k in range(12):  # the still object up and behind, where the robot would flee
            agent.tracks.update(t0 + 0.1 * k, [Sighting(6.5, 13.5, 1.0, np.eye(2) * 0.01)])
        clock.advance(1.1)
        (still,) = agent.tracks.tracks
        assert still.known and float(np.linalg.norm(still.velocity)) < 0.5
        # something coming fast from the right, a little below the robot's line
        discs = [Disc(16.0, 9.6, -4.0, 0.0, 1.0, sure=True)]
        out = agent.mover_keep_out(discs=discs)
        assert out is not None and out.target is not None
        reach = still.radius + agent.opts.mover_extent + agent.radius
        assert float(np.linalg.norm(out.target - still.at(agent.sim_s()))) >= reach
    finally:
        agent.stop()


def test_escape_is_not_closed_by_the_returns_of_the_moving_object_itself() -> None:
    """The returns of the object bearing down on the robot lie next to it: they close no
    way out (the object moves on, and its disc counts it), so the robot gets away rather
    than standing in front of it."""
    agent, _bus, clock = _agent_pair()
    try:
        clock.advance(1.0)
        disc = Disc(12.4, 10.0, -3.0, 0.0, 2.0, sure=True)
        face = np.array([[10.4, 10.0 + dy] for dy in (-0.6, -0.3, 0.0, 0.3, 0.6)])
        agent._last_hits = face  # its face, within the robot's reach of where it stands
        out = agent.mover_keep_out(discs=[disc])
        assert out is not None and out.kind == "aside"
        assert float(np.linalg.norm(out.command)) > 1.0
    finally:
        agent.stop()


def test_when_estimated_objects_close_every_way_out_the_latest_returns_still_count() -> None:
    """Objects estimated off the map all round the robot (the trail of a moving object's
    returns can be taken for some) close every way out: the returns of its latest sweep
    still keep it from driving into what they show (a hidden pallet, traced)."""
    agent, _bus, clock = _agent_pair()
    try:
        clock.advance(1.0)
        agent.robot.vx = 2.0  # braking alone would take it a metre on, into the ring
        disc = Disc(16.0, 10.0, -3.0, 0.0, 1.0, sure=True)
        ring = Point(10.0, 10.0).buffer(1.5).difference(Point(10.0, 10.0).buffer(0.9))
        assert isinstance(ring, Polygon)
        agent._objects = [ring]
        agent._last_hits = np.zeros((0, 2))
        blind = agent.mover_keep_out(discs=[disc])
        assert blind is not None and blind.target is not None
        # returns where that way out ends
        agent._last_hits = blind.target + 0.3 * np.array([[0.0, 0.0], [0.5, 0.0], [0.0, 0.5]])
        agent._escape_target = None
        out = agent.mover_keep_out(discs=[disc])
        assert out is not None and out.target is not None and out.kind != "none"
        assert float(np.min(np.hypot(*(agent._last_hits - out.target).T))) > agent.radius
    finally:
        agent.stop()


def _escape_gap_to(agent: RobotAgent, out: Escape, poly: Polygon) -> float:
    """How far the motion towards ``out``'s place keeps off ``poly``, less the radius."""
    assert out.target is not None
    v = np.array([agent.robot.vx, agent.robot.vy])
    traj = rollout_targets(agent.position, v, out.target[None], agent.spec.max_speed,
                           agent.spec.max_accel, 0.1, 40)[0]
    return float(shapely.distance(poly, shapely.points(traj)).min()) - agent.radius


def _fleeing_past(poly: Polygon) -> tuple[float, float]:
    """Robot "a" at (10, 10), ``poly`` reported as sensed, a moving object coming from
    the east: how far its way out keeps off ``poly`` (less its radius), and its margin."""
    agent, _bus, clock = _agent_pair()
    try:
        clock.advance(1.0)
        agent._put = lambda key, msg: None  # type: ignore[method-assign]
        agent._report(poly, stopped=False)
        agent._last_hits = np.zeros((0, 2))
        out = agent.mover_keep_out(discs=[Disc(16.0, 10.0, -3.0, 0.0, 1.0, sure=True)])
        assert out is not None and out.kind == "aside"
        return _escape_gap_to(agent, out, poly), agent.opts.escape_margin
    finally:
        agent.stop()


def test_an_escape_keeps_a_margin_off_an_object_whose_outline_is_an_estimate() -> None:
    """An object the robot sensed is only as big as its outline as estimated (short of
    a hidden pallet's corner by 0.2 m, traced): the way out keeps ``escape_margin`` more
    off it where there is room (here: past its corner at 1 cm, without it); standing
    nearer than that, the robot still gets out, keeping what it has less 5 cm."""
    gap, margin = _fleeing_past(Polygon.from_bounds(9.69, 11.55, 13.08, 15.15))  # north-east
    assert gap >= margin - 0.02
    gap, _ = _fleeing_past(Polygon.from_bounds(4.0, 10.6, 16.0, 12.0))  # 0.1 m off its disc
    assert gap >= 0.05 - 0.01


def test_a_brake_right_after_an_escape_keeps_to_the_free_space() -> None:
    """Braking along its motion would take the robot past its radius off a wall: right
    after an escape it stops steered towards the place the escape was heading for; with
    room to stop along its motion, or later, it just brakes."""
    agent, _bus, clock = _agent_pair()
    try:
        clock.advance(1.0)
        agent._put = lambda key, msg: None  # type: ignore[method-assign]
        agent._report(Polygon.from_bounds(0.0, 19.0, 60.0, 20.0), stopped=False)  # a wall
        agent.robot.x, agent.robot.y = 10.0, 17.8  # 0.7 m from it
        agent._brake_to = (np.array([14.0, 17.8]), agent.sim_s() + 3.0)
        agent.robot.vx, agent.robot.vy = 1.0, 2.0  # would stop a metre on, past y = 18.5
        cmd = agent.brake()
        assert cmd[0] > 0.0 and abs(cmd[1]) < 1e-9  # along the wall, towards the place
        assert float(np.linalg.norm(cmd)) < agent.robot.speed  # and slowing down
        agent.robot.vx, agent.robot.vy = 1.0, 0.3  # room to stop along its motion
        assert np.array_equal(agent.brake(), np.zeros(2))
        agent.robot.vx, agent.robot.vy = 1.0, 2.0
        clock.advance(3.5)  # the escape ended long ago
        assert np.array_equal(agent.brake(), np.zeros(2)) and agent._brake_to is None
    finally:
        agent.stop()


def test_escape_passes_near_an_unexplained_return_rather_than_stand_still() -> None:
    """When every way out, braking too, passes near some return the map does not explain
    (a wide cone's return can lie a metre off a shelf's face), the robot still gets out
    of the way: its map's free space is the last word."""
    agent, _bus, clock = _agent_pair()
    try:
        clock.advance(1.0)
        disc = Disc(16.0, 10.0, -2.0, 0.0, 1.0, sure=True)
        ring = 10.0 + 0.45 * np.column_stack([np.cos(np.linspace(0, 6.2, 24)),
                                             np.sin(np.linspace(0, 6.2, 24))])
        agent._last_hits = ring  # all round the robot, far from the object
        out = agent.mover_keep_out(discs=[disc])
        assert out is not None and out.kind == "aside"
    finally:
        agent.stop()


def test_cone_nearest_point_matches_dense_ray_casting() -> None:
    """``Cones.nearest``: the nearest point of a disc within a cone, as a fan of
    thousands of rays over the cone finds it."""
    from nrobotic.robots.groundtruth import Scene
    from nrobotic.robots.movers import Cones
    from nrobotic.robots.sensors import cast_rays

    rng = np.random.default_rng(5)
    half = np.radians([15.0, 15.0, 0.0, 40.0])
    ang = rng.uniform(-np.pi, np.pi, 4)
    axes = np.column_stack([np.cos(ang), np.sin(ang)])
    cones = Cones(np.zeros((4, 2)), axes, half, np.full(4, np.inf), np.full(4, 0.1),
                  np.full(4, 50.0))
    for _ in range(40):
        c = rng.uniform(-8, 8, 2)
        r = float(rng.uniform(0.3, 2.5))
        got = cones.nearest(c[None], np.array([r]))[0]
        for k in range(4):
            offs = np.linspace(-half[k], half[k], 4001) if half[k] > 0 else np.zeros(1)
            a = ang[k] + offs
            d = cast_rays(np.zeros((len(a), 2)), np.column_stack([np.cos(a), np.sin(a)]),
                          Scene(np.zeros((0, 4)), np.array([[c[0], c[1], r]])))
            want = float(d.min())
            if np.isfinite(want):
                assert got[k] == pytest.approx(want, abs=0.02)
            else:
                assert not np.isfinite(got[k])


def _sweep_of_disc(centre: tuple[float, float], radius: float, theta: float = 0.0):  # type: ignore[no-untyped-def]
    from nrobotic.robots.groundtruth import Scene
    from nrobotic.robots.sensors import InfraredOptions, SensorSuite, UltrasonicOptions

    suite = SensorSuite(UltrasonicOptions(range_scale=2.0), InfraredOptions(range_scale=2.0),
                        mount_radius=0.8, noise=False)
    return suite.sweep((0.0, 0.0, theta), Scene(np.zeros((0, 4)),
                                                np.array([[*centre, radius]])))


def test_disc_fit_places_the_centre_behind_the_face_within_the_cones_that_saw_it() -> None:
    """A forklift-sized disc 8 m off, seen by sonar cones only: the returns lie on its
    face, on their cones' axes; the fit puts the centre behind the face, where every
    cone's reading (those that read nothing included) allows it."""
    from nrobotic.robots.movers import Cones, fit_disc

    for centre in [(8.0, 0.3), (6.0, -2.5)]:
        sweep = _sweep_of_disc(centre, 2.0, theta=0.4)
        hits = sweep.hits()
        assert len(hits) >= 2
        naive = hits.points.mean(axis=0)
        fitted = fit_disc(Cones.from_sweep(sweep), Cones.of_hits(sweep), naive, np.zeros(2))
        assert fitted is not None
        c, cov, r = fitted
        err = float(np.linalg.norm(c - centre))
        assert err < 0.6 and err < 0.5 * float(np.linalg.norm(naive - centre))
        assert 1.3 < r < 2.5
        assert float(np.sqrt(np.linalg.eigvalsh(cov)[-1])) < 1.0
    # seen by one cone only: the face's range is sure, the depth behind it is not
    centre = np.array([-3.0, 7.0])
    sweep = _sweep_of_disc((-3.0, 7.0), 2.0, theta=0.4)
    assert len(sweep.hits()) == 1
    fitted = fit_disc(Cones.from_sweep(sweep), Cones.of_hits(sweep), sweep.hits().points[0],
                      np.zeros(2))
    assert fitted is not None
    c, cov, r = fitted
    u = centre / np.linalg.norm(centre)
    assert float(np.linalg.norm(c)) - r == pytest.approx(float(np.linalg.norm(centre)) - 2.0,
                                                         abs=0.4)
    assert abs(float(u[0] * c[1] - u[1] * c[0])) < 1.0  # across the line of sight
    assert float(u @ cov @ u) > 0.1  # along it, the unknown depth


def test_a_track_of_an_object_driving_past_does_not_veer_towards_the_robot() -> None:
    """A forklift drives past 3.5 m beside the robot at 3 m/s. Its returns slide round
    its face as it goes by (the face turned to the robot is first its front, then its
    side), which a track of the returns' centres takes for motion towards the robot;
    fitted discs keep the track's sideways speed small."""
    from nrobotic.robots.agent import _clusters
    from nrobotic.robots.movers import Cones, fit_disc

    def track(fit: bool) -> float:
        tracks = MoverTracks(memory_s=1.0)
        worst = 0.0
        for k in range(24):
            t = 0.15 * k
            sweep = _sweep_of_disc((-5.0 + 3.0 * t, 3.5), 2.0)
            hits = sweep.hits()
            covs = return_covariances(hits.directions, hits.ranges, hits.sigma + 0.02,
                                      hits.half_angle)
            cones, idx = Cones.from_sweep(sweep), Cones.of_hits(sweep)

            def refine(m, c, cones=cones, idx=idx):  # type: ignore[no-untyped-def]
                return fit_disc(cones, np.unique(idx[m]), c, np.zeros(2))

            tracks.update(t, _clusters(hits.points, 3.0, np.ones(len(hits), dtype=bool), 0.3,
                                       covs, hits.ranges * np.tan(hits.half_angle),
                                       viewer=np.zeros(2), refine=refine if fit else None))
            for trk in tracks.tracks:
                if trk.known:
                    worst = max(worst, abs(float(trk.velocity[1])))
        return worst

    assert track(fit=True) < 1.0
    assert track(fit=False) > 2.0


def _motion_flags(poses, discs_at, polys, keep):  # type: ignore[no-untyped-def]
    """Per sweep (10 Hz, noisy sensors): returns flagged moving, returns kept."""
    from nrobotic.robots.groundtruth import Scene, polygon_edges
    from nrobotic.robots.movers import Cones, FreeSpace
    from nrobotic.robots.sensors import InfraredOptions, SensorSuite, UltrasonicOptions

    suite = SensorSuite(UltrasonicOptions(range_scale=3.2), InfraredOptions(range_scale=3.2),
                        mount_radius=0.8, seed=1)
    edges = np.vstack([polygon_edges(p) for p in polys])
    free = FreeSpace()
    out = []
    for k, pose in enumerate(poses):
        t = k * 0.1
        sweep = suite.sweep(pose, Scene(edges, np.array(discs_at(t), dtype=float).reshape(-1, 3)))
        hits = sweep.hits()
        hits = hits.subset(keep(hits.points, t))
        cones = Cones.from_sweep(sweep)
        moving = free.moving(hits, cones, t)
        free.add(t, cones, hits)
        out.append((int(moving.sum()), len(hits)))
    return out


def test_a_static_object_driven_past_or_at_shows_almost_no_motion() -> None:
    """A pallet nobody mapped, driven past at 3 and 5 m/s and driven at: its returns
    slide over its faces and across the wide cones, new ones every sweep; none of
    its faces ever lay in space a sweep saw free, so few returns show motion (a
    group of returns counts as moving from 30 % of them)."""
    from shapely.geometry import box

    hall, pallet = box(0, 0, 120, 72), box(29, 18, 33, 22)

    def near(pts: np.ndarray, t: float) -> np.ndarray:
        return np.array([pallet.distance(Point(*p)) < 1.5 for p in pts], dtype=bool)

    runs = [
        [(10 + 3.0 * k * 0.1, 14.7, 0.0) for k in range(100)],
        [(10 + 5.0 * k * 0.1, 15.7, 0.0) for k in range(60)],
        [(5 + 4.0 * k * 0.1, 20.0, 0.0) for k in range(55)],
    ]
    for poses in runs:
        flags = _motion_flags(poses, lambda t: [], [pallet, hall], near)
        moving, seen = sum(m for m, _ in flags), sum(n for _, n in flags)
        assert seen > 50
        assert moving <= 0.03 * seen


def test_an_object_coming_head_on_or_driving_away_shows_motion() -> None:
    """A forklift-sized disc at 3 m/s: coming at a standing robot, its returns lie
    where earlier sweeps saw nothing; driving away in front of a robot following it,
    the places it was seen are free now. Either way its returns show motion within
    half a second of it being seen."""
    from shapely.geometry import box

    hall = box(0, 0, 120, 72)

    def run(poses: list[tuple[float, float, float]], x0: float, v: float):  # type: ignore[no-untyped-def]
        def at(t: float) -> list[list[float]]:
            return [[x0 + v * t, 36.0, 2.0]]

        def near(pts: np.ndarray, t: float) -> np.ndarray:
            return np.hypot(pts[:, 0] - (x0 + v * t), pts[:, 1] - 36.0) < 3.0

        return _motion_flags(poses, at, [hall], near)

    coming = run([(10.0, 36.0, 0.0)] * 60, 40.0, -3.0)
    leaving = run([(10.0 + 2.0 * k * 0.1, 36.0, 0.0) for k in range(60)], 15.0, 3.0)
    for flags in (coming, leaving):
        seen = [k for k, (_, n) in enumerate(flags) if n]
        assert seen
        later = [flags[k] for k in seen if k >= seen[0] + 5]
        assert later and all(m >= 0.5 * n for m, n in later)


def test_keeping_to_a_path_that_turns_back_first_brakes_the_robot_the_other_way() -> None:
    """The robot drives south at 3 m/s; its new path leads north. Going on along it, the
    robot first brakes 2.25 m further south, into the way of a disc crossing there:
    the gap says so (a rollout that set off north at once would keep 0.7 m)."""
    p, v = np.array([0.0, 0.0]), np.array([0.0, -3.0])
    path = np.array([[0.0, 0.0], [0.0, 20.0]])
    traj = rollout_path(p, v, path, 5.0, 2.0, 0.1, 40)
    assert traj[:20, 1].min() < -2.1 and traj[-1, 1] > 2.0  # south first, then north
    disc = [Disc(-10.0, -2.5, 5.0, 0.0, 1.0)]
    assert nominal_gap(p, v, path, disc, 0.8, 5.0, 2.0, 4.0) < 0
    # with no path at all the robot brakes where it goes
    assert nominal_gap(p, v, None, disc, 0.8, 5.0, 2.0, 4.0) < 0
    still = np.zeros(2)
    assert nominal_gap(p, still, path, disc, 0.8, 5.0, 2.0, 4.0) > 0.5


def test_keeping_to_a_path_is_no_faster_than_its_cap() -> None:
    p, v = np.zeros(2), np.zeros(2)
    path = np.array([[0.0, 0.0], [50.0, 0.0]])
    traj = rollout_path(p, v, path, 5.0, 2.0, 0.1, 40, cap=1.5)
    steps = np.linalg.norm(np.diff(traj, axis=0), axis=1) / 0.1
    assert steps.max() <= 1.5 + 1e-9 and traj[-1, 0] > 5.0


def test_an_escape_short_of_the_full_margin_keeps_clear_of_the_seen_object() -> None:
    """A robot crossing a main aisle northwards meets a forklift coming along it, its
    disc 1.8 m bigger than the part seen (as warehouse6 seed 18 r3 did). Every place to
    stop within the horizon touches that disc; stepping back out of the forklift's way
    (south, where its way does not go) would still take the robot into the forklift as
    it brakes, while fleeing east along the aisle keeps clear of it (and, at full speed
    all the horizon, of the whole disc). The escape flees, and the true forklift passes
    clear."""
    shelves = shapely.union_all([shapely.box(68, 10, 74, 32), shapely.box(68, 40, 74, 62),
                                 shapely.box(84, 10, 90, 32), shapely.box(84, 40, 90, 62)])
    grown = shelves.buffer(0.8)
    shapely.prepare(grown)

    def free(q: np.ndarray) -> np.ndarray:
        return ~shapely.contains_xy(grown, q[:, 0], q[:, 1])

    p, v = np.array([83.2, 33.9]), np.array([0.7, 2.3])
    seen, extent = 2.3, 1.8
    d = Disc(76.4, 36.0, 2.8, 0.1, seen + extent, 0.15, 1e9, True, 0.3, extent)
    way = LineString([(d.x, d.y), (d.x + 8 * d.vx, d.y + 8 * d.vy)]).buffer(d.radius + 0.2)

    def out_of_way(q: np.ndarray) -> np.ndarray:
        return ~shapely.dwithin(way, shapely.points(q), 0.8)

    path = np.array([[83.2, 33.9], [83.5, 40.0], [82.0, 60.0]])
    out = escape(p, v, path, [d], free, 0.8, 5.0, 2.0, 1.0, horizon_s=4.0,
                 prefer_end=out_of_way)
    assert out.target is not None and out.target[0] > p[0] + 3.0
    traj = rollout_targets(p, v, out.target[None], 5.0, 2.0, 0.1, 40)[0]
    t = 0.1 * np.arange(1, 41)
    forklift = np.column_stack([76.9 + 3.0 * t, np.full_like(t, 36.0)])
    assert (np.linalg.norm(traj - forklift, axis=1) - 2.0 - 0.8).min() > 0.2


def test_when_every_way_out_touches_the_latest_contact_beats_ending_out_of_the_way() -> None:
    """A robot in warehouse6's main aisle, a forklift 6 m east coming at it, another
    robot 11 m west (warehouse6 r1, traced). The forklift's way (its disc, 1.8 m bigger
    than the part seen) covers the whole aisle and every way out touches that disc;
    the only one ending out of the way leads south-east past the forklift's front.
    Ending out of the way counts only among ways out that keep clear of the part
    seen: the robot flees west and north instead, and the true forklift passes clear
    (the way past its front met it, 1.0 m deep)."""
    shelves = shapely.union_all([shapely.box(x, y, x + 6, y + 22)
                                 for x in (36, 52, 68) for y in (10, 40)])
    grown = shelves.buffer(0.8)
    shapely.prepare(grown)

    def free(q: np.ndarray) -> np.ndarray:
        return ~shapely.contains_xy(grown, q[:, 0], q[:, 1])

    p, v = np.array([56.31, 36.08]), np.array([-1.25, 0.18])
    extent = 1.8
    d = Disc(62.7, 35.8, -3.3, 0.0, 2.2 + extent, 0.15, 1e9, True, 0.3, extent)
    way = LineString([(d.x, d.y), (d.x + 8 * d.vx, d.y + 8 * d.vy)]).buffer(d.radius + 0.2)

    def out_of_way(q: np.ndarray) -> np.ndarray:
        return ~shapely.dwithin(way, shapely.points(q), 0.8)

    robots = [Disc(45.5, 36.6, 0.1, -0.3, 1.0, 1.0, 2.0)]
    out = escape(p, v, None, [d], free, 0.8, 5.0, 2.0, 1.0, horizon_s=4.0,
                 prefer_end=out_of_way, robots=robots)
    assert out.target is not None and out.target[0] < p[0], out
    traj = rollout_targets(p, v, out.target[None], 5.0, 2.0, 0.1, 40)[0]
    t = 0.1 * np.arange(1, 41)
    forklift = np.column_stack([63.18 - 3.0 * t, np.full_like(t, 36.0)])
    assert (np.linalg.norm(traj - forklift, axis=1) - 2.0 - 0.8).min() > 0.5

def test_an_escape_keeps_to_free_space_between_the_steps_of_its_rollout() -> None:
    """Random rooms of posts (discs grown by the robot's radius) round a fast robot,
    with an object coming at it: the way out chosen, rolled out at the agent's 20 Hz
    control tick, cuts no post by more than a centimetre (the escape rolls out at 0.1
    s steps, half a metre at 5 m/s, and checking only the steps let the chord between
    two free ones cut a post by up to 3 cm)."""
    rng = np.random.default_rng(7)
    worst = np.inf
    reach = 0.8 + 0.05
    for _ in range(150):
        posts = rng.uniform(-6.0, 6.0, (14, 2))
        posts = posts[np.linalg.norm(posts, axis=1) > 1.6]

        def free(q: np.ndarray, posts: np.ndarray = posts) -> np.ndarray:
            d = np.linalg.norm(q[:, None, :] - posts[None], axis=2)
            return np.asarray((d > reach).all(axis=1))

        ang = rng.uniform(0, 2 * np.pi)
        u = np.array([np.cos(ang), np.sin(ang)])
        mover = [Disc(8 * u[0], 8 * u[1], -3 * u[0], -3 * u[1], 2.0)]
        out = escape(np.zeros(2), 5.0 * u, None, mover, free, 0.8, 5.0, 2.0, 1.0)
        if out.target is None:
            continue
        ticks = rollout_targets(np.zeros(2), 5.0 * u, out.target[None], 5.0, 2.0, 0.05, 80)[0]
        d = np.linalg.norm(ticks[:, None, :] - posts[None], axis=2).min() - reach
        worst = min(worst, float(d))
    assert worst > -0.01


def test_escape_when_every_way_touches_counts_how_deep_as_well_as_how_soon() -> None:
    """Traced in an open-loop replay of a warehouse6 launch: the robot at the main
    aisle's north edge, the forklift 4.7 m off coming along the aisle, another robot
    behind in the aisle; every way out touches the forklift's disc (grown for what
    nobody saw). The way out kept from before ran back across the aisle, 3.7 m deep
    into the disc seen, and beat a stop along the edge, 0.8 m deep, for touching 0.1 s
    later (with a metre of depth counting 0.05 s). A metre counts as much as a
    second now: the robot keeps to the edge."""
    p, v = np.array([57.2, 37.46]), np.array([-1.1, 1.6])
    forklift = [Disc(61.9, 35.8, -2.7, 0.0, 4.58, 0.15, 1e9, True, 0.0, 1.8)]
    behind = [Disc(47.3, 35.5, 1.5, 0.5, 1.0, 1.0, 2.0)]
    back_across = np.array([56.07, 34.22])

    def aisle(q: np.ndarray) -> np.ndarray:
        return np.asarray((q[:, 1] >= 32.8) & (q[:, 1] <= 39.2)
                          & (q[:, 0] >= 10) & (q[:, 0] <= 110))

    def way_out(depth_s_per_m: float) -> Escape:
        return escape(p, v, None, forklift, aisle, 0.8, 5.0, 2.0, 1.0, horizon_s=4.0,
                      keep=back_across, robots=behind, depth_s_per_m=depth_s_per_m)

    out = way_out(1.0)
    assert out.target is not None and out.target[1] > 38.0  # along the north edge
    assert out.gap > -3.0
    old = way_out(0.05)
    assert old.target is not None and np.allclose(old.target, back_across)
    assert old.gap < out.gap - 2.0

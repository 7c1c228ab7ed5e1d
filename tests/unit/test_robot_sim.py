"""Ground truth, simulated sensors, object estimates and kinematics of the robot agent."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Point, Polygon

from nrobotic.planner.scenario import Scenario, parse_scenario
from nrobotic.robots.estimate import EstimatorOptions, ObjectEstimator, blocks_path
from nrobotic.robots.groundtruth import GroundTruth, Scene, polygon_edges
from nrobotic.robots.kinematics import (
    FollowerOptions,
    HolonomicRobot,
    PathFollower,
    stopping_distance,
)
from nrobotic.robots.sensors import (
    Hits,
    InfraredArray,
    SensorSuite,
    UltrasonicOptions,
    UltrasonicRing,
    cast_cones,
    cast_rays,
)


def _scenario(**fields: object) -> Scenario:
    return parse_scenario({"name": "sim", "bounds": [0, 0, 30, 30], **fields})


def _ray(angle: float) -> np.ndarray:
    return np.array([[math.cos(angle), math.sin(angle)]])


# -- ray casting ---------------------------------------------------------------------


def test_ray_against_a_square_is_exact() -> None:
    square = Polygon([(12, 9), (14, 9), (14, 11), (12, 11)])
    scene = Scene(polygon_edges(square), np.zeros((0, 3)))
    origin = np.array([[10.0, 10.0]])
    assert cast_rays(origin, _ray(0.0), scene)[0] == pytest.approx(2.0, abs=1e-12)
    angle = math.atan(0.25)  # meets the near side at y = 10.5
    assert cast_rays(origin, _ray(angle), scene)[0] == pytest.approx(
        2.0 / math.cos(angle), abs=1e-12
    )
    assert math.isinf(cast_rays(origin, _ray(math.pi), scene)[0])  # looking away

    # the same through the sensors, noise off: a sensor on the rim reads from the rim
    suite = SensorSuite(mount_radius=0.25, noise=False)
    sweep = suite.sweep((10.0, 10.0, 0.0), scene)
    ahead = int(np.argmin(np.abs(sweep.infrared.bearings)))
    assert sweep.infrared.ranges[ahead] == pytest.approx(1.75, abs=1e-12)
    assert sweep.infrared.ranges_from_center[ahead] == pytest.approx(2.0, abs=1e-12)
    assert sweep.ultrasonic.ranges[0] == pytest.approx(1.75, abs=1e-12)


def test_ray_against_a_circle_is_exact_not_its_polygon() -> None:
    sc = _scenario(obstacles=[{"circle": {"center": [15, 11], "radius": 2}}])
    truth = GroundTruth(sc, walls=False)
    scene = truth.scene(0.0)
    assert len(scene.edges) == 0 and len(scene.circles) == 1
    origin = np.array([[10.0, 10.0]])
    # the ray y = 10 meets the circle at x = 15 - sqrt(2² - 1²)
    assert cast_rays(origin, _ray(0.0), scene)[0] == pytest.approx(5 - math.sqrt(3), abs=1e-12)
    assert math.isinf(cast_rays(origin, _ray(math.pi / 2), scene)[0])
    assert cast_rays(np.array([[15.0, 11.5]]), _ray(0.3), scene)[0] == 0.0  # inside


@pytest.mark.parametrize("seed", range(5))
def test_casting_against_the_near_part_of_a_scene_reads_the_same_within_reach(
        seed: int) -> None:
    rng = np.random.default_rng(seed)
    starts = rng.uniform(0, 30, (60, 2))
    edges = np.hstack([starts, starts + rng.uniform(-4, 4, (60, 2))])
    circles = np.column_stack([rng.uniform(0, 30, (15, 2)), rng.uniform(0.2, 2, 15)])
    scene = Scene(edges, circles)
    for x, y in rng.uniform(0, 30, (10, 2)):
        reach = float(rng.uniform(1, 8))
        near = scene.near(x, y, reach)
        assert len(near.edges) < len(scene.edges)  # it leaves something out
        origins = np.array([x, y]) + rng.uniform(-0.3, 0.3, (50, 2))
        ang = rng.uniform(0, 2 * math.pi, 50)
        dirs = np.column_stack([np.cos(ang), np.sin(ang)])
        full = cast_rays(origins, dirs, scene)
        cut = cast_rays(origins, dirs, near)
        within = full <= reach - 0.3
        assert np.array_equal(full[within], cut[within])
        assert (cut[~within] > reach - 0.3).all()


def test_walls_return_echoes_and_max_range_gives_inf() -> None:
    sc = _scenario()
    ring = UltrasonicRing(mount_radius=0.0)
    near_wall = ring.measure((28.0, 15.0, 0.0), GroundTruth(sc).scene(0.0))
    assert near_wall.ranges[0] == pytest.approx(2.0, abs=1e-9)
    centre = ring.measure((15.0, 15.0, 0.0), GroundTruth(sc).scene(0.0))
    assert np.isinf(centre.ranges).all()  # every wall beyond the 5 m range
    assert len(centre.hits()) == 0


def test_cone_sees_an_object_off_axis_that_a_ray_misses() -> None:
    bearing, dist, radius = math.radians(10.0), 2.0, 0.1
    obj = [10 + dist * math.cos(bearing), 10 + dist * math.sin(bearing), radius]
    scene = Scene(np.zeros((0, 4)), np.array([obj]))
    pose = (10.0, 10.0, 0.0)
    assert math.isinf(cast_rays(np.array([pose[:2]]), _ray(0.0), scene)[0])
    ring = UltrasonicRing().measure(pose, scene)  # sensor 0 looks along the heading
    ir = InfraredArray().measure(pose, scene)
    assert np.isfinite(ring.ranges[0])
    assert ring.ranges[0] == pytest.approx(dist - radius, abs=1e-9)  # the ray at +10°
    assert np.isinf(ir.ranges).all()
    hits = ring.hits()
    assert len(hits) == 1 and hits.half_angle[0] == pytest.approx(math.radians(15.0))
    # the point estimate is on the cone's axis; the object lies on its arc
    assert hits.points[0] == pytest.approx([10 + ring.ranges[0], 10.0])


def test_a_cone_reads_the_nearest_point_anywhere_across_it() -> None:
    """Random squares, rotated boxes and discs round random cones: the exact cone
    reads what the densest fan of rays reads (and never more), also for a corner
    that pokes between the rays of a seven-ray fan."""
    rng = np.random.default_rng(3)
    for _ in range(60):
        polys = [shapely.affinity.rotate(
            shapely.geometry.box(*(c := rng.uniform(-8, 8, 2)), *(c + rng.uniform(0.2, 4, 2))),
            float(rng.uniform(0, 90)), origin="centroid") for _ in range(3)]
        edges = np.vstack([polygon_edges(p) for p in polys])
        circles = np.column_stack([rng.uniform(-8, 8, (2, 2)), rng.uniform(0.1, 2, 2)])
        scene = Scene(edges, circles)
        origins = rng.uniform(-2, 2, (5, 2))
        ang = rng.uniform(-np.pi, np.pi, 5)
        half = float(rng.uniform(0.05, 0.5))
        got = cast_cones(origins, np.column_stack([np.cos(ang), np.sin(ang)]), half, scene)
        offs = np.linspace(-half, half, 2001)
        for k in range(5):
            a = ang[k] + offs
            dense = cast_rays(np.repeat(origins[k][None], len(a), axis=0),
                              np.column_stack([np.cos(a), np.sin(a)]), scene).min()
            if np.isfinite(dense):
                assert got[k] <= dense + 1e-9
                assert got[k] == pytest.approx(dense, abs=0.02)
            else:
                assert not np.isfinite(got[k])
    # a corner 4 m off pointing at the sensor, between two rays of a seven-ray fan
    # (5 degrees apart: at -2.5 and +2.5 degrees)
    corner = Polygon([(4.0, 0.0), (5.0, 0.7), (6.0, 0.0), (5.0, -0.7)])
    pose = (0.0, 0.0, math.radians(2.5))
    scene = Scene(polygon_edges(corner), np.zeros((0, 3)))
    fan = UltrasonicRing(UltrasonicOptions(exact_cone=False)).measure(pose, scene).ranges[0]
    exact = UltrasonicRing().measure(pose, scene).ranges[0]
    assert exact == pytest.approx(4.0, abs=1e-6) and fan > exact + 0.2


def test_noise_is_seeded_and_scales_with_range() -> None:
    sc = _scenario(obstacles=[{"polygon": [[12, 0], [13, 0], [13, 30], [12, 30]]}])
    scene = GroundTruth(sc).scene(0.0)
    pose = (10.5, 15.0, 0.0)
    a = SensorSuite(seed=7).sweep(pose, scene)
    b = SensorSuite(seed=7).sweep(pose, scene)
    c = SensorSuite(seed=8).sweep(pose, scene)
    assert np.array_equal(a.ultrasonic.ranges, b.ultrasonic.ranges)
    assert not np.array_equal(a.ultrasonic.ranges, c.ultrasonic.ranges)
    exact = SensorSuite(noise=False).sweep(pose, scene).infrared.ranges
    ok = np.isfinite(exact)
    assert ok.any()
    assert np.abs(a.infrared.ranges[ok] - exact[ok]).max() < 5 * 0.005 * exact[ok].max()


# -- moving objects ------------------------------------------------------------------


def _mover(loop: bool, waypoints: list[list[int]], speed: float = 1.0) -> dict[str, object]:
    return {
        "id": "m",
        "circle": {"center": waypoints[0], "radius": 0.5},
        "waypoints": waypoints,
        "speed": speed,
        "loop": loop,
    }


def test_moving_obstacle_goes_back_and_forth() -> None:
    sc = _scenario(dynamic_obstacles=[_mover(False, [[2, 2], [6, 2]])])
    m = GroundTruth(sc).dynamic[0]
    other = GroundTruth(sc).dynamic[0]  # another process, the same clock
    for t, x in [(0.0, 2.0), (1.0, 3.0), (4.0, 6.0), (5.0, 5.0), (8.0, 2.0), (9.0, 3.0)]:
        assert m.position(t) == pytest.approx([x, 2.0])
        assert np.array_equal(m.position(t), other.position(t))
    assert m.period_s == pytest.approx(8.0)
    shape = GroundTruth(sc).at(5.0)[0]
    assert shape.centroid.distance(Point(5.0, 2.0)) < 1e-9
    # the ray caster sees the exact disc where it is now
    scene = GroundTruth(sc, walls=False).scene(5.0)
    assert scene.circles[-1] == pytest.approx([5.0, 2.0, 0.5])


def test_moving_obstacle_loops_round() -> None:
    square = [[2, 2], [4, 2], [4, 4], [2, 4]]
    sc = _scenario(dynamic_obstacles=[_mover(True, square)])
    m = GroundTruth(sc).dynamic[0]
    assert m.period_s == pytest.approx(8.0)
    for t, xy in [(1.0, (3, 2)), (3.0, (4, 3)), (7.0, (2, 3)), (8.0, (2, 2)), (9.5, (3.5, 2))]:
        assert m.position(t) == pytest.approx(xy)


def test_moving_polygon_edges_translate() -> None:
    poly = {"polygon": [[2, 2], [3, 2], [3, 3], [2, 3]], "waypoints": [[2, 2], [2, 12]]}
    sc = _scenario(dynamic_obstacles=[{**poly, "speed": 2.0}])
    truth = GroundTruth(sc, walls=False)
    scene = truth.scene(2.5)  # moved 5 m up: now [2, 3] x [7, 8]
    assert cast_rays(np.array([[2.5, 0.5]]), _ray(math.pi / 2), scene)[0] == pytest.approx(6.5)
    assert truth.at(2.5)[0].bounds == pytest.approx((2, 7, 3, 8))


# -- estimates -----------------------------------------------------------------------


def _drive_past(sc: Scenario, ys: float, seed: int = 3) -> ObjectEstimator:
    truth = GroundTruth(sc)
    suite = SensorSuite(mount_radius=0.3, seed=seed)
    est = ObjectEstimator(known=truth.known, bounds=sc.bounds)
    for k, x in enumerate(np.linspace(4.0, 26.0, 56)):
        t = 0.1 * k
        est.add(suite.detect((float(x), ys, 0.0), truth.scene(t)), t)
    return est


def test_estimates_find_a_hidden_square_and_not_the_known_ones() -> None:
    sc = _scenario(
        obstacles=[
            {"polygon": [[6, 12], [9, 12], [9, 14], [6, 14]]},
            {"circle": {"center": [22, 13], "radius": 1.5}},
        ],
        hidden_obstacles=[{"polygon": [[14, 12], [15.5, 12], [15.5, 13.5], [14, 13.5]]}],
    )
    truth = GroundTruth(sc)
    est = _drive_past(sc, ys=10.5)
    found = est.estimates()
    hidden = truth.hidden[0]
    assert found
    polys = [e.geometry() for e in found]
    assert all(p.is_valid and len(e.polygon) >= 3 for p, e in zip(polys, found, strict=True))
    on_it = shapely.union_all([p for p in polys if p.intersects(hidden)])
    # the robot saw the near side: the estimates cover it, with their margins
    near_side = LineString([(14, 12), (15.5, 12)])
    assert on_it.buffer(1e-9).covers(near_side)
    assert on_it.intersection(hidden).area > 0.5 * hidden.area
    for p in polys:
        for known in truth.known:
            assert not p.intersects(known)


def test_estimates_from_one_or_two_points_are_polygons() -> None:
    est = ObjectEstimator(options=EstimatorOptions(margin_m=0.2))
    for pts in ([[5.0, 5.0]], [[5.0, 5.0], [5.3, 5.0]]):
        est.clear()
        n = len(pts)
        hits = Hits(
            points=np.array(pts),
            ranges=np.full(n, 1.0),
            sigma=np.full(n, 0.005),
            half_angle=np.zeros(n),
            origins=np.array(pts) - [1.0, 0.0],
            directions=np.tile([1.0, 0.0], (n, 1)),
            sensor=("infrared",) * n,
        )
        assert est.add(hits, 0.0) == n
        (only,) = est.estimates()
        poly = only.geometry()
        assert poly.is_valid and len(only.polygon) >= 3 and only.points == n
        assert poly.contains(shapely.multipoints(pts))
        assert only.source_sensors == ("infrared",)
    est.prune(10.0)
    assert est.estimates() == []  # out of the time window


def test_estimates_are_made_again_whenever_the_kept_returns_change() -> None:
    """The estimates are kept between sweeps that change nothing, and follow every
    change: new returns, returns out of the window, forgotten or now on the map."""

    def hits_at(pts: list[list[float]]) -> Hits:
        n = len(pts)
        return Hits(
            points=np.array(pts), ranges=np.full(n, 1.0), sigma=np.full(n, 0.005),
            half_angle=np.zeros(n), origins=np.array(pts) - [1.0, 0.0],
            directions=np.tile([1.0, 0.0], (n, 1)), sensor=("infrared",) * n,
        )

    est = ObjectEstimator(options=EstimatorOptions(margin_m=0.2))
    est.add(hits_at([[5.0, 5.0]]), 0.0)
    (first,) = est.estimates(0.1)
    assert est.estimates(0.2)[0] is first  # nothing changed: the same estimate
    assert first.geometry() is first.geometry()
    est.add(hits_at([[5.3, 5.0]]), 0.5)  # more of it: it grows
    (grown,) = est.estimates(0.5)
    assert grown.points == 2 and grown.geometry().area > first.geometry().area
    est.add(hits_at([[20.0, 5.0]]), 0.6)  # another object
    assert len(est.estimates(0.6)) == 2
    est.forget(Point(20.0, 5.0).buffer(0.01))
    assert [e.points for e in est.estimates(0.6)] == [2]
    est.set_known([Point(5.0, 5.0).buffer(0.01)])  # the first return is on the map now
    assert [e.points for e in est.estimates(0.6)] == [1]
    est.prune(100.0)
    assert est.estimates() == []


def test_returns_from_other_robots_are_not_objects() -> None:
    sc = _scenario()
    other = np.array([[12.0, 10.0, 0.5]])
    scene = GroundTruth(sc).scene(0.0, other)
    hits = SensorSuite(mount_radius=0.3, seed=1).detect((10.0, 10.0, 0.0), scene)
    assert len(hits) > 0
    est = ObjectEstimator(bounds=sc.bounds)
    assert est.add(hits, 0.0, discs=other) == 0
    assert est.add(hits, 0.0) > 0


def test_blocks_path_finds_the_first_contact() -> None:
    path = [(0.0, 0.0), (10.0, 0.0), (10.0, 10.0)]
    square = [(5.0, 1.0), (6.0, 1.0), (6.0, 2.0), (5.0, 2.0)]
    assert blocks_path(path, [square], robot_radius=0.5) is None
    block = blocks_path(path, [square], robot_radius=1.2)
    assert block is not None and block.segment == 0 and block.obstacle == 0
    exact = 5.0 - math.sqrt(1.2**2 - 1.0)  # where the corner (5, 1) is 1.2 m away
    assert exact - 0.02 <= block.point[0] <= exact + 1e-9  # the buffer is circumscribed
    assert block.distance == pytest.approx(block.point[0])
    # from a position past it, the second segment is clear of it, but not of another
    later = Polygon([(11.0, 6.0), (12.0, 6.0), (12.0, 7.0), (11.0, 7.0)])
    block = blocks_path(path, [square, later], 1.2, from_index=0, position=(7.0, 0.0))
    assert block is not None and block.segment == 1 and block.obstacle == 1
    exact = 6.0 - math.sqrt(1.2**2 - 1.0)  # where the corner (11, 6) is 1.2 m away
    assert block.point[0] == pytest.approx(10.0)
    assert exact - 0.02 <= block.point[1] <= exact + 1e-9
    assert block.distance == pytest.approx(3.0 + block.point[1], abs=1e-6)


# -- kinematics ----------------------------------------------------------------------


@pytest.mark.parametrize("dt", [0.02, 0.05, 0.1])
def test_follower_reaches_the_goal_within_limits(dt: float) -> None:
    path = [(0.0, 0.0), (8.0, 0.0), (8.0, 6.0), (2.0, 9.0)]
    robot = HolonomicRobot(0.0, 0.0, max_speed=2.5, max_accel=1.5)
    opts = FollowerOptions()
    follower = PathFollower(path, opts)
    line = LineString(path)
    top_speed = top_accel = worst = 0.0
    for _ in range(int(60 / dt)):
        before = robot.velocity
        robot.step(dt, follower.command(robot, dt))
        top_speed = max(top_speed, robot.speed)
        top_accel = max(top_accel, float(np.linalg.norm(robot.velocity - before)) / dt)
        worst = max(worst, line.distance(Point(robot.x, robot.y)))
        if follower.done(robot):
            break
    assert follower.done(robot)
    assert np.linalg.norm(robot.position - path[-1]) <= opts.goal_tolerance_m
    assert robot.speed <= opts.stop_speed
    assert top_speed <= robot.max_speed + 1e-9
    assert top_speed > 0.9 * robot.max_speed  # it did not crawl
    assert top_accel <= robot.max_accel + 1e-9
    assert worst <= 2 * opts.corner_tolerance_m


@pytest.mark.parametrize("v", [1.0, 2.37])
def test_braking_distance_is_v2_over_2a(v: float) -> None:
    dt, a = 0.05, 1.5
    robot = HolonomicRobot(0.0, 0.0, vx=v, max_speed=3.0, max_accel=a)
    follower = PathFollower([(0.0, 0.0), (100.0, 0.0)])
    follower.stop()
    ticks = 0
    while robot.speed > 0 and ticks < 1000:
        robot.step(dt, follower.command(robot, dt))
        ticks += 1
    assert robot.speed == 0.0
    assert abs(robot.x - stopping_distance(v, a)) <= v * dt
    assert ticks == math.ceil(v / (a * dt) - 1e-9)

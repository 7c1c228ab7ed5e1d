"""Lanes of moving objects: remembered, cut into dashes, crossed rather than driven along."""

from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry import LineString, Point, box
from shapely.geometry.base import BaseGeometry

from nrobotic.bus import MemoryBus
from nrobotic.config import ManualClock
from nrobotic.keys import Keys
from nrobotic.messages import Mission
from nrobotic.planner.scenario import parse_scenario
from nrobotic.robots.agent import AgentOptions, RobotAgent
from nrobotic.robots.lanes import Lanes
from nrobotic.robots.movers import Disc


def _lane(lanes: Lanes, y: float = 10.0, back: bool = False) -> None:
    xs = np.arange(2.0, 58.0, 0.5)
    for x in (xs[::-1] if back else xs):
        lanes.add(float(x), y + 0.1 * np.sin(x), -3.0 if back else 3.0, 0.0, 2.5)


def test_lane_is_cut_into_dashes_that_can_be_crossed_not_followed() -> None:
    lanes = Lanes()
    _lane(lanes)
    assert 40 < len(lanes) < 60  # one point a metre at most
    dashes = lanes.dashes(6.0, 3.0)
    assert len(dashes) >= 5
    along = LineString([(2.0, 10.0), (58.0, 10.0)])
    inside = lanes.along(along, 6.0, 3.0)
    assert 0.55 * along.length < inside < 0.8 * along.length
    # some crossing at right angles meets no dash at all
    free = [x for x in np.arange(3.0, 57.0, 0.5)
            if not any(LineString([(x, 4.0), (x, 16.0)]).intersects(d) for d in dashes)]
    assert free
    # every stretch of 9 m along the lane has such a crossing
    assert max(np.diff(free)) < 9.5
    # and whole, the lane has no gap
    (strip,) = lanes.strips()
    assert all(LineString([(x, 4.0), (x, 16.0)]).intersects(strip)
               for x in np.arange(3.0, 57.0, 0.5))
    assert strip.contains(along.interpolate(0.5, normalized=True))


def test_a_lane_driven_both_ways_is_one_lane() -> None:
    there, both = Lanes(), Lanes()
    _lane(there)
    _lane(both)
    _lane(both, y=10.4, back=True)  # coming back, a little off: nothing new to remember
    assert len(both) == len(there)
    a = [d.bounds for d in there.dashes(6.0, 3.0)]
    b = [d.bounds for d in both.dashes(6.0, 3.0)]
    assert a == b


def test_a_few_points_are_no_lane() -> None:
    lanes = Lanes()
    for x in (5.0, 6.0, 7.0):
        lanes.add(x, 5.0, 3.0, 0.0, 2.0)
    assert lanes.dashes(6.0, 3.0) == []
    assert not lanes.add(float("nan"), 5.0, 3.0, 0.0, 2.0)


def _agent() -> RobotAgent:
    scn = parse_scenario({
        "name": "hall", "bounds": [0, 0, 60, 20],
        "robots": [{"id": "a", "start": [4, 7], "radius": 0.5, "max_speed": 3.0}],
    })
    agent = RobotAgent(MemoryBus(), scn, scn.fleet()[0], Keys(), ManualClock(),
                       AgentOptions(planner="visibility"))
    agent.mission = Mission(stamp_ns=0, id="m1", robot="a", goal=(56.0, 13.0), state="assigned")
    return agent


def _in_lane(path: np.ndarray) -> float:
    """Length of the path within 2.5 m of the lane's centre line (y = 10)."""
    band = LineString([(0, 10), (60, 10)]).buffer(2.5)
    return float(LineString(path).intersection(band).length)


def test_plan_crosses_a_known_lane_instead_of_driving_along_it() -> None:
    agent = _agent()
    assert agent.plan("first")
    assert agent.path is not None
    along_before = _in_lane(agent.path)
    assert along_before > 20.0  # the straight way runs along the lane
    _lane(agent.lanes)
    assert agent.plan("again")
    assert agent.path is not None
    assert _in_lane(agent.path) < 10.0
    # off: the straight way again
    agent.opts = agent.opts.model_copy(update={"lane_dash_m": 0.0})
    assert agent.plan("off")
    assert _in_lane(agent.path) > 20.0


def test_robot_learns_a_lane_from_sure_tracks_and_replans_to_cross_it() -> None:
    agent = _agent()
    assert agent.plan("first")
    assert agent.path is not None and _in_lane(agent.path) > 20.0
    # seen driving along y = 10, its motion sure (several robots' tracks, say)
    agent._keep_to_lane_crossings(0.0, [Disc(float(x), 10.0, 3.0, 0.0, 2.5, sure=True)
                                        for x in np.arange(6.0, 58.0, 1.0)])
    assert len(agent.lanes) >= 50
    assert agent.path is not None and _in_lane(agent.path) < 10.0
    # tracks whose motion is not sure leave no lane
    other = _agent()
    other._keep_to_lane_crossings(0.0, [Disc(float(x), 10.0, 3.0, 0.0, 2.5)
                                        for x in np.arange(6.0, 58.0, 1.0)])
    assert len(other.lanes) == 0
    # a plan's own ends are never in a dash: standing in the lane, it can still leave it
    agent.robot.x, agent.robot.y = 40.0, 10.0
    assert agent.plan("from inside the lane")
    assert Point(40.0, 10.0).distance(Point(*agent.path[0])) < 1e-6


def _walls(*boxes: tuple[float, float, float, float]) -> BaseGeometry:
    """A 100 x 40 hall's outline and the given boxes, as the lanes' walls."""
    return shapely.union_all([box(0, 0, 100, 40).exterior, *(box(*b) for b in boxes)])


def test_a_straight_lane_goes_on_along_its_heading_up_to_the_walls() -> None:
    """Seen over 8 m of an aisle, a lane covers the aisle from the hall's west wall to
    the shelf across its east end, cut as the seen part is."""
    lanes = Lanes()
    for x in np.arange(40.0, 48.0, 1.0):
        lanes.add(float(x), 20.0 + 0.2 * np.sin(x), 3.0, 0.0, 2.0)
    seen = [d.bounds for d in lanes.dashes(6.0, 3.0)]
    (strip,) = lanes.strips()
    assert strip.bounds[0] > 38.0 and strip.bounds[2] < 50.0
    # shelves north and south of the aisle, and one across its east end at x 80
    lanes.bound(1, _walls((10, 0, 70, 17), (10, 23.5, 70, 40), (80, 10, 86, 30)))
    (strip,) = lanes.strips()
    x0, y0, x1, y1 = strip.bounds
    assert x0 < 0.5 and 79.0 < x1 <= 80.0 + 1e-9, strip.bounds
    assert 17.5 < y0 < y1 < 22.5
    dashes = lanes.dashes(6.0, 3.0)
    assert len(dashes) >= 8
    # the seen part's dashes stay where they were; those beyond keep their period
    assert all(any(abs(d.bounds[0] - b[0]) < 1e-6 for d in dashes) for b in seen)
    starts = sorted(d.bounds[0] for d in dashes if d.bounds[0] > 50.0)
    assert np.allclose(np.diff(starts), 9.0)
    gaps = [x for x in np.arange(1.0, 79.0, 0.25)
            if not any(LineString([(x, 17.0), (x, 23.0)]).intersects(d) for d in dashes)]
    assert max(np.diff(gaps)) < 7.5  # a gap to cross through all along
    # a shelf right across the seen end: nothing goes on that way
    lanes.bound(2, _walls((10, 0, 70, 17), (10, 23.5, 70, 40), (48.5, 10, 52, 30)))
    (strip,) = lanes.strips()
    assert strip.bounds[2] < 48.7 and strip.bounds[0] < 0.5
    # no walls: the lane as seen
    lanes.bound(None, None)
    assert [d.bounds for d in lanes.dashes(6.0, 3.0)] == seen


def test_a_bent_lane_is_not_extended() -> None:
    """A cart seen going round a corner: its mean heading is no heading it drives."""
    lanes = Lanes()
    for x in np.arange(40.0, 50.0, 1.0):
        lanes.add(float(x), 20.0, 3.0, 0.0, 1.5)
    for y in np.arange(21.0, 30.0, 1.0):
        lanes.add(50.0, float(y), 0.0, 3.0, 1.5)
    before = [s.bounds for s in lanes.strips()]
    lanes.bound(1, _walls((0, 0, 47, 17), (53, 0, 100, 17), (0, 23.5, 47, 40)))
    assert [s.bounds for s in lanes.strips()] == before


def test_a_lane_in_an_open_hall_is_where_it_was_seen() -> None:
    """Nothing flanks it: a cart in an open hall may turn anywhere."""
    lanes = Lanes()
    for x in np.arange(40.0, 48.0, 1.0):
        lanes.add(float(x), 20.0, 3.0, 0.0, 2.0)
    before = [s.bounds for s in lanes.strips()]
    lanes.bound(1, _walls((10, 0, 70, 17)))  # a wall on one side only
    assert [s.bounds for s in lanes.strips()] == before
    lanes.bound(2, _walls((10, 0, 70, 17), (10, 23.5, 70, 40)))
    assert lanes.strips()[0].bounds[2] > 99.0


def test_a_robot_knows_the_whole_aisle_for_a_lane_from_a_few_metres_of_it() -> None:
    """The agent's lanes go on up to the map's known obstacles, unless told not to."""
    scn = parse_scenario({
        "name": "aisle", "bounds": [0, 0, 60, 20],
        "obstacles": [{"polygon": [[10, 0], [50, 0], [50, 6], [10, 6]]},
                      {"polygon": [[10, 14], [50, 14], [50, 20], [10, 20]]}],
        "robots": [{"id": "a", "start": [4, 7], "radius": 0.5, "max_speed": 3.0}],
    })
    agent = RobotAgent(MemoryBus(), scn, scn.fleet()[0], Keys(), ManualClock(),
                       AgentOptions(planner="visibility"))
    for x in np.arange(20.0, 28.0, 1.0):
        agent.lanes.add(float(x), 10.0, 3.0, 0.0, 2.0)
    (strip,) = agent.lanes_on_map().strips()
    assert strip.contains(Point(2.0, 10.0)) and strip.contains(Point(58.0, 10.0))
    agent.opts = agent.opts.model_copy(update={"lane_extend": False})
    (strip,) = agent.lanes_on_map().strips()
    assert not strip.contains(Point(40.0, 10.0))


def test_stretches_of_one_aisle_seen_apart_are_one_lane_with_one_set_of_gaps() -> None:
    """A forklift seen on two stretches of an aisle, far apart: going on along the
    aisle, each stretch's dashes would fill the other's gaps; as one lane they keep
    a gap to cross through every few metres."""
    lanes = Lanes()
    for x in np.arange(10.0, 16.0, 1.0):
        lanes.add(float(x), 20.0, 3.0, 0.0, 2.0)
    for x in np.arange(64.3, 71.0, 1.0):  # out of phase with the first stretch
        lanes.add(float(x), 20.4, -3.0, 0.1, 2.0)
    lanes.bound(1, _walls((0, 0, 100, 17), (0, 23.5, 100, 40)))
    assert len(lanes.strips()) == 1
    dashes = lanes.dashes(6.0, 3.0)
    gaps = [x for x in np.arange(1.0, 99.0, 0.25)
            if not any(LineString([(x, 17.0), (x, 23.0)]).intersects(d) for d in dashes)]
    assert gaps and max(np.diff(gaps)) < 7.5 and gaps[0] < 8.0 and gaps[-1] > 92.0


def test_the_lanes_a_line_runs_into_and_the_sides_of_them() -> None:
    """``crossings`` gives the strips a line runs into with their heading; two points
    are on one side of a strip when they lie outside it, across its heading alike."""
    from nrobotic.robots.lanes import same_side

    lanes = Lanes()
    for y in range(1, 40):
        lanes.add(20.0, float(y), 0.0, 3.0, 2.0)  # a lane along x 20, heading +y
    assert lanes.crossings(LineString([(0, 5), (10, 5)])) == []
    ((strip, u),) = lanes.crossings(LineString([(10, 5), (30, 8)]))
    assert abs(abs(float(u[1])) - 1.0) < 1e-6
    west, east = np.array([12.0, 3.0]), np.array([28.0, 30.0])
    assert same_side(strip, u, west, np.array([5.0, 35.0]))
    assert same_side(strip, -u, west, np.array([5.0, 35.0]))  # the heading is undirected
    assert not same_side(strip, u, west, east)
    assert not same_side(strip, u, west, np.array([20.0, 10.0]))  # in the lane

"""Lanes of moving objects: remembered, cut into dashes, crossed rather than driven along."""

from __future__ import annotations

import numpy as np
from shapely.geometry import LineString, Point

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

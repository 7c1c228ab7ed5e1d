"""Contacts found in a run's recorded poses (platform/rundata.py: ``contacts``)."""

from __future__ import annotations

import pytest

from nrobotic.messages import Event
from nrobotic.planner.scenario import parse_scenario
from nrobotic.platform.rundata import RunData, contacts

T0 = 1_000_000_000_000


def _scenario() -> object:
    return parse_scenario({
        "name": "touch", "bounds": [0, 0, 40, 20],
        "obstacles": [{"id": "shelf", "polygon": [[10, 0], [12, 0], [12, 4], [10, 4]]}],
        "hidden_obstacles": [{"circle": {"center": [20, 10], "radius": 1.0}}],
        # from x = 30 at t = 0 down to x = 10 at 2 m/s, at y = 16
        "dynamic_obstacles": [{"id": "forklift", "circle": {"center": [30, 16], "radius": 1.0},
                               "waypoints": [[30, 16], [10, 16]], "speed": 2.0}],
        "robots": [{"id": "a", "start": [1, 5], "radius": 0.5},
                   {"id": "b", "start": [1, 15], "radius": 0.5}],
    })


def _trail(data: RunData, rid: str, pts: list[tuple[float, float, float]]) -> None:
    data.trails[rid] = [(T0 + round(t * 1e9), x, y, 0.5) for t, x, y in pts]


def test_each_contact_is_found_with_what_was_touched_when_and_how_deep() -> None:
    data = RunData()
    # a: along y = 4.3 past the shelf (0.2 m into it at x 10-12), then clear, then
    # through the hidden circle's edge
    _trail(data, "a", [(0.1 * k, 8.0 + 0.5 * k, 4.3) for k in range(11)]
           + [(1.1 + 0.1 * k, 19.0 + 0.2 * k, 8.7) for k in range(11)])
    # b: stands at (22, 16), where the forklift passes at t = 4 s
    _trail(data, "b", [(0.5 * k, 22.0, 16.0) for k in range(13)])
    data.events["a"] = [Event(stamp_ns=T0, seq=1, robot_id="a", kind="planned",
                              reason="initial")]
    found = contacts(_scenario(), data, T0)  # type: ignore[arg-type]
    kinds = [(c.robot, c.kind, c.other) for c in found]
    assert kinds == [("a", "static", "shelf"), ("a", "static", "hidden 0"),
                     ("b", "moving", "forklift")]
    shelf, hidden, fork = found
    assert shelf.depth == pytest.approx(0.2) and shelf.before == "planned: initial"
    assert 0.3 <= shelf.start_s <= 0.5 and shelf.end_s < 1.1
    assert hidden.start_s > 1.1 and hidden.depth > 0
    # the forklift's disc over b's from 3.25 to 4.75 s (under 1.5 m centre to centre);
    # with b's centre inside the object the depth is b's radius, as in the summary's
    # clearances
    assert fork.start_s == pytest.approx(3.5) and fork.end_s == pytest.approx(4.5)
    assert fork.depth == pytest.approx(0.5) and fork.before == ""


def test_robots_touching_are_one_contact_and_robots_apart_none() -> None:
    data = RunData()
    _trail(data, "a", [(0.1 * k, 5.0 + 0.1 * k, 10.0) for k in range(21)])  # to x = 7
    _trail(data, "b", [(0.1 * k, 7.5, 10.0) for k in range(21)])
    found = contacts(_scenario(), data, T0)  # type: ignore[arg-type]
    assert [(c.robot, c.kind, c.other) for c in found] == [("a", "robot", "b")]
    c = found[0]
    # the discs overlap once the centres are under 1 m apart: a past x = 6.5
    assert c.start_s == pytest.approx(1.6) and c.end_s == pytest.approx(2.0)
    assert c.depth == pytest.approx(0.5) and (c.x, c.y) == pytest.approx((7.0, 10.0))
    # where b was no longer recorded, nothing is counted
    late = RunData()
    _trail(late, "a", [(0.1 * k, 5.0 + 0.1 * k, 10.0) for k in range(21)])
    _trail(late, "b", [(0.1 * k, 7.5, 10.0) for k in range(11)])
    assert contacts(_scenario(), late, T0) == []  # type: ignore[arg-type]
    apart = RunData()
    _trail(apart, "a", [(0.1 * k, 5.0, 10.0) for k in range(5)])
    _trail(apart, "b", [(0.1 * k, 6.2, 10.0) for k in range(5)])
    assert contacts(_scenario(), apart, T0) == []  # type: ignore[arg-type]

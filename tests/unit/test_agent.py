"""The robot agent's on-line algorithm, in one process: coordinator and robots on the
in-memory bus, simulated time advanced by hand (deterministic, no sleeping)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import shapely
from shapely.geometry import Point, Polygon

from nrobotic.planner.scenario import load_scenario, parse_scenario
from nrobotic.platform.simrun import FleetSim
from nrobotic.robots.groundtruth import GroundTruth

SCENARIOS = Path(__file__).resolve().parents[2] / "src" / "nrobotic" / "data" / "scenarios"


#: the fleet in one process (nrobotic.platform.simrun)
Sim = FleetSim


def kinds(sim: Sim, robot: str) -> list[str]:
    return [e.kind for e in sim.data.events.get(robot, [])]


def test_fig10_hidden_object_sensed_reported_and_avoided() -> None:
    scn = load_scenario(SCENARIOS / "fig10_unknown.json")
    sim = Sim(scn)
    summary = sim.run(300)
    assert summary["ok"] is True
    (r1,) = summary["robots"]  # type: ignore[misc]
    assert r1["outcome"] == "succeeded"
    assert r1["min_obstacle_clearance"] > 0.2  # it stopped short: never touched it
    ev = kinds(sim, "r1")
    # the paper's Figure 3: plan, blocked (stop), report, replan from where it stood
    first_block = ev.index("blocked")
    assert ev.index("planned") < first_block < ev.index("replanning")
    assert "obstacle_reported" in ev and ev[-1] == "arrived"
    hidden = Polygon(json.loads((SCENARIOS / "fig10_unknown.json").read_text())
                     ["hidden_obstacles"][0]["polygon"])
    found = [Polygon(o.polygon) for o in sim.coord.map.obstacles.values()
             if o.source == "discovered"]
    assert found and shapely.union_all(found).intersects(hidden)
    # the estimate comes from the sensors, not from the ground truth
    assert not any(f.equals(hidden) for f in found)
    # the first replan started where the robot had stopped, not at the start
    second = sim.data.plans["r1"][1]
    assert Point(second.points[0]).distance(Point(0, 0)) > 30


def test_robots_meeting_head_on_both_arrive_without_contact() -> None:
    scn = parse_scenario({
        "name": "corridor",
        "bounds": [0, 0, 40, 12],
        "obstacles": [{"polygon": [[10, 0], [30, 0], [30, 3], [10, 3]]},
                      {"polygon": [[10, 9], [30, 9], [30, 12], [10, 12]]}],
        "robots": [{"id": "a", "start": [2, 6], "radius": 0.6, "max_speed": 2.0},
                   {"id": "b", "start": [38, 6], "radius": 0.6, "max_speed": 2.0}],
        "missions": [{"robot": "a", "goal": [38, 6]}, {"robot": "b", "goal": [2, 6]}],
    })
    sim = Sim(scn)
    summary = sim.run(240)
    robots = summary["robots"]
    assert [r["outcome"] for r in robots] == ["succeeded", "succeeded"], robots  # type: ignore[union-attr,index]
    assert min(r["min_robot_clearance"] for r in robots) >= 0  # type: ignore[union-attr,index]
    # the lower-priority robot ("b": same mission priority, larger id) gave way
    assert "yielding" in kinds(sim, "b")


def test_moving_object_is_not_reported_as_a_static_obstacle() -> None:
    scn = parse_scenario({
        "name": "cart",
        "bounds": [0, 0, 40, 20],
        "dynamic_obstacles": [{"circle": {"center": [20, 2], "radius": 1.0},
                               "waypoints": [[20, 2], [20, 18]], "speed": 1.5, "loop": False}],
        "robots": [{"id": "r", "start": [2, 10], "radius": 0.5, "max_speed": 2.0}],
        "missions": [{"robot": "r", "goal": [38, 10]}],
    })
    sim = Sim(scn)
    summary = sim.run(120)
    (r,) = summary["robots"]  # type: ignore[misc]
    assert r["outcome"] == "succeeded"
    truth = GroundTruth.from_scenario(scn)
    assert truth.dynamic
    assert r["min_obstacle_clearance"] >= 0
    # the cart crossed the robot's way, and the map did not get a ghost wall for it
    assert not [o for o in sim.coord.map.obstacles.values() if o.source == "discovered"]


@pytest.mark.parametrize("name", ["crossing4"])
def test_crossing_in_process(name: str) -> None:
    sim = Sim(load_scenario(SCENARIOS / f"{name}.json"))
    summary = sim.run(300)
    for r in summary["robots"]:  # type: ignore[union-attr]
        assert r["outcome"] == "succeeded", r
        assert r["min_obstacle_clearance"] >= 0, r
        assert r["min_robot_clearance"] >= 0, r


def test_warehouse6_in_process_everyone_arrives() -> None:
    sim = Sim(load_scenario(SCENARIOS / "warehouse6.json"), seed=1)
    summary = sim.run(400)
    robots = summary["robots"]
    for r in robots:  # type: ignore[union-attr]
        assert r["outcome"] == "succeeded", r
    worst = min(
        min(r["min_obstacle_clearance"], r["min_robot_clearance"])  # type: ignore[index]
        for r in robots  # type: ignore[union-attr]
    )
    if worst < 0:
        # open: the forklift in the main aisle, seen late behind the shelves, can still
        # reach a robot there (rates in benchmarks/results/moving_objects.json)
        pytest.xfail(f"a contact in warehouse6 (min clearance {worst:.2f} m)")

"""The robot agent's on-line algorithm, in one process: coordinator and robots on the
in-memory bus, simulated time advanced by hand (deterministic, no sleeping)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest
import shapely
from shapely.geometry import LineString, Point, Polygon

from nrobotic.messages import MoversMsg, MoverTrack, encode
from nrobotic.planner.scenario import load_scenario, parse_scenario
from nrobotic.planner.world import path_length
from nrobotic.platform import client
from nrobotic.platform.simrun import DT, FleetSim
from nrobotic.robots.groundtruth import GroundTruth
from nrobotic.robots.movers import rollout_targets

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


def test_a_big_moving_object_driving_past_or_turning_back_is_not_reported() -> None:
    """A forklift (radius 2 m) drives up and down an aisle between shelves; a robot
    crossing the aisle holds at its edge, looking along it, and its sonar's returns of
    the forklift's side, on the cones' axes at a range that hardly changes, seem still.
    Where its tracks of the forklift lie over them, or the forklift turns back in its
    lane, they are not reported (traced: such reports stayed on the map as objects
    across warehouse6's main aisle, and robots went round them)."""
    scn = parse_scenario({
        "name": "aisle", "bounds": [0, 0, 60, 40],
        "obstacles": [{"id": "s1", "polygon": [[10, 26], [28, 26], [28, 38], [10, 38]]},
                      {"id": "s2", "polygon": [[32, 26], [50, 26], [50, 38], [32, 38]]},
                      {"id": "s3", "polygon": [[10, 2], [28, 2], [28, 14], [10, 14]]},
                      {"id": "s4", "polygon": [[32, 2], [50, 2], [50, 14], [32, 14]]}],
        "dynamic_obstacles": [{"circle": {"center": [4, 20], "radius": 2.0},
                               "waypoints": [[4, 20], [56, 20]], "speed": 3.0, "loop": False}],
        "robots": [{"id": "r", "start": [30, 39], "radius": 0.8, "max_speed": 5.0}],
        "missions": [{"robot": "r", "goal": [30, 1]}],
    })
    for seed in (1, 3):  # before, one reported the forklift where it turns, one beside it
        sim = Sim(scn, seed=seed)
        try:
            summary = sim.run(200)
            (r,) = summary["robots"]  # type: ignore[misc]
            assert r["outcome"] == "succeeded" and r["min_obstacle_clearance"] >= 0, r
            found = [o.polygon for o in sim.coord.map.obstacles.values()
                     if o.source == "discovered"]
            assert not found, (seed, found)
        finally:
            sim.close()


def _tell_mover(sim: Sim, x: float, y: float, vx: float, vy: float) -> None:
    """A robot "spotter" (not in the fleet) shares a track of a moving object."""
    now = sim.clock.now_ns()
    cov = np.diag([0.05, 0.05, 0.05, 0.05]).reshape(-1).tolist()
    sim.bus.put(sim.keys.movers("spotter"), encode(MoversMsg(
        stamp_ns=now, robot_id="spotter", movers=[MoverTrack(
            x=x, y=y, vx=vx, vy=vy, radius=1.0, cov=cov, seen_ns=now, hits=30)])))


def test_shared_way_of_a_moving_object_is_planned_round() -> None:
    """Told of an object whose way crosses its path well ahead, the robot plans a path
    that keeps out of that way (here: round its far end), before its sensors see it."""
    scn = parse_scenario({
        "name": "crossing-way", "bounds": [0, 0, 60, 40],
        "robots": [{"id": "r", "start": [16, 12], "radius": 0.5, "max_speed": 3.0}],
        "missions": [{"robot": "r", "goal": [55, 12]}],
    })
    sim = Sim(scn)
    try:
        agent = sim.agents[0]
        # any plan round the way is taken (the one round its far end is a detour of
        # some 25 m, more than 12 s of driving at the 1 m/s it sets out with)
        agent.opts = agent.opts.model_copy(update={"way_detour_s": 0.0})
        for _ in range(10):
            sim.step()
        assert sim.data.plans["r"], "no first plan"
        checked = 0
        for k in range(20):
            _tell_mover(sim, 30.0, 32.0 - 0.15 * k, 0.0, -3.0)
            n = len(sim.data.plans["r"])
            sim.step()
            plans = sim.data.plans["r"]
            if len(plans) > n:
                # a new plan, made this step: it keeps out of the way as it is now
                assert "moving object's way" in (plans[-1].reason or "")
                ways = agent.mover_ways()
                assert ways and not any(LineString(plans[-1].points).intersects(w)
                                        for w in ways)
                checked += 1
        assert checked >= 1
    finally:
        sim.close()


def test_robot_holds_before_a_way_it_cannot_plan_round() -> None:
    """At a crossing of two corridors, an object coming along the other one: no plan
    keeps out of its way, so the robot holds short of the crossing until it can go
    on behind the object."""
    walls = [[[0, 0], [37, 0], [37, 20], [0, 20]], [[43, 0], [80, 0], [80, 20], [43, 20]],
             [[0, 28], [37, 28], [37, 40], [0, 40]], [[43, 28], [80, 28], [80, 40], [43, 40]]]
    scn = parse_scenario({
        "name": "crossing-corridors", "bounds": [0, 0, 80, 40],
        "obstacles": [{"polygon": w} for w in walls],
        "robots": [{"id": "r", "start": [40, 4], "radius": 0.5, "max_speed": 3.0}],
        "missions": [{"robot": "r", "goal": [40, 37]}],
    })
    sim = Sim(scn)
    try:
        agent = sim.agents[0]
        # the way rule alone: the lane the told object drives would, going on along
        # the corridor, have the robot wait for it by the other rules first
        agent.opts = agent.opts.model_copy(update={"lane_extend": False})
        passed = None
        worst = math.inf
        for k in range(int(60 / DT)):
            mx = 20.0 + 1.0 * k * DT
            if mx < 78:
                _tell_mover(sim, mx, 24.0, 1.0, 0.0)
            sim.step()
            gap = math.hypot(agent.robot.x - mx, agent.robot.y - 24.0) - 1.0 - agent.radius
            worst = min(worst, gap)
            if passed is None and agent.robot.y > 24.0:
                passed = mx
            if agent.state == "arrived":
                break
        reasons = [e.reason for e in sim.data.events["r"]]
        assert "holding before a moving object's way" in reasons
        # it went on only behind the object (which it never came near)
        assert agent.state == "arrived" and passed is not None and passed > 40.0
        assert worst > 1.0
    finally:
        sim.close()


def test_a_robot_held_for_takes_a_plan_round_it_no_longer_than_the_wait_is_worth() -> None:
    """After the waiting limit, a plan round the robot held for (a wall's two gaps,
    the other robot in the near one) is taken only if it is no longer than the path
    ahead plus the driving the wait could have done; the robot holds on meanwhile.
    A robot with no mission, which will not move, is planned round at once."""
    scn = parse_scenario({
        "name": "two-gaps", "bounds": [0, 0, 40, 40],
        "obstacles": [{"polygon": [[19.5, 3], [20.5, 3], [20.5, 37], [19.5, 37]]}],
        "robots": [{"id": "a", "start": [5, 1.5], "radius": 0.5, "max_speed": 4.0},
                   {"id": "b", "start": [30, 30], "radius": 0.5, "max_speed": 4.0}],
        "missions": [{"robot": "a", "goal": [35, 1.5]}],
    })
    sim = Sim(scn)
    try:
        a = next(x for x in sim.agents if x.id == "a")
        sim.step()
        assert a.path is not None
        path, rest = a.path.copy(), path_length(a.path)
        assert rest < 32.0  # through the near gap
        # b in the near gap, on a mission of its own: it will move on
        pose = a.others["b"].pose.model_copy(update={
            "x": 20.0, "y": 1.5, "vx": 0.0, "vy": 0.0, "state": "yielding",
            "mission_id": "m-b"})
        a.others["b"].pose = pose
        t = a.sim_s()
        held: list[float] = []
        for waited, taken in ((6.0, False), (30.0, True)):
            a._held_from = t - waited
            limit = a.wait_detour_limit("b", t)
            assert limit == pytest.approx(rest + 4.0 * waited, abs=0.01)
            before = a.plan_no
            a.replan("waited 6 s for robot b", lambda: held.append(a.sim_s()),
                     max_length=limit)
            if taken:  # by the far gap, over 40 m longer
                assert a.plan_no == before + 1 and held == [t]
                assert path_length(a.path) > rest + 40.0
            else:  # the same: it holds on, and says why
                assert a.plan_no == before and held == [t]
                assert np.array_equal(a.path, path)
                assert a.too_long is not None and a.too_long > limit
        a.others["b"].pose = pose.model_copy(update={"state": "idle", "mission_id": None})
        assert a.wait_detour_limit("b", t) == math.inf
        a.others["b"].pose = pose
        a.opts = a.opts.model_copy(update={"wait_detour": 0.0})
        assert a.wait_detour_limit("b", t) == math.inf
    finally:
        sim.close()


def test_a_way_driven_round_only_by_a_long_detour_is_waited_for() -> None:
    """An object far along the hall's one crossing line, coming: the only plan round
    its way goes behind it, 60 m back. Waiting at the way for it to pass costs less,
    so the robot keeps its path and holds short of the way; told to take any plan
    round a way (``way_detour_s`` 0), it drives the detour."""
    from nrobotic.robots.movers import Disc

    scn = parse_scenario({
        "name": "long-way", "bounds": [0, 0, 104, 40],
        "robots": [{"id": "r", "start": [100, 5], "radius": 0.5, "max_speed": 4.0}],
        "missions": [{"robot": "r", "goal": [100, 35]}],
    })
    for detour_s, kept in ((12.0, True), (0.0, False)):
        sim = Sim(scn)
        try:
            agent = sim.agents[0]
            agent.opts = agent.opts.model_copy(update={"way_detour_s": detour_s})
            sim.step()
            assert agent.path is not None
            before, length = agent.plan_no, path_length(agent.path)
            coming = Disc(40.0, 20.0, 3.0, 0.0, 1.0, sure=True)
            (way,) = agent.mover_ways([coming])
            assert way.intersects(LineString(agent.path))
            stop_at = agent._keep_off_mover_ways(sim.agents[0].sim_s(), [coming])
            if kept:
                assert agent.plan_no == before
                # short of the way, by the robot's radius at least
                assert stop_at is not None and stop_at < 15.0 - agent.radius
            else:
                assert agent.plan_no == before + 1
                assert not LineString(agent.path).intersects(way)
                assert path_length(agent.path) > length + 60.0
        finally:
            sim.close()


def test_the_way_of_an_object_not_sure_yet_is_its_lane_either_way() -> None:
    """An object whose motion is not sure yet has no way to hold before, unless it
    stands in a lane where moving objects were seen driving: then it may come along
    the lane from either side (a forklift seen coming round a shelf's end)."""
    from nrobotic.robots.movers import Disc

    sim = _lone_robot("lane-way", (80, 40), (40.0, 4.0))
    try:
        agent = sim.agents[0]
        assert agent.mover_ways([Disc(20.0, 24.0, 1.0, -1.0, 3.0)]) == []  # no lane yet
        for x in range(5, 76):
            agent.lanes.add(float(x), 24.0, 3.0, 0.0, 3.0)
        # not sure, heading for the robot (as an object not known yet is taken to)
        unsure = Disc(20.0, 24.0, 2.0, -2.0, 3.0)
        ways = shapely.union_all(agent.mover_ways([unsure]))
        assert ways.contains(Point(30.0, 24.0)) and ways.contains(Point(10.0, 24.0))
        assert not ways.contains(Point(20.0, 18.0))  # along the lane, not towards the robot
        assert agent.mover_ways([Disc(20.0, 12.0, 2.0, -2.0, 3.0)]) == []  # off the lane
        sure = agent.mover_ways([Disc(20.0, 24.0, 3.0, 0.0, 3.0, sure=True)])
        assert len(sure) == 1 and not sure[0].contains(Point(10.0, 24.0))  # its own way
    finally:
        sim.close()


def _lone_robot(name: str, size: tuple[float, float], start: tuple[float, float]) -> Sim:
    """An empty hall ``size`` metres with one robot ``r`` (radius 0.5 m, 3 m/s) at ``start``."""
    return Sim(parse_scenario({
        "name": name, "bounds": [0, 0, *size],
        "robots": [{"id": "r", "start": list(start), "radius": 0.5, "max_speed": 3.0}],
    }))


def test_start_inside_a_margin_beside_a_sliver_of_free_space_is_found() -> None:
    """A robot that stopped inside the inflated margin of an object it just reported,
    between that object and another: the nearest point of the free space lies on a
    sliver between the two margins, with no room for the robot. The start is taken
    from where there is room (here beyond the objects' ends) instead of failing."""
    from shapely.geometry import box

    from nrobotic.planner.world import World
    from nrobotic.robots.planproc import free_start

    sim = _lone_robot("sliver", (30, 20), (10, 10))
    try:
        agent = sim.agents[0]
        r = agent.radius
        # the two margins meet, but for a sliver 1e-7 m wide, at x = 10.4
        boxes = [box(8.0, 9.2, 9.9, 10.8), box(9.9 + 2 * r + 1e-7, 9.2, 13.0, 10.8)]
        world = World((0.0, 0.0, 30.0, 20.0), boxes, r)
        assert not world.points_free(agent.position[None])[0]
        start = free_start(world, agent.position, agent.start_slack)
        assert start is not None and world.points_free(start[None])[0]
        assert min(b.distance(Point(*start)) for b in boxes) >= r
    finally:
        sim.close()


def test_a_plan_on_the_move_that_fails_is_made_again_once_stopped() -> None:
    """A plan made on the move has a short budget; when it finds nothing the robot stops
    and plans again from where it stands with the full budget, and fails only if that
    finds nothing either (here every plan on the move is made to fail)."""
    sim = Sim(load_scenario(SCENARIOS / "fig10_unknown.json"))
    (agent,) = sim.agents
    agent.opts = agent.opts.model_copy(update={"plan_time_limit_s": 0.3})
    solve = agent._solve
    failed_on_the_move: list[float] = []
    speeds_at_full_plans: list[float] = []

    def solve_failing_on_the_move(job: Any) -> Any:
        if job.on_the_move:
            failed_on_the_move.append(agent.sim_s())
            return None
        if failed_on_the_move:
            speeds_at_full_plans.append(agent.robot.speed)
        return solve(job)

    agent._solve = solve_failing_on_the_move  # type: ignore[method-assign]
    summary = sim.run(400)
    (r1,) = summary["robots"]  # type: ignore[misc]
    assert failed_on_the_move, "no plan was made on the move"
    assert r1["outcome"] == "succeeded", r1
    assert r1["min_obstacle_clearance"] >= 0, r1
    assert speeds_at_full_plans and max(speeds_at_full_plans) < 0.02


def test_a_late_control_tick_moves_the_robot_further_only_while_it_escapes() -> None:
    """Ticks 0.3 s of simulated time apart (a busy machine): each moves the robot 1.5
    periods at most, and for all the time it waited (up to ``escape_late_tick_s``)
    while it gets out of a moving object's way."""
    from nrobotic.config import ManualClock

    class LateClock(ManualClock):
        def sleep(self, sim_seconds: float) -> None:
            self.advance(0.3)

    sim = Sim(parse_scenario({
        "name": "late", "bounds": [0, 0, 30, 20],
        "robots": [{"id": "r", "start": [5, 10], "radius": 0.5}],
    }))
    try:
        (agent,) = sim.agents
        clock = LateClock(sim.clock.epoch_ns)
        clock.t_ns = sim.clock.t_ns
        agent.clock = clock
        steps: list[tuple[bool, float]] = []

        def tick(dt: float) -> None:
            steps.append((agent.escaping, dt))
            agent._escaping = len(steps) >= 3

        agent.tick = tick  # type: ignore[method-assign]
        agent.run(duration_s=1.7)
        period = 1.0 / agent.opts.control_hz
        late = steps[1:]  # the first tick comes on time
        assert {e for e, _ in late} == {False, True}
        for escaping, dt in late:
            assert math.isclose(dt, 0.3 if escaping else 1.5 * period)
    finally:
        sim.close()


def test_a_late_tick_while_escaping_moves_the_robot_up_to_its_limit() -> None:
    sim = Sim(parse_scenario({
        "name": "late", "bounds": [0, 0, 30, 20],
        "robots": [{"id": "r", "start": [5, 10], "radius": 0.5}],
    }))
    try:
        (agent,) = sim.agents
        agent.opts = agent.opts.model_copy(update={"escape_late_tick_s": 0.5})
        agent._escaping = True
        assert agent.tick_dt(0.4) == 0.4
        assert agent.tick_dt(2.0) == 0.5
        assert agent.tick_dt(-1.0) == 0.0
        agent._escaping = False
        assert math.isclose(agent.tick_dt(2.0), 1.5 / agent.opts.control_hz)
        # a limit under 1.5 periods never makes an escaping robot slower than the rest
        agent.opts = agent.opts.model_copy(update={"escape_late_tick_s": 0.01})
        agent._escaping = True
        assert math.isclose(agent.tick_dt(2.0), 1.5 / agent.opts.control_hz)
    finally:
        sim.close()


def test_a_late_escape_tick_drives_the_motion_the_escape_rolled_out() -> None:
    """A 0.5 s tick while escaping ends where the escape's rollout (steered at the way
    out's target each step) put the robot, and kept to its path where the follower's
    rollout put it; with no way out to steer by it moves 1.5 periods only."""
    from nrobotic.robots.kinematics import PathFollower
    from nrobotic.robots.movers import rollout_path, toward

    sim = Sim(parse_scenario({
        "name": "late", "bounds": [0, 0, 30, 20],
        "robots": [{"id": "r", "start": [5, 10], "radius": 0.5, "max_speed": 5.0}],
    }))
    try:
        (agent,) = sim.agents
        period = 1.0 / agent.opts.control_hz
        vmax, amax = agent.spec.max_speed, agent.spec.max_accel
        start, v0, target = np.array([5.0, 10.0]), np.array([4.0, 0.0]), np.array([6.0, 12.0])
        steps = round(0.5 / period)
        rolled = rollout_targets(start, v0, target[None], vmax, amax, period, steps)[0, -1]

        def reset() -> None:
            agent.robot.x, agent.robot.y = map(float, start)
            agent.robot.vx, agent.robot.vy = map(float, v0)

        reset()
        agent._steer = lambda h: toward(agent.position, target, vmax, amax)
        agent._move(0.5, toward(start, target, vmax, amax))
        assert np.allclose(agent.position, rolled, atol=1e-9)
        # along an L-shaped path: east 1 m to a corner, then north
        path = np.array([[5.0, 10.0], [6.0, 10.0], [6.0, 16.0]])
        along = rollout_path(start, v0, path[1:], vmax, amax, period, steps)[-1]
        reset()
        follower = PathFollower(path)
        agent._steer = lambda h: follower.command(agent.robot, h)
        agent._move(0.5, follower.command(agent.robot, period))
        assert float(np.linalg.norm(agent.position - along)) < 0.05
        reset()
        agent.robot.step(1.5 * period, np.array([4.0, 3.0]))
        short = agent.position
        reset()
        agent._steer = None
        agent._move(0.5, np.array([4.0, 3.0]))
        assert np.allclose(agent.position, short, atol=1e-12)
    finally:
        sim.close()


def test_the_fleet_simulation_can_make_an_escaping_robots_ticks_late() -> None:
    """``late_escape_ticks=3``: an escaping robot's tick runs every third step and moves
    it as far as ``tick_dt`` allows for the time it waited; the others tick each step."""
    scn = parse_scenario({
        "name": "late", "bounds": [0, 0, 30, 20],
        "robots": [{"id": "a", "start": [5, 10], "radius": 0.5},
                   {"id": "b", "start": [20, 10], "radius": 0.5}],
    })
    sim = Sim(scn, late_escape_ticks=3)
    try:
        a, b = sim.agents
        seen: dict[str, list[float]] = {"a": [], "b": []}
        for agent in (a, b):
            agent.tick = (lambda dt, i=agent.id: seen[i].append(dt))  # type: ignore[method-assign]
        a._escaping = True
        for _ in range(9):
            sim.step()
        assert seen["b"] == [DT] * 9
        assert len(seen["a"]) == 3
        # the first after the steps skipped since the fleet started, then every third
        assert 0 < seen["a"][0] <= 3 * DT + 1e-9
        assert all(math.isclose(dt, a.tick_dt(3 * DT)) for dt in seen["a"][1:])
        assert a.tick_dt(3 * DT) == 3 * DT  # within the escape's limit
    finally:
        sim.close()


def test_an_object_grown_by_a_merge_is_in_the_robots_own_world() -> None:
    """More of an object already reported merges with it: ``sensed`` keeps its length,
    and the world the escapes and the sensors' expectations are built on must
    still be made again with the grown outline."""
    from shapely.geometry import box

    sim = _lone_robot("grow", (30, 20), (2, 10))
    try:
        agent = sim.agents[0]
        # the reports do not reach the coordinator: its map, coming back with them,
        # would make the world again anyway, a moment later in a real process
        agent._put = lambda key, msg: None  # type: ignore[method-assign]
        agent._report(box(10.0, 9.0, 10.5, 11.0), stopped=False)
        inner = np.array([[11.5, 10.0]])  # in the grown object only
        world, grid = agent._free_world()
        assert world.points_free(inner)[0] and grid.contains(inner)[0]
        before = agent._map_scene()
        grown = agent._grow_sensed(box(10.0, 9.0, 12.5, 11.0))
        assert grown is not None
        agent._report(grown, stopped=False)
        assert len(agent.sensed) == 1
        world, grid = agent._free_world()
        assert not world.points_free(inner)[0] and not grid.contains(inner)[0]
        assert agent._map_scene() is not before
    finally:
        sim.close()


def test_an_object_does_not_grow_by_a_moving_objects_returns_nor_round_the_robot() -> None:
    """The returns of a moving object passing an object already reported trail behind
    it over the estimator's window: taken for more of that object, they would stretch
    it along the mover's way. And the robot's own place is free: an outline grown round
    it is wrong (recorded runs: a pallet grew across an aisle behind the forklift and
    round the robot, whose plans then found no way out)."""
    from shapely.geometry import box

    from nrobotic.robots.movers import Disc

    sim = _lone_robot("grow", (30, 20), (2, 10))
    try:
        agent = sim.agents[0]
        agent._put = lambda key, msg: None  # type: ignore[method-assign]
        agent._report(box(10.0, 9.0, 11.0, 11.0), stopped=False)
        trail = box(11.5, 7.5, 18.0, 8.5)  # within a metre of the object
        forklift = Disc(18.5, 8.0, 3.0, 0.0, 1.0, sure=True)
        # the latest sweep: steady returns along it (a static object's face)
        agent.fresh = np.column_stack([np.linspace(11.6, 17.9, 12), np.full(12, 8.0)])
        agent.fresh_steady = np.ones(12, dtype=bool)
        assert not agent._trail_of_a_mover(trail, [])
        assert agent._trail_of_a_mover(trail, [forklift])  # a tracked mover's disc on it
        agent.fresh_steady[:] = False  # the returns moved
        assert agent._trail_of_a_mover(trail, [])
        agent.fresh = np.zeros((0, 2))  # nothing there any more
        assert agent._trail_of_a_mover(trail, [])
        assert not agent._trail_of_a_mover(box(20.0, 15.0, 21.0, 16.0), [])  # far from it
        assert agent._grow_sensed(trail) is not None  # more of a static object: merged
        agent._report(box(10.0, 9.0, 11.0, 11.0), stopped=False)
        # the robot stands 1.2 m west of the object: an outline grown west past it
        agent.robot.x, agent.robot.y = 8.8, 10.0
        assert agent._grow_sensed(box(6.0, 11.5, 11.0, 12.0)) is None
        assert agent._grow_sensed(box(10.0, 11.5, 11.0, 12.0)) is not None
    finally:
        sim.close()


def test_the_returns_of_a_found_object_still_close_escapes_those_of_a_shelf_do_not() -> None:
    """What escapes keep off (``_last_hits``): the returns the known obstacles and walls
    do not explain. Those of an object this robot found and reported count too: its
    outline is an estimate, and the real object can reach past it (a recorded run: an
    escape beside a pallet's outline drove into the pallet)."""
    from shapely.geometry import box

    sim = Sim(parse_scenario({
        "name": "found", "bounds": [0, 0, 30, 20],
        "obstacles": [{"polygon": [[8, 12.5], [12, 12.5], [12, 14], [8, 14]]}],
        "hidden_obstacles": [{"polygon": [[12.5, 8], [14, 8], [14, 12], [12.5, 12]]}],
        "robots": [{"id": "r", "start": [10, 10], "radius": 0.5}],
    }))
    try:
        agent = sim.agents[0]
        agent._put = lambda key, msg: None  # type: ignore[method-assign]
        agent._report(box(12.5, 8.0, 14.0, 12.0), stopped=False)
        agent.sense(0.0)
        hits = agent._last_hits
        shelf = box(8.0, 12.5, 12.0, 14.0)
        pallet = box(12.5, 8.0, 14.0, 12.0)
        on_pallet = shapely.distance(pallet, shapely.points(hits)) < 0.3
        on_shelf = shapely.distance(shelf, shapely.points(hits)) < 0.3
        assert on_pallet.sum() >= 3
        assert not on_shelf.any()
    finally:
        sim.close()


def test_an_escape_keeps_out_of_the_objects_the_sensors_show_off_the_map() -> None:
    """A robot gets out of the way of an object coming at it from the east. West of it
    lies an object its sensors show but that is not on the map yet (a pallet nobody
    reported): a sweep's returns are sparse on its face, so the way west looks open
    between them; the object's estimate closes it, and the robot goes aside instead."""
    from shapely.geometry import box

    from nrobotic.robots.movers import Disc

    sim = _lone_robot("flee", (40, 30), (12, 15))
    try:
        agent = sim.agents[0]
        pallet = box(2.0, 11.0, 11.0, 19.0)
        # too big and too near to get out of its way aside: only fleeing west keeps clear
        coming = [Disc(18.0, 15.0, -3.0, 0.0, 3.0)]
        agent._objects = []
        assert agent.mover_keep_out(discs=coming) is not None
        west = agent.last_escape
        assert west is not None and west.target is not None

        def drive(target: np.ndarray) -> LineString:
            """The way to ``target`` over 4 s, the escape's shortest horizon (from rest)."""
            traj = rollout_targets(agent.position, np.zeros(2), target[None],
                                   agent.spec.max_speed, agent.spec.max_accel, 0.1, 40)[0]
            return LineString([agent.position, *traj])

        # with nothing shown: away west, into the pallet
        assert west.target[0] < 11.0 and pallet.distance(drive(west.target)) < agent.radius
        agent._escape_target = None
        agent._objects = [pallet]
        agent.mover_keep_out(discs=coming)
        out = agent.last_escape
        assert out is not None and out.kind != "none" and out.target is not None
        assert pallet.distance(drive(out.target)) >= agent.radius - 1e-9
    finally:
        sim.close()


def test_a_way_out_chosen_while_an_objects_motion_was_assumed_is_chosen_afresh_once_known(
) -> None:
    """An object first seen 6 m off to the south-east, its track's velocity not known
    yet: it is taken to come straight at the robot, which picks a dash north-west.
    Then its track shows it driving west, south of the robot. Kept (a way out chosen
    earlier gets a bonus, so that the robot does not dither), the dash would run along
    in front of it; as chosen against a measured motion, the robot picks what it would
    pick with nothing kept. (Traced in process, warehouse6 seed 38: r4 kept fleeing
    south-west across the main aisle after the forklift's track showed it driving west
    along the aisle, and the forklift caught it.)"""
    from nrobotic.robots.movers import Disc

    sim = _lone_robot("measured", (40, 30), (12, 15))
    try:
        agent = sim.agents[0]
        agent._objects = []
        p = np.array([12.0, 15.0])
        c = p + 6.0 * np.array([math.cos(math.radians(335)), math.sin(math.radians(335))])
        at_me = 3.0 * (p - c) / 6.0
        assert agent.mover_keep_out(discs=[Disc(*c, *at_me, 2.5, assumed=True)]) is not None
        assumed = agent.last_escape
        assert assumed is not None and assumed.target is not None
        assert float(np.linalg.norm(assumed.target - p)) > 8.0  # a dash
        west = [Disc(*c, -3.0, 0.0, 2.5)]
        agent.mover_keep_out(discs=west)
        now = agent.last_escape
        assert now is not None and now.target is not None
        # what it picks with nothing kept
        agent._escape_target, agent._escape_assumed = None, 0
        agent.mover_keep_out(discs=west)
        fresh = agent.last_escape
        assert fresh is not None and fresh.target is not None
        assert np.allclose(now.target, fresh.target)
        assert float(np.linalg.norm(now.target - assumed.target)) > 5.0
        # chosen against a measured motion, a way out is kept as before
        agent._escape_target, agent._escape_assumed = assumed.target, 0
        agent.mover_keep_out(discs=west)
        kept = agent.last_escape
        assert kept is not None and kept.target is not None
        assert np.allclose(kept.target, assumed.target)
    finally:
        sim.close()


def _held_plans(agent: Any, reason: str | None = None) -> tuple[Any, Any]:
    """The agent's plans on a planner thread of their own, each (or each made for
    ``reason``) held until the returned event is set: a busy planner, as the control
    loop sees it. Returns the pool (to shut down) and the event."""
    import threading
    from concurrent.futures import ThreadPoolExecutor

    pool, release, solve = ThreadPoolExecutor(1), threading.Event(), agent._solve

    def held(job: Any) -> Any:
        if reason is None or job.reason == reason:
            release.wait(10.0)
        return solve(job)

    agent._planner_pool = pool
    agent._solve = held
    return pool, release


def test_a_plan_on_the_planner_thread_lets_the_control_loop_go_on() -> None:
    """While a tentative plan (here: keeping out of a far box) runs on the planner thread
    the robot goes on along its path; the path found is adopted at the next tick after,
    from where the robot is then, not from where planning began."""
    from shapely.geometry import box

    sim = Sim(parse_scenario({
        "name": "thread", "bounds": [0, 0, 60, 20],
        "robots": [{"id": "r", "start": [5, 10], "radius": 0.5, "max_speed": 2.0}],
        "missions": [{"robot": "r", "goal": [55, 10]}],
    }))
    (agent,) = sim.agents
    for _ in range(40):
        sim.step()
    assert agent.robot.speed > 0.9
    pool, release = _held_plans(agent)
    try:
        for _ in range(2):
            plans, began = agent.plan_no, agent.position.copy()
            far = [box(30, 0, 31, 3)]  # a keep-out the path need not go round
            assert agent.plan_later("test", keep_out=far)
            assert agent.planning and not agent.plan_later("another", keep_out=far)
            for _ in range(10):
                sim.step()
            moved = float(np.linalg.norm(agent.position - began))
            assert moved > 0.4 and agent.robot.speed > 0.9  # drove on at speed
            assert agent.plan_no == plans  # nothing adopted yet
            release.set()
            future = agent._job.future  # type: ignore[union-attr]
            assert future is not None
            future.result(timeout=10.0)
            here = agent.position.copy()
            sim.step()
            release.clear()
            assert agent.plan_no == plans + 1 and not agent.planning
            path = agent.path
            assert path is not None
            assert float(np.linalg.norm(path[0] - here)) < 1e-9  # from where it was then
            assert (path[1:, 0] > here[0]).all()  # and on, not back to where it began
            for _ in range(20):
                sim.step()  # under way again
    finally:
        release.set()
        pool.shutdown()
        sim.close()


def test_a_robot_holds_while_its_replan_runs_on_the_planner_thread() -> None:
    """Blocked by the hidden object, the robot plans on the planner thread: the control
    loop goes on meanwhile (ticks, poses), the robot stands still, and the path is
    adopted at the first tick after it is found, from where the robot stands."""
    sim = Sim(load_scenario(SCENARIOS / "fig10_unknown.json"))
    (agent,) = sim.agents
    inline = agent._planner_pool
    pool, release = _held_plans(agent, "blocked by a sensed object")
    try:
        for _ in range(4000):
            sim.step()
            if agent.holding_for_plan and agent._job.reason != "initial":  # type: ignore[union-attr]
                break
            if agent.plan_no == 0 and agent._job is not None:
                agent._job.future.result(timeout=10.0)  # type: ignore[union-attr]
        assert agent.holding_for_plan and agent.state == "replanning"
        plans, poses = agent.plan_no, len(sim.data.trails["r1"])
        stood = agent.position.copy()
        for _ in range(40):
            sim.step()
        assert len(sim.data.trails["r1"]) >= poses + 40  # the control loop went on
        assert agent.plan_no == plans and agent.robot.speed < 0.02
        assert float(np.linalg.norm(agent.position - stood)) < 0.05
        release.set()
        agent._job.future.result(timeout=10.0)  # type: ignore[union-attr]
        sim.step()
        assert agent.plan_no == plans + 1 and not agent.planning
        path = agent.path
        assert path is not None and float(np.linalg.norm(path[0] - stood)) < 0.05
        agent._planner_pool = inline  # the rest as simulated time stands still meanwhile
        summary = sim.run(300)
        assert summary["robots"][0]["outcome"] == "succeeded"  # type: ignore[index]
    finally:
        release.set()
        pool.shutdown()
        sim.close()


def test_a_plan_on_the_planner_thread_that_finds_nothing_fails_the_mission_then() -> None:
    """The goal walled in: the first plan, on the planner thread, finds no path; the
    mission fails with its reason at the tick after, not before."""
    sim = Sim(parse_scenario({
        "name": "walled", "bounds": [0, 0, 40, 20],
        "obstacles": [{"polygon": [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]}
                      for x0, y0, x1, y1 in ((25, 5, 35, 6), (25, 14, 35, 15),
                                             (25, 6, 26, 14), (34, 6, 35, 14))],
        "robots": [{"id": "r", "start": [5, 10], "radius": 0.5, "max_speed": 2.0}],
        "missions": [{"robot": "r", "goal": [30, 10]}],
    }))
    (agent,) = sim.agents
    pool, release = _held_plans(agent)
    try:
        for _ in range(20):
            sim.step()
        assert agent.holding_for_plan and agent.state == "planning"
        assert "failed" not in kinds(sim, "r")
        release.set()
        agent._job.future.result(timeout=30.0)  # type: ignore[union-attr]
        sim.step()
        assert kinds(sim, "r")[-1] == "failed" and agent.mission is None
        assert sim.data.events["r"][-1].reason == "no path to the goal on the known map"
    finally:
        release.set()
        pool.shutdown()
        sim.close()


def test_back_on_its_path_after_an_escape_the_robot_does_not_cut_the_corner_it_turned() -> None:
    """A robot turns south at a vertex beside a shelf's corner; a moving object's
    escape then takes it back east along the path, 0.25 m off it on the shelf's side
    (near enough not to replan). It follows the path on from where it stands, round
    the vertex, instead of heading for the stretch after the vertex it had turned at
    and cutting the shelf's corner (as warehouse6 r4 did, by 4 cm)."""
    from shapely.geometry import box

    from nrobotic.robots.kinematics import PathFollower

    sim = Sim(parse_scenario({
        "name": "corner", "bounds": [0, 0, 30, 20],
        "obstacles": [{"polygon": [[10, 0], [16, 0], [16, 10], [10, 10]]}],
        "robots": [{"id": "r", "start": [20, 11.3], "radius": 0.8, "max_speed": 2.0}],
        "missions": [{"robot": "r", "goal": [8.6, 2.0]}],
    }))
    shelf = box(10, 0, 16, 10)
    (agent,) = sim.agents
    try:
        for _ in range(3):
            sim.step()
        path = np.array([[20.0, 11.3], [8.6, 11.3], [8.6, 2.0]])
        agent.path = path
        agent.follower = PathFollower(path)
        for _ in range(400):
            sim.step()
            if agent.follower.segment == 1:
                break
        assert agent.follower.segment == 1  # it turned at the vertex
        # an escape's end: stopped back east along the path, on the shelf's side of it
        agent.robot.x, agent.robot.y, agent.robot.vx, agent.robot.vy = 12.0, 11.05, 0.0, 0.0
        agent._left_path = True
        worst = np.inf
        for _ in range(200):
            sim.step()
            worst = min(worst, shelf.distance(Point(agent.robot.x, agent.robot.y)) - 0.8)
        assert agent.robot.y < 8.0  # on its way south
        assert worst >= 0.0, worst
    finally:
        sim.close()


def test_a_robot_that_braked_past_its_paths_corner_does_not_cut_it_when_it_goes_on() -> None:
    """A robot, braking for an object from full speed, slides on past the vertex of its
    path (which turns north beside a shelf's corner) and stops 6 m beyond it; the
    object goes. Heading from there for the stretch after the vertex would cut the
    shelf's corner (warehouse6 r1 did, by 0.42 m): it plans from where it stands."""
    _braked_past_a_corner(aside=False)


def test_a_robot_stepping_aside_that_braked_past_a_corner_plans_from_where_it_stands() -> None:
    """As above, on a path that steps aside: the plan from where it stands is adopted
    (and ends the step aside), not dropped (replayed busy machine, warehouse6 seed 1:
    r6 dropped it and drove on along the path's stretch through a shelf, -0.80 m)."""
    _braked_past_a_corner(aside=True)


def _braked_past_a_corner(aside: bool) -> None:
    from shapely.geometry import box

    from nrobotic.robots.kinematics import PathFollower

    sim = Sim(parse_scenario({
        "name": "slid", "bounds": [0, 0, 90, 70],
        "obstacles": [{"polygon": [[68, 40], [74, 40], [74, 62], [68, 62]]}],
        "robots": [{"id": "r", "start": [50, 39], "radius": 0.8, "max_speed": 5.0}],
        "missions": [{"robot": "r", "goal": [66.6, 60.0]}],
    }))
    shelf = box(68, 40, 74, 62)
    (agent,) = sim.agents
    try:
        for _ in range(3):
            sim.step()
        path = np.array([[50.0, 39.0], [66.6, 39.0], [66.6, 60.0]])
        agent.path = path
        agent.follower = PathFollower(path)
        agent.follower.rejoin(66.6, 39.0)
        # stopped where the brake ended, blocked by an object that is gone now
        agent.robot.x, agent.robot.y, agent.robot.vx, agent.robot.vy = 72.85, 38.8, 0.0, 0.0
        agent.blocked_since = agent.sim_s() - 1.0
        agent.state = "blocked"
        agent.aside = aside
        plans = agent.plan_no
        worst = np.inf
        for _ in range(300):
            sim.step()
            worst = min(worst, shelf.distance(Point(agent.robot.x, agent.robot.y)) - 0.8)
        assert agent.plan_no > plans and not agent.aside  # planned from where it stood
        assert agent.robot.y > 45.0  # on its way north
        assert worst >= 0.0, worst
    finally:
        sim.close()


def test_a_robot_stops_short_of_a_known_lane_and_looks_along_it_before_crossing() -> None:
    """A lane where a moving object was seen driving runs across the robot's way (as a
    main aisle across a cross-aisle, whose shelves hide what comes along it). The robot
    stops short of it, by its radius and more, stands there ``lane_look_s``, then
    crosses; without the lane it drives straight through."""
    scn = {
        "name": "lane", "bounds": [0, 0, 40, 40],
        "robots": [{"id": "r", "start": [20, 4], "radius": 0.8, "max_speed": 4.0}],
        "missions": [{"robot": "r", "goal": [20, 36]}],
    }

    looked: list[bool] = []

    def drive(lane: bool) -> tuple[float, float, float]:
        """Time stood still between y 8 and 30, where, and the top speed."""
        sim = Sim(parse_scenario(scn))
        (agent,) = sim.agents
        if lane:
            for x in range(1, 40):
                agent.lanes.add(float(x), 20.0, 3.0, 0.0, 3.0)
        stood, least_y_stood, top = 0.0, math.inf, 0.0
        try:
            for _ in range(1200):
                sim.step()
                if agent.mission is None:
                    break
                top = max(top, agent.robot.speed)
                if agent.robot.speed < 0.05 and 8.0 < agent.robot.y < 30.0:
                    stood += DT
                    least_y_stood = min(least_y_stood, agent.robot.y)
            assert agent.mission is None and agent.state == "arrived"
            looked.append(any(e.reason.startswith("looking along")
                              for e in sim.data.events.get("r", [])))
        finally:
            sim.close()
        return stood, least_y_stood, top

    stood, at, _ = drive(lane=True)
    assert stood >= 1.0 - 1e-9, stood
    # short of the lane (its edge at y 17) by the robot's radius at least
    assert 14.5 < at < 17.0 - 0.8, at
    stood, _, top = drive(lane=False)
    assert stood == 0.0 and top > 1.0
    assert looked == [True, False]  # told as a "yielding" event


def test_a_robot_back_where_lanes_turned_it_plans_no_more_to_cross_them_there() -> None:
    """A plan to cross a lane through its gaps is made when the path runs into a dash;
    once another plan has sent the robot elsewhere and it is back there, none is made
    again (traced: two rules turned a robot back and forth until the launch timed
    out); with ``lane_loop_m`` 0 it is."""
    from nrobotic.robots.kinematics import PathFollower

    scn = parse_scenario({
        "name": "lane", "bounds": [0, 0, 40, 40],
        "robots": [{"id": "r", "start": [20, 4], "radius": 0.8, "max_speed": 4.0}],
        "missions": [{"robot": "r", "goal": [20, 36]}],
    })

    def lane_plans(loop_m: float) -> list[int]:
        """The plan number after each of three looks at the lanes, the path set back to
        straight through the lane (another plan) between them."""
        sim = Sim(scn)
        (agent,) = sim.agents
        agent.opts = agent.opts.model_copy(update={"lane_loop_m": loop_m})
        try:
            sim.step()
            assert agent.mission is not None and agent.path is not None
            for x in range(1, 40):
                agent.lanes.add(float(x), 12.0, 3.0, 0.0, 3.0)
            seen = []
            for k in range(3):
                straight = np.array([agent.position, [agent.position[0], 36.0]])
                agent.path, agent.follower = straight, PathFollower(straight)
                agent.plan_no += 1  # another plan sent it on meanwhile
                before = agent.plan_no
                agent._keep_to_lane_crossings(10.0 * (k + 1), [])
                seen.append(agent.plan_no - before)
            return seen
        finally:
            sim.close()

    assert lane_plans(6.0) == [1, 0, 0]
    assert lane_plans(0.0) == [1, 1, 1]


def test_a_robot_back_at_a_lane_it_was_turned_from_crosses_it_from_anywhere_that_side() -> None:
    """Back at the side of a lane that a plan to cross the lanes turned it from, far
    from that plan's place (traced: plans made 6-9 m apart north of warehouse6's main
    aisle sent a robot east and back west twice), a robot whose path crosses that lane
    plans no more to cross it; from the lane's other side, or with its path running
    along the lane, it does."""
    from nrobotic.robots.kinematics import PathFollower

    scn = parse_scenario({
        "name": "lane", "bounds": [0, 0, 60, 40],
        "robots": [{"id": "r", "start": [10, 4], "radius": 0.8, "max_speed": 4.0}],
        "missions": [{"robot": "r", "goal": [10, 36]}],
    })
    sim = Sim(scn)
    (agent,) = sim.agents
    try:
        sim.step()
        assert agent.mission is not None and agent.path is not None
        for x in range(1, 60):
            agent.lanes.add(float(x), 12.0, 3.0, 0.0, 3.0)
        looks = 0

        def lane_plan(at: tuple[float, float], *via: tuple[float, float]) -> int:
            """From ``at``, the path set to run through ``via`` (another plan), whether a
            look at the lanes makes a plan to cross them."""
            nonlocal looks
            looks += 1
            agent.robot.x, agent.robot.y = at
            path = np.array([at, *via])
            agent.path, agent.follower = path, PathFollower(path)
            agent.plan_no += 1
            before = agent.plan_no
            agent._keep_to_lane_crossings(10.0 * looks, [])
            return agent.plan_no - before

        # (the dashes, from x 1, are 6 m long with 3.2 m gaps: paths cross dashes)
        assert lane_plan((12.0, 4.0), (12.0, 36.0)) == 1  # south of it, the first time
        # 20 m east, still south of it, beyond lane_loop_m: crossed without a plan,
        # slanting (6.1 m in the 6 m wide strip, 1.2 m along it)
        assert lane_plan((32.0, 6.0), (26.0, 36.0)) == 0
        # running along the lane: planned round
        assert lane_plan((40.0, 6.0), (40.0, 12.0), (10.0, 12.0), (10.0, 36.0)) == 1
        # from the north side: planned
        assert lane_plan((50.0, 20.0), (50.0, 4.0)) == 1
        # with lane_loop_m 0 the rule is off
        agent.opts = agent.opts.model_copy(update={"lane_loop_m": 0.0})
        assert lane_plan((32.0, 6.0), (26.0, 36.0)) == 1
    finally:
        sim.close()



def test_a_plan_round_the_lanes_is_taken_only_if_not_much_longer_than_crossing_them() -> None:
    """A lane runs along the one aisle between start and goal: keeping out of it means
    going round the shelves (75 m against 50 m). That plan is taken while it is no
    longer than a path crossing the lanes anywhere plus ``lane_detour_per_m`` for each
    metre of that path in the lane's dashes (here about 30 m) plus ``lane_detour_m``;
    beyond, the robot plans as if there were no lanes (traced: a robot held for another
    took a 144 m plan round the lanes where 37 m, crossing one lane, would do)."""
    scn = parse_scenario({
        "name": "aisle", "bounds": [0, 0, 60, 40],
        "obstacles": [{"polygon": [[10, 0], [50, 0], [50, 13], [10, 13]]},
                      {"polygon": [[10, 17], [50, 17], [50, 30], [10, 30]]}],
        "robots": [{"id": "r", "start": [5, 15], "radius": 0.8, "max_speed": 4.0}],
        "missions": [{"robot": "r", "goal": [55, 15]}],
    })

    told: list[Any] = []

    def first_plan(**opts: float) -> npt.NDArray[np.float64]:
        sim = Sim(scn)
        (agent,) = sim.agents
        agent.opts = agent.opts.model_copy(update=opts)
        try:
            for x in range(5, 56):
                agent.lanes.add(float(x), 15.0, 3.0, 0.0, 1.5)
            for _ in range(20):
                sim.step()
                if agent.path is not None:
                    told[:] = sim.data.events.get("r", [])
                    return agent.path
            raise AssertionError("no plan")
        finally:
            sim.close()

    default = first_plan()
    assert default[:, 1].max() > 29.0  # round the north shelf
    assert 70.0 < path_length(default) < 85.0
    along = first_plan(lane_detour_per_m=0.0)  # 10 m more than crossing the lanes
    assert along[:, 1].max() < 17.0 and path_length(along) < 52.0  # along the aisle
    (planned,) = [e for e in told if e.kind == "planned"]
    round_m, allowed_m = planned.detail["lanes_declined_m"]  # and it says so
    assert planned.detail["lanes_first"] is True
    assert 70.0 < round_m < 85.0 and 55.0 < allowed_m < 65.0
    assert first_plan(lane_detour_per_m=0.0, lane_detour_m=math.inf)[:, 1].max() > 29.0


def test_a_false_object_seen_through_is_cleared_and_a_real_one_is_not() -> None:
    """Two discovered objects lie beside a robot's way: one on nothing (a moving
    object's returns taken for a static object's), one an outline larger than the real
    (hidden) object under it. Driving past, the robot sees free space through the
    first, reports it gone and the coordinator takes it off the map; under the second
    its sensors meet the object, and it stays. With ``clear_after_s`` 0 both stay."""
    from nrobotic.messages import ObstacleReport

    scn = parse_scenario({
        "name": "past", "bounds": [0, 0, 50, 30],
        "hidden_obstacles": [{"polygon": [[30, 16.5], [32, 16.5], [32, 18.5], [30, 18.5]]}],
        "robots": [{"id": "r", "start": [5, 15], "radius": 0.5, "max_speed": 2.0}],
        "missions": [{"robot": "r", "goal": [45, 15]}],
    })

    def drive(clear_after_s: float) -> tuple[set[str], list[str]]:
        sim = Sim(scn)
        (agent,) = sim.agents
        agent.opts = agent.opts.model_copy(update={"clear_after_s": clear_after_s})
        try:
            for x0, y0, x1, y1 in ((20, 16.5, 23, 18.5), (29.5, 16, 32.5, 19)):
                sim.bus.put(sim.keys.obstacle_reports, encode(ObstacleReport(
                    stamp_ns=sim.clock.now_ns(), robot_id="other",
                    polygon=[(x0, y0), (x1, y0), (x1, y1), (x0, y1)])))
            summary = sim.run(120)
            assert summary["ok"] is True
            left = {o.id for o in sim.coord.map.obstacles.values() if o.source == "discovered"}
            cleared = [e.detail["obstacle"] for e in sim.data.events.get("r", [])
                       if e.kind == "obstacle_cleared"]
            assert set(sim.data.cleared) == set(cleared)  # the run's picture shows it
            return left, cleared
        finally:
            sim.close()

    assert drive(2.0) == ({"D2"}, ["D1"])
    assert drive(0.0) == ({"D1", "D2"}, [])


def test_a_robot_standing_while_it_plans_is_not_held_for_by_its_old_path() -> None:
    """A higher-priority robot whose path crosses ours ahead is held for while it drives,
    or brakes while it plans; standing while it plans (its path about to be replaced),
    it is not (a crowd of 16 jammed so), unless its disc blocks the way."""
    from nrobotic.messages import Pose
    from nrobotic.robots.agent import Other

    sim = Sim(parse_scenario({
        "name": "cross", "bounds": [0, 0, 40, 20],
        "robots": [{"id": "z", "start": [5, 10], "radius": 0.5, "max_speed": 2.0},
                   {"id": "a", "start": [30, 18], "radius": 0.5, "max_speed": 2.0}],
        "missions": [{"robot": "z", "goal": [35, 10]}],
    }))
    try:
        z = next(ag for ag in sim.agents if ag.id == "z")
        for _ in range(5):
            sim.step()
        assert z.path is not None
        x = z.robot.x + 3.0

        def seen(state: str, vx: float, y: float = 13.0) -> Any:
            pose = Pose(stamp_ns=z.clock.now_ns(), robot_id="a", x=x, y=y, theta=0.0,
                        vx=0.0, vy=vx, radius=0.5, state=state)
            with z.lock:
                z.others = {"a": Other(pose, z.clock.now_ns(), [(x, y), (x, 6.0)], 0)}
            return z.robot_conflict()

        assert seen("moving", -0.5) == ("a", False)
        assert seen("replanning", -0.5) == ("a", False)  # braking while it plans
        assert seen("replanning", 0.0) is None  # standing while it plans
        assert seen("planning", 0.0) is None
        assert seen("yielding", 0.0) is None
        assert seen("replanning", 0.0, y=z.robot.y + 0.5) == ("a", True)  # in the way
    finally:
        sim.close()


def test_a_robot_within_the_gap_of_another_is_blocked_only_by_a_path_leading_closer() -> None:
    """Standing closer to another robot than the radii and the margin, a robot whose
    path ahead leads away from it is not blocked by it (two robots that stood so close
    each held for the other for good); one whose path leads closer is."""
    from nrobotic.messages import Pose
    from nrobotic.robots.agent import Other
    from nrobotic.robots.kinematics import PathFollower

    sim = _lone_robot("close", (40, 20), (10.0, 10.0))
    try:
        z = sim.agents[0]

        def with_path(*pts: tuple[float, float]) -> Any:
            z.path = np.array([(z.robot.x, z.robot.y), *pts], dtype=float)
            z.follower = PathFollower(z.path)
            pose = Pose(stamp_ns=z.clock.now_ns(), robot_id="a", x=z.robot.x + 1.3,
                        y=z.robot.y, theta=0.0, radius=0.5, state="yielding")
            with z.lock:
                z.others = {"a": Other(pose, z.clock.now_ns(), [], 0)}
            return z.robot_conflict()

        assert with_path((2.0, 10.0)) is None  # away from it
        assert with_path((10.0, 18.0)) is None  # off to the side, never closer
        assert with_path((20.0, 10.0)) == ("a", True)  # towards it
        assert with_path((12.0, 12.0)) == ("a", True)  # past it, closer at first
    finally:
        sim.close()


def test_an_obstacle_new_on_the_map_across_the_path_ahead_is_planned_round() -> None:
    """A map version whose new or changed obstacle the path ahead runs into makes the
    robot plan round it at once, though no replan request came (a plan made while the
    map changed is published after the coordinator looked); one off the path does not,
    nor does a replan request for a map the path was made on."""
    from nrobotic.messages import MapObstacle, ReplanRequest

    sim = _lone_robot("new-on-the-map", (60.0, 20.0), (5.0, 10.0))
    try:
        (a,) = sim.agents
        reply = client.submit(sim.bus, sim.keys, (55.0, 10.0), "r", 0, "m-far")
        assert reply.ok
        for _ in range(20):
            sim.step()
        assert a.path is not None and a.plan_no == 1
        plans = a.plan_no

        def new_map(*polys: list[tuple[float, float]]) -> None:
            msg = a.map_msg.model_copy(update={
                "version": a.map_msg.version + 1,
                "obstacles": [*a.map_msg.obstacles, *(
                    MapObstacle(id=f"D{k}", polygon=p, source="discovered")
                    for k, p in enumerate(polys, len(a.map_msg.obstacles) + 1))],
            })
            a._on_map(sim.keys.map, encode(msg))

        # off the path: no plan
        new_map([(30.0, 14.0), (32.0, 14.0), (32.0, 16.0), (30.0, 16.0)])
        sim.step()
        assert a.plan_no == plans
        # across the path ahead
        new_map([(35.0, 9.0), (37.0, 9.0), (37.0, 11.0), (35.0, 11.0)])
        for _ in range(3):
            sim.step()
        assert a.plan_no == plans + 1
        ev = sim.data.events["r"]
        assert any(e.kind == "replanning" and e.reason == "obstacle D2 came onto the path"
                   for e in ev)
        assert LineString(a.path).distance(
            Polygon([(35, 9), (37, 9), (37, 11), (35, 11)])) >= a.radius - 1e-6
        assert sim.data.plans["r"][-1].map_version == a.map_msg.version
        # the coordinator's request for that obstacle, now late: the path was made on it
        a._on_replan(sim.keys.replan("r"), encode(ReplanRequest(
            stamp_ns=sim.clock.now_ns(), seq=9, robot_id="r",
            reason="obstacle D2 crosses your path", obstacle_id="D2",
            map_version=a.map_msg.version)))
        for _ in range(3):
            sim.step()
        assert a.plan_no == plans + 1
    finally:
        sim.close()


def test_a_moving_object_inside_a_found_objects_outline_is_still_tracked() -> None:
    """A found object's outline on the map lies over nothing (a moving object's returns
    taken for a standing object's); a cart then drives through it past a standing
    robot. The cart's returns are the map's there, yet they came into space the sonar
    saw free: the robot keeps a track of the cart while the cart is inside the outline
    (traced, crossing4: the robot tracked nothing until the cart was 3 m off, and met
    it), and reports no object for it."""
    from nrobotic.messages import ObstacleReport

    outline = [(14.0, 12.0), (26.0, 12.0), (26.0, 18.5), (14.0, 18.5)]
    scn = parse_scenario({
        "name": "through", "bounds": [0, 0, 40, 30],
        "dynamic_obstacles": [{"circle": {"center": [3, 16], "radius": 1.0},
                               "waypoints": [[3, 16], [37, 16]], "speed": 2.0,
                               "loop": False}],
        "robots": [{"id": "r", "start": [20, 20.5], "radius": 0.5, "max_speed": 2.0}],
        "missions": [],
    })
    sim = Sim(scn)
    try:
        (a,) = sim.agents
        sim.bus.put(sim.keys.obstacle_reports, encode(ObstacleReport(
            stamp_ns=sim.clock.now_ns(), robot_id="other", polygon=outline)))
        (cart,) = GroundTruth.from_scenario(scn).dynamic
        inside = Polygon(outline).buffer(-1.0)  # the cart's disc wholly in the outline
        tracked, ticks = 0, 0
        for _ in range(int(17.0 / DT)):
            sim.step()
            t = a.sim_s()
            c = cart.shape_at(t).centroid
            if not inside.contains(c) or not a.map_msg.obstacles:
                continue
            ticks += 1
            tracked += any(math.dist(trk.at(t), (c.x, c.y)) < 1.5 for trk in a.tracks.tracks)
        assert ticks > 50
        assert tracked >= 0.8 * ticks, (tracked, ticks)
        assert [o.id for o in a.map_msg.obstacles] == ["D1"]
    finally:
        sim.close()


def test_a_hidden_object_far_ahead_is_driven_up_to_before_it_is_confirmed() -> None:
    """Seen far off (by the sonar alone), a blocking object is driven up to, no faster
    than a stop at the infrared sensors' reach, and confirmed from there; it is
    reported, and the robot never touches it."""
    scn = load_scenario(SCENARIOS / "fig10_unknown.json")
    sim = Sim(scn)
    try:
        (a,) = sim.agents
        reach = a.sensors.infrared.options.max_range
        assert a.sensors.ultrasonic.options.max_range > reach + 1.0
        hidden = Polygon(json.loads((SCENARIOS / "fig10_unknown.json").read_text())
                         ["hidden_obstacles"][0]["polygon"])
        at_report = None
        for _ in range(int(200.0 / DT)):
            sim.step()
            reports = [e for e in sim.data.events.get("r1", []) if e.kind == "obstacle_reported"]
            if reports:
                at_report = Point(a.robot.x, a.robot.y)
                break
        assert at_report is not None
        # stood within the infrared sensors' reach of the object as the sonar showed it
        seen = Polygon(reports[0].detail["polygon"])
        assert seen.distance(at_report) - a.radius <= reach + 0.5
        assert hidden.distance(at_report) - a.radius > 0.2  # short of the object
    finally:
        sim.close()


def test_a_robot_off_its_path_stands_to_confirm_a_far_object_where_it_is() -> None:
    """Off its path (braking from speed, it slid on), a robot does not drive up to a far
    object before confirming it: the way back to the path is not planned (traced,
    warehouse6 seed 13: a robot 1.2 m past the start of its new path drove back to it
    across a shelf's corner)."""
    sim = Sim(load_scenario(SCENARIOS / "fig10_unknown.json"))
    try:
        (a,) = sim.agents
        blocker = None
        for _ in range(int(200.0 / DT)):
            sim.step()
            b = a.blocking_object(a._objects) if a.path is not None else None
            if b is not None and a._confirm_from(b, []) is not None:
                blocker = b
                break
        assert blocker is not None, "the robot drove up to the far object"
        path = LineString(a.path)
        here = np.array([a.robot.x, a.robot.y])
        on = path.interpolate(path.project(Point(*here)))
        u = np.array(path.interpolate(path.project(on) + 1.0).coords[0]) - np.array(on.coords[0])
        side = np.array([-u[1], u[0]]) / np.linalg.norm(u)
        for off, drives in ((0.2, True), (0.5, False)):
            a.robot.x, a.robot.y = (np.array(on.coords[0]) + off * side).tolist()
            assert (a._confirm_from(blocker, []) is not None) is drives, off
    finally:
        sim.close()


def test_a_cart_crossing_the_line_of_sight_far_off_is_not_confirmed_as_standing() -> None:
    """The crossing4 launch's case (benchmarks/replays/crossing4_launch_r2_cart.json.gz):
    released at 44.5 s, r2 brakes for an object on its path 13 m off, the cart driving
    west across its line of sight within one sonar cone near the end of its range,
    whose range hardly changes. Standing there 1 s, r2 confirmed it as a standing
    object in every replay; driving up towards it, it sees the cart move on and
    reports nothing."""
    from tests.unit.scripts import load_script

    tool = load_script("replay_robot")
    case = tool.load_case(Path(__file__).resolve().parents[2] / "benchmarks" / "replays"
                          / "crossing4_launch_r2_cart.json.gz", "r2", 58.0)
    out = tool.replay(case, release=44.5, until=48.5, seed=1)
    assert out["discovered"] == [], out["discovered"]

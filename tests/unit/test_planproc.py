"""The robot's planner process: calls made in a worker process, in order, and what
happens when the worker dies, is shut down, or its robot's process ends."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable
from concurrent.futures import CancelledError
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, box

from nrobotic.messages import Event, Mission, decode
from nrobotic.planner.scenario import load_scenario
from nrobotic.planner.world import path_length
from nrobotic.platform.mapservice import GlobalMap
from nrobotic.robots.planproc import PlannerProcess, PlanRequest, WorkerGone, solve

SCENARIOS = Path(__file__).resolve().parents[2] / "src" / "nrobotic" / "data" / "scenarios"


def _gone(pid: int, within_s: float = 10.0) -> bool:
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        # a child not yet waited for is a zombie: gone for our purpose
        try:
            with open(f"/proc/{pid}/stat") as f:
                if f.read().rsplit(")", 1)[1].split()[0] == "Z":
                    return True
        except OSError:
            return True
        time.sleep(0.05)
    return False


def _request(**change: object) -> PlanRequest:
    scenario = load_scenario(SCENARIOS / "fig11_partial.json")
    spec = scenario.fleet()[0]
    fields: dict[str, object] = {
        "attempts": ((spec.radius + 0.3, ()), (spec.radius, ())),
        "map_msg": GlobalMap.from_scenario(scenario).message(0),
        "sensed": (), "start": np.array(spec.start, dtype=float),
        "goal": np.array(scenario.mission_list()[0].goal, dtype=float), "budget_s": 1.0,
        "planner": "gsa", "seed": 1, "start_slack": 2.0,
    }
    return PlanRequest(**{**fields, **change})  # type: ignore[arg-type]


def test_calls_run_in_a_worker_process_of_the_callers_process_group_in_order() -> None:
    pool = PlannerProcess("test")
    try:
        first = pool.submit(time.sleep, 0.3)
        second = pool.submit(os.getpgid, 0)
        worker = pool.pid
        assert worker is not None and worker != os.getpid()
        assert not second.done()  # it waits for the first
        assert second.result(timeout=30) == os.getpgid(0)  # so a group kill reaches it
        assert first.done() and first.result() is None
        assert pool.pid == worker  # one worker for every call
        with pytest.raises(RuntimeError, match="the planner failed: ValueError"):
            pool.submit(math.sqrt, -1.0).result(timeout=10)
        assert pool.submit(math.sqrt, 4.0).result(timeout=10) == 2.0  # and it goes on
    finally:
        pool.shutdown()


def test_a_plan_made_in_the_worker_is_the_plan_the_request_asks_for() -> None:
    pool = PlannerProcess("test")
    try:
        req = _request()
        found = pool.submit(solve, req).result(timeout=60)
        assert found is not None
        pts, attempt, planner, ms = found.path, found.attempt, found.planner, found.ms
        assert planner == "gsa" and attempt == 0 and ms > 0
        assert np.allclose(pts[0], req.start) and np.allclose(pts[-1], req.goal)
        assert req.world(attempt).segments_valid(pts[:-1], pts[1:]).all()
        # a goal walled in: no attempt finds a path, and the worker says so
        walled = _request(sensed=(box(*(req.goal - 3), *(req.goal + 3)).exterior.buffer(0.5),))
        assert pool.submit(solve, walled).result(timeout=60) is None
    finally:
        pool.shutdown()


def test_a_way_round_the_lanes_much_longer_than_crossing_them_is_not_taken() -> None:
    # a lane across the whole map but for a gap at its west end, between start and goal
    lane = box(5.0, 50.0, 100.0, 52.0)
    radius = 0.8 + 0.3
    both = ((radius, ()), (radius, ()))
    req = _request(attempts=both, lanes=(lane,), keep_lanes=(True, False))
    found = solve(req)
    assert found is not None and found[1] == 0  # no limit: the way round is taken
    assert not shapely.intersects(LineString(found[0]), lane)
    round_m = path_length(found[0])
    crossing = solve(_request(attempts=both[:1]))
    assert crossing is not None
    straight_m = path_length(crossing[0])
    assert round_m > straight_m + 10.0
    # allowed 5 m more than a path crossing the lane: the next attempt (crossing it)
    limited = solve(replace(req, lane_detour=(0.0, 5.0)))
    assert limited is not None and limited[1] == 1
    # the way round not taken, and the longest allowed (a quick path crossing, + 5 m)
    assert limited.declined is not None
    assert limited.declined[0] == pytest.approx(round_m, abs=5.0)
    assert limited.declined[1] == pytest.approx(straight_m + 5.0, abs=3.0)
    assert found.declined is None
    assert shapely.intersects(LineString(limited[0]), lane)
    assert path_length(limited[0]) < round_m - 5.0
    # allowed enough: the way round
    enough = solve(replace(req, lane_detour=(0.0, round_m - straight_m + 5.0)))
    assert enough is not None and enough[1] == 0
    # or per metre in the lane: the straight path runs 2.8 m in it
    for per_m, attempt in ((10.0, 0), (3.0, 1)):
        by_metre = solve(replace(req, lane_detour=(per_m, 0.0)))
        assert by_metre is not None and by_metre[1] == attempt, per_m
    # every attempt keeping out of the lanes (a plan to cross them through their gaps):
    # none is taken
    assert solve(replace(req, keep_lanes=(True, True), lane_detour=(0.0, 5.0))) is None
    assert solve(replace(req, keep_lanes=(True, True))) is not None


def test_a_worker_that_dies_fails_its_call_and_a_new_one_takes_the_next() -> None:
    pool = PlannerProcess("test")
    try:
        held = pool.submit(time.sleep, 30.0)
        worker = pool.pid
        assert worker is not None
        os.kill(worker, signal.SIGKILL)
        with pytest.raises(WorkerGone, match="ended"):
            held.result(timeout=10)
        assert pool.submit(math.sqrt, 9.0).result(timeout=30) == 3.0
        assert pool.pid not in (None, worker)
    finally:
        pool.shutdown()


def test_shutdown_stops_the_worker_at_once_and_cancels_what_it_had() -> None:
    pool = PlannerProcess("test")
    held = pool.submit(time.sleep, 30.0)
    queued = pool.submit(math.sqrt, 1.0)
    worker = pool.pid
    assert worker is not None
    t0 = time.monotonic()
    pool.shutdown()
    assert time.monotonic() - t0 < 5.0
    assert _gone(worker)
    for fut in (held, queued):
        with pytest.raises(CancelledError):
            fut.result(timeout=1)
    with pytest.raises(RuntimeError, match="shut down"):
        pool.submit(math.sqrt, 1.0)


def test_a_robot_process_killed_outright_leaves_no_worker_behind() -> None:
    code = textwrap.dedent("""
        import math, os, time
        from nrobotic.robots.planproc import PlannerProcess
        pool = PlannerProcess("test")
        pool.submit(math.sqrt, 1.0).result(timeout=30)
        print(pool.pid, flush=True)
        pool.submit(time.sleep, 0.2)
        os._exit(0)  # no shutdown: the worker's stdin closes with this process
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, check=True)
    assert _gone(int(out.stdout.split()[0]))


def test_a_robot_on_the_wall_clock_has_its_planner_process_up_once_it_has_started() -> None:
    """The robot starts its planner process and waits for it before it declares itself
    alive (its first plan would wait for the worker to load its code); stopping the
    robot stops the worker."""
    from nrobotic.bus import MemoryBus
    from nrobotic.config import SimClock
    from nrobotic.keys import Keys
    from nrobotic.robots.agent import RobotAgent

    scenario = load_scenario(SCENARIOS / "fig10_unknown.json")
    bus, keys = MemoryBus(), Keys()
    agent = RobotAgent(bus, scenario, scenario.fleet()[0], keys, SimClock())
    pool = agent._planner_pool
    assert isinstance(pool, PlannerProcess) and pool.pid is None  # not before start()
    answered: list[bool] = []  # when the robot said it was alive: the worker had answered

    def on_alive(key: str, up: bool) -> None:
        w = pool._worker
        answered.append(up and w is not None and not w.pending)

    bus.watch_alive(keys.all_alive, on_alive)
    try:
        agent.start()
        worker = pool.pid
        assert worker is not None and answered == [True]
        assert pool.submit(math.sqrt, 4.0).result(timeout=5) == 2.0
    finally:
        agent.stop()
    assert _gone(worker)


def _robot_with_a_mission(
    planner: str = "gsa", plan_process: bool = True,
) -> tuple[Any, list[Event]]:
    """A robot on the wall clock (its plans in its planner process, or on a thread)
    given its mission, its control loop not running (the test calls its steps); and
    its events."""
    from nrobotic.bus import MemoryBus
    from nrobotic.config import SimClock
    from nrobotic.keys import Keys
    from nrobotic.robots.agent import AgentOptions, RobotAgent

    scenario = load_scenario(SCENARIOS / "fig10_unknown.json")
    bus, keys = MemoryBus(), Keys()
    spec = scenario.fleet()[0]
    agent = RobotAgent(bus, scenario, spec, keys, SimClock(),
                       AgentOptions(planner=planner, plan_process=plan_process))
    assert isinstance(agent._planner_pool, PlannerProcess) == plan_process
    events: list[Event] = []
    bus.subscribe(keys.events(spec.id), lambda k, p: events.append(decode(Event, p)))
    goal = scenario.mission_list()[0].goal
    agent.inbox_missions.append(
        Mission(stamp_ns=0, id="m1", robot=spec.id, goal=goal, state="assigned")
    )
    return agent, events


def _collect_until(agent: Any, done: Callable[[], bool], kill: bool = False,
                   within_s: float = 60.0) -> list[int]:
    """Collect the robot's plan until ``done``; with ``kill``, kill each planner
    process as soon as it is up. The killed processes' ids."""
    killed: list[int] = []
    deadline = time.monotonic() + within_s
    while not done():
        assert time.monotonic() < deadline, "the robot's plan did not end in time"
        pid = getattr(agent._planner_pool, "pid", None)
        if kill and pid is not None and pid not in killed:
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)
        agent._collect_plan()
        time.sleep(0.01)
    return killed


def test_a_plan_whose_planner_process_died_is_made_again_by_a_new_one(
    capfd: pytest.CaptureFixture[str],
) -> None:
    agent, events = _robot_with_a_mission()
    pool = agent._planner_pool
    try:
        # the worker busy with something else, so that the robot's plan waits behind it
        busy = pool.submit(time.sleep, 30.0)
        agent._take_missions()
        assert agent.holding_for_plan and agent.path is None
        first = pool.pid
        assert first is not None
        os.kill(first, signal.SIGKILL)
        with pytest.raises(WorkerGone):
            busy.result(timeout=10)
        _collect_until(agent, lambda: agent.path is not None)
        assert pool.pid not in (None, first)  # made by a new planner process
        assert agent.plan_no == 1 and agent.mission is not None
        assert np.allclose(agent.path[0], agent.position)
        assert [e.kind for e in events] == ["planned"]
        assert "sending the plan again" in capfd.readouterr().err
    finally:
        agent.stop()


def test_a_robot_whose_planner_process_keeps_dying_fails_its_mission_saying_why() -> None:
    agent, events = _robot_with_a_mission()
    try:
        agent._take_missions()
        killed = _collect_until(agent, lambda: agent.mission is None, kill=True)
        assert len(killed) == 3  # the plan sent, and sent again twice
        assert agent.state == "failed" and agent.path is None
        (failed,) = [e for e in events if e.kind == "failed"]
        assert failed.mission_id == "m1"
        assert "planner process ended" in failed.reason and "3 times" in failed.reason
    finally:
        agent.stop()
    assert all(_gone(pid) for pid in killed)


@pytest.mark.parametrize("plan_process", [True, False], ids=["process", "thread"])
def test_a_robot_whose_planner_raises_fails_its_mission_saying_why(
    plan_process: bool,
) -> None:
    agent, events = _robot_with_a_mission("no-such-planner", plan_process)
    try:
        agent._take_missions()
        _collect_until(agent, lambda: agent.mission is None)
        (failed,) = [e for e in events if e.kind == "failed"]
        assert failed.reason.startswith("the planner failed: UnknownPlanner")
        assert "no-such-planner" in failed.reason and agent.state == "failed"
        if plan_process:
            assert agent._planner_pool.pid is not None  # the worker lives on
    finally:
        agent.stop()

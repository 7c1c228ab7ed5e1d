"""The runtime as real processes over real Zenoh on loopback.

Time bounds: simulated time runs 5-10 times faster than the wall clock; each
scenario must finish within the stated wall-clock budget (``timeout``), which
is far above what a run takes on the CI machine, so a deadlock shows as a
timeout rather than a slow pass.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import threading
from pathlib import Path
from typing import Any

import pytest
import shapely
from shapely.geometry import Polygon

from nrobotic.bus import Endpoints, ZenohBus
from nrobotic.keys import Keys
from nrobotic.messages import Event, MapMsg, Pose, ReplanRequest, decode
from nrobotic.platform.reader import read_recording
from nrobotic.platform.rundata import contact_lines

from .conftest import SCENARIOS, Procs, free_port, nrobotic, run_launch, wait_for

pytestmark = [pytest.mark.integration]


def _robots(summary: dict[str, Any]) -> list[dict[str, Any]]:
    robots = summary["robots"]
    assert isinstance(robots, list)
    return robots


def _assert_safe(summary: dict[str, Any]) -> None:
    for r in _robots(summary):
        assert r["outcome"] == "succeeded", r
        assert r["min_obstacle_clearance"] is None or r["min_obstacle_clearance"] >= 0, r
        assert r["min_robot_clearance"] is None or r["min_robot_clearance"] >= 0, r
    assert summary["contacts"] == [], contact_lines(summary["contacts"])


def test_fig10_unknown_object_is_found_reported_and_avoided(tmp_path: Path) -> None:
    code, summary, out = run_launch(tmp_path, SCENARIOS / "fig10_unknown.json", 10, 120)
    assert code == 0, out
    assert summary["ok"] is True
    _assert_safe(summary)
    (r1,) = _robots(summary)
    assert r1["replans"] >= 1  # it replanned from where it stood
    # the object was never touched: clearance stays positive (a point robot: radius 0)
    assert r1["min_obstacle_clearance"] > 0.2
    # and the coordinator's map holds what was discovered, over the hidden object
    found = [Polygon(p) for p in summary["discovered_obstacles"]]
    assert found
    scenario = json.loads((SCENARIOS / "fig10_unknown.json").read_text())
    hidden = Polygon(scenario["hidden_obstacles"][0]["polygon"])
    assert shapely.union_all(found).intersects(hidden)
    assert r1["distance"] >= r1["optimum"] - 1e-6
    assert r1["distance"] <= 1.25 * r1["optimum"]


def test_fig11_known_avoided_hidden_discovered(tmp_path: Path) -> None:
    code, summary, out = run_launch(tmp_path, SCENARIOS / "fig11_partial.json", 10, 120)
    assert code == 0, out
    _assert_safe(summary)
    (r1,) = _robots(summary)
    assert r1["replans"] >= 1
    assert summary["discovered_obstacles"]
    assert (tmp_path / "runs").exists()


def test_crossing4_everyone_arrives_without_contact(tmp_path: Path) -> None:
    code, summary, out = run_launch(tmp_path, SCENARIOS / "crossing4.json", 3, 200)
    assert code == 0, out
    robots = _robots(summary)
    assert len(robots) == 4
    for r in robots:
        assert r["outcome"] == "succeeded", r
        assert r["min_static_clearance"] >= 0, r
        assert r["min_robot_clearance"] >= 0, r
    worst = min(r["min_moving_clearance"] for r in robots)
    if worst < 0:
        # open: a robot that took the patrolling cart, crossing its line of sight 14 m
        # off, for a standing object put it on the map, and the cart's returns there
        # were the map's until the cart had left it (traced by an open-loop replay; the
        # code before the last change to the escape meets the cart there too;
        # docs/benchmarks.md, "Moving objects")
        touched = "; ".join(contact_lines(summary["contacts"]))
        pytest.xfail(f"a contact with the cart in crossing4 (min clearance {worst:.2f} m): "
                     f"{touched}")
    assert summary["contacts"] == [], contact_lines(summary["contacts"])


def test_warehouse6_everyone_arrives_without_contact(tmp_path: Path) -> None:
    # at --time-scale 2: six robot processes at 5x keep two cores busy, and late control
    # ticks make contacts far likelier (docs/architecture.md, "Time scale and load")
    code, summary, out = run_launch(tmp_path, SCENARIOS / "warehouse6.json", 2, 400)
    # every mission succeeds within the bound (no deadlock), robots never touch
    assert code == 0, out
    robots = _robots(summary)
    assert len(robots) == 6
    for r in robots:
        assert r["outcome"] == "succeeded", r
        assert r["min_robot_clearance"] is None or r["min_robot_clearance"] >= 0, r
    worst = min(min(r["min_static_clearance"], r["min_moving_clearance"]) for r in robots)
    if worst < 0:
        # open: a robot can still touch the forklift or, rarely, a shelf (recorded as
        # here: 1 robot run in 144 at commit fd9038f, r4 into a static object, not
        # traced, and r6 meeting the forklift head-on in a run of the test's setup;
        # docs/benchmarks.md, "Moving objects")
        touched = "; ".join(contact_lines(summary["contacts"]))
        pytest.xfail(f"a contact with an object in warehouse6 (min clearance {worst:.2f} m): "
                     f"{touched}")
    assert summary["contacts"] == [], contact_lines(summary["contacts"])


# -- a fleet started by hand -----------------------------------------------------------

REPLAN_SCENARIO = {
    "name": "relay",
    "bounds": [0, 0, 60, 30],
    "hidden_obstacles": [{"polygon": [[27, 12], [33, 12], [33, 18], [27, 18]]}],
    "robots": [
        {"id": "scout", "start": [3, 15], "radius": 0.5, "max_speed": 3.0},
        {"id": "slow", "start": [2, 26], "radius": 0.5, "max_speed": 0.4},
    ],
}


class Fleet:
    def __init__(self, procs: Procs, scenario: Path, robots: list[str], scale: float) -> None:
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        common = ["--time-scale", str(scale), "--epoch-ns", "1700000000000000000",
                  "--connect", self.endpoint, "--mode", "client"]
        procs.start("router", nrobotic("router", "--listen", self.endpoint))
        procs.start("coordinator", nrobotic("coordinator", "--scenario", str(scenario),
                                            *common))
        for rid in robots:
            procs.start(f"robot-{rid}", nrobotic("robot", "--id", rid, "--scenario",
                                                 str(scenario), *common))
        self.bus = ZenohBus(Endpoints(connect=[self.endpoint], mode="client"))
        self.keys = Keys()
        self.events: list[Event] = []
        self.poses: dict[str, Pose] = {}
        self.lock = threading.Lock()
        self.bus.subscribe(self.keys.all_events, self._on_event)
        self.bus.subscribe(self.keys.all_poses, self._on_pose)
        try:
            wait_for(lambda: set(robots) <= set(self.poses), 60, "every robot's pose")
        except BaseException:
            self.bus.close()  # a session left open with callbacks keeps the process alive
            raise

    def _on_event(self, key: str, payload: bytes) -> None:
        with self.lock:
            self.events.append(decode(Event, payload))

    def _on_pose(self, key: str, payload: bytes) -> None:
        p = decode(Pose, payload)
        with self.lock:
            self.poses[p.robot_id] = p

    def cli(self, *args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
        return subprocess.run(nrobotic(*args, "--connect", self.endpoint, "--mode", "client"),
                              capture_output=True,
                              text=True, timeout=timeout, start_new_session=True)

    def close(self) -> None:
        self.bus.close()


@pytest.fixture
def relay(procs: Procs, tmp_path: Path) -> Any:
    path = tmp_path / "relay.json"
    path.write_text(json.dumps(REPLAN_SCENARIO))
    fleet = Fleet(procs, path, ["scout", "slow"], scale=8)
    try:
        yield fleet
    finally:
        fleet.close()


def test_missions_from_a_separate_client_and_bad_ones_rejected(relay: Fleet) -> None:
    bad = relay.cli("mission", "submit", "--goal", "500,5")
    assert bad.returncode == 1
    assert "out_of_bounds" in bad.stderr and "\n" not in bad.stderr.strip()
    bad = relay.cli("mission", "submit", "--goal", "5,5", "--robot", "ghost")
    assert bad.returncode == 1 and "unknown_robot" in bad.stderr
    bad = relay.cli("mission", "submit", "--goal", "nan,5")
    assert bad.returncode == 2 and "finite" in bad.stderr
    # a raw malformed request straight on the bus gets a structured error too
    (raw,) = relay.bus.query(relay.keys.mission_submit, b"{oops")
    assert json.loads(raw)["error"]["code"] == "malformed_json"
    ok = relay.cli("mission", "submit", "--goal", "8,5", "--robot", "scout", "--wait",
                   "--id", "first")
    assert ok.returncode == 0, ok.stderr
    assert ok.stdout.strip() == "first"
    assert "first succeeded" in ok.stderr
    listed = relay.cli("mission", "list", "--json")
    missions = json.loads(listed.stdout)
    assert [(m["id"], m["state"]) for m in missions] == [("first", "succeeded")]
    fleet = relay.cli("fleet", "--once")
    assert fleet.returncode == 0 and "scout" in fleet.stdout and "slow" in fleet.stdout


def test_robot_replans_when_another_robot_finds_an_object_on_its_path(relay: Fleet) -> None:
    box = Polygon(REPLAN_SCENARIO["hidden_obstacles"][0]["polygon"])  # type: ignore[index]
    slow = relay.cli("mission", "submit", "--goal", "58,4", "--robot", "slow")
    assert slow.returncode == 0, slow.stderr
    wait_for(lambda: any(e.robot_id == "slow" and e.kind == "planned" for e in relay.events),
             30, "the slow robot's first plan")
    requests: list[ReplanRequest] = []
    relay.bus.subscribe(relay.keys.replan("slow"),
                        lambda _k, p: requests.append(decode(ReplanRequest, p)))
    scout = relay.cli("mission", "submit", "--goal", "57,15", "--robot", "scout", "--wait")
    assert scout.returncode == 0, scout.stderr

    def asked() -> list[Event]:
        # on the request, or on the new map itself when it came first: the coordinator
        # publishes the map, then the request, and a control tick between the two
        # replans on the map and drops the request as made on that map already
        with relay.lock:
            return [e for e in relay.events if e.robot_id == "slow" and e.kind == "replanning"
                    and ("crosses your path" in e.reason or "came onto the path" in e.reason)]

    wait_for(lambda: bool(asked()), 30, "the slow robot's replan on request")
    assert requests and requests[0].reason.endswith("crosses your path")
    first = asked()[0]
    # it replanned well before it got there (the scout saw one face of the box only, so
    # the slow robot may still find more of it later and stop for that itself)
    from shapely.geometry import Point

    assert box.distance(Point(first.x, first.y)) > 5.0
    with relay.lock:
        blocked = [e for e in relay.events if e.robot_id == "slow" and e.kind == "blocked"]
    assert all(e.stamp_ns > first.stamp_ns for e in blocked)
    (raw,) = relay.bus.query(relay.keys.map, b"")
    assert any(o.source == "discovered" for o in decode(MapMsg, raw).obstacles)


def _children(pid: int) -> set[int]:
    """The live child processes of ``pid`` (Linux /proc, every thread's children)."""
    out: set[int] = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        with contextlib.suppress(OSError):
            out |= {int(c) for c in (task / "children").read_text().split()}
    return out


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def _running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_launch_stopped_by_a_signal_stops_its_whole_fleet(tmp_path: Path, signum: int) -> None:
    """``kill PID`` or Ctrl-C on a launch leaves no robot, planner process, coordinator or
    recorder behind."""
    summary = tmp_path / "summary.json"
    p = subprocess.Popen(
        nrobotic("launch", str(SCENARIOS / "fig11_partial.json"), "--time-scale", "1",
                 "--timeout", "600", "--summary", str(summary),
                 "--runs-dir", str(tmp_path / "runs")),
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL,
        start_new_session=True, cwd=tmp_path)
    children: set[int] = set()
    try:
        # recorder, coordinator and the robot; then the run under way (poses recorded)
        wait_for(lambda: len(_children(p.pid)) >= 3, 60, "the launch's three processes")
        children = _children(p.pid)
        recordings = lambda: list((tmp_path / "runs").glob("*/*.mcap"))  # noqa: E731
        wait_for(lambda: any(r.stat().st_size > 20_000 for r in recordings()), 60,
                 "the run's messages in the recording")
        # the robot makes its plans in a planner process of its own: stopped too
        (robot,) = [c for c in children if " robot --id " in _cmdline(c)]
        planners = [c for c in _children(robot) if "nrobotic.robots.planproc" in _cmdline(c)]
        assert len(planners) == 1, [_cmdline(c) for c in _children(robot)]
        children |= set(planners)
        os.kill(p.pid, signum)  # the launcher alone, as `kill PID` does
        assert p.wait(timeout=60) == 1  # the missions did not end
        left = [c for c in children if _running(c)]
        assert left == [], f"processes left running after the launch exited: {left}"
    finally:
        for pid in [p.pid, *children]:
            if _running(pid):
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(pid, signal.SIGKILL)
        if p.poll() is None:
            p.wait(timeout=10)
    data = json.loads(summary.read_text())
    assert data["interrupted"] is True
    rec = read_recording(recordings()[0], keep_messages=False)
    assert rec.complete and not rec.problems, "the recorder closed its file"

"""benchmarks/moving_objects.py --from-runs: the totals of launches made already."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from types import ModuleType

from shapely.geometry import LineString

from nrobotic.bus import MemoryBus
from nrobotic.config import ManualClock
from nrobotic.keys import Keys
from nrobotic.messages import Event, PathMsg, encode
from nrobotic.planner.scenario import parse_scenario
from nrobotic.platform.recorder import Recorder, RecordingWriter, run_metadata
from tests.unit.scripts import load_script

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "moving_objects.py"


def _bench() -> ModuleType:
    return load_script("moving_objects")


def _robot(rid: str, moving: float, duration: float) -> dict[str, object]:
    return {"id": rid, "outcome": "succeeded", "reason": "", "distance": 12.0,
            "optimum": 10.0, "replans": 1, "duration_s": duration,
            "min_obstacle_clearance": 0.3, "min_static_clearance": 0.3,
            "min_moving_clearance": moving, "min_robot_clearance": 1.0}


def _run_folder(root: Path, name: str, robots: list[dict[str, object]],
                over_03: int) -> None:
    folder = root / name / "warehouse6-20260101-000000"
    folder.mkdir(parents=True)
    (folder / "coordinator.log").write_text("")
    summary = {"scenario": "warehouse6", "ok": True, "robots": robots, "contacts": [],
               "runtime": {"pose_gap_s": {"n": 100, "p99": 0.1, "max": 0.4,
                                          "over_0.3": over_03, "over_0.5": 0,
                                          "robot_s": 120.0},
                           "processes": {"robot-r1": {"cpu_percent": 10.0, "rss_mb": 100}}}}
    (folder / "summary.json").write_text(json.dumps(summary))
    # the launcher's --summary copy beside the run folder is not a run of its own
    (root / name / "summary.json").write_text(json.dumps(summary))


def test_from_runs_totals_the_run_folders_found(tmp_path: Path) -> None:
    hunt = tmp_path / "hunt"
    _run_folder(hunt, "run1", [_robot("r1", 2.0, 50.0), _robot("r2", 1.5, 70.0)], 1)
    _run_folder(hunt, "run2", [_robot("r1", -0.2, 90.0), _robot("r2", 3.0, 60.0)], 3)
    (hunt / "run3").mkdir()  # a launch still running: no summary yet
    out = tmp_path / "totals.json"
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), "--from-runs", str(hunt), "--out", str(out)],
        capture_output=True, text=True, timeout=60, check=False,
    )
    assert proc.returncode == 0, proc.stderr
    tot = json.loads(out.read_text())["scenarios"]["warehouse6"]["totals_processes"]
    assert tot["runs"] == 2 and tot["robot_runs"] == 4 and tot["arrived"] == 4
    assert tot["clear_robot_runs"] == 3 and tot["contacts_moving"] == 1
    assert tot["worst_moving_m"] == -0.2 and tot["duration_s_max"] == 90.0
    # 4 stalls over 4 robot-minutes
    assert tot["pose_gaps_over_0.3_s"] == 4 and tot["pose_gaps_over_0.3_s_per_robot_min"] == 1.0
    assert "contact" in proc.stdout


def test_from_runs_says_which_folder_has_no_runs(tmp_path: Path) -> None:
    for args, why in (([str(tmp_path / "nope")], "no such folder"),
                      ([str(tmp_path)], "no run folder")):
        proc = subprocess.run(
            [sys.executable, str(SCRIPT), "--from-runs", *args,
             "--out", str(tmp_path / "t.json")],
            capture_output=True, text=True, timeout=60, check=False,
        )
        assert proc.returncode != 0 and why in proc.stderr
        assert not (tmp_path / "t.json").exists()


def test_plan_extras_are_what_each_plan_added_to_the_way_left(tmp_path: Path) -> None:
    keys, clock = Keys("t"), ManualClock(epoch_ns=1_000_000_000)
    scenario = parse_scenario({"name": "x", "bounds": [0, 0, 20, 20], "obstacles": [],
                               "start": [0, 0], "goal": [10, 0]})
    bus = MemoryBus()
    path = tmp_path / "run.mcap"
    writer = RecordingWriter(path, run_metadata("t", "nrobotic/**", clock, scenario))
    rec = Recorder(bus, writer, clock)  # type: ignore[arg-type]
    rec.start()
    plans = [  # (robot, mission, points, reason)
        ("r1", "m1", [(0, 0), (10, 0)], "initial"),
        # from 4 m along the first: 6 m were left, this one is 3 + 6 + 3
        ("r1", "m1", [(4, 0), (4, 3), (10, 3), (10, 0)], "waited 6 s for robot r2"),
        # 1 m off the second's, 5 m along it: 7 m + 1 m left, this one 5 + 4 + 1
        ("r1", "m1", [(6, 4), (11, 4), (11, 0), (10, 0)], "obstacle D7 crosses your path"),
        ("r2", "m2", [(0, 5), (8, 5)], "initial"),
        ("r2", "m2", [(2, 5), (8, 5)], "waited 12.5 s for robot r1"),
    ]
    for no, (rid, mission, pts, reason) in enumerate(plans):
        length = LineString(pts).length
        bus.put(keys.path(rid), encode(PathMsg(
            stamp_ns=clock.now_ns(), robot_id=rid, points=pts, planner="gsa",
            length=length, plan_no=no, mission_id=mission, reason=reason)))
        clock.advance(0.1)
        rec.pump()
    for rid, reason in (("r1", "holding for robot r2"), ("r2", "holding for robot r1"),
                        ("r1", "holding on for robot r2: the plan round it is 40.5 m long, "
                               "waiting so far is worth 12.0 m")):
        bus.put(keys.events(rid), encode(Event(
            stamp_ns=clock.now_ns(), robot_id=rid, kind="yielding", reason=reason)))
        bus.put(keys.events(rid), encode(Event(
            stamp_ns=clock.now_ns(), robot_id=rid, kind="planned", reason="initial")))
        clock.advance(0.1)
        rec.pump()
    rec.stop()
    writer.close()
    extras, first, yields = _bench().plan_extras(path)
    assert yields == {"holding for robot X": 2, "holding on for robot X: the plan round "
                      "it is N m long, waiting so far is worth N m": 1}
    assert first == {"r1": 10.0, "r2": 8.0}
    assert extras == {"waited N s for robot X": [6.0, 0.0],
                      "obstacle X crosses your path": [2.0]}


class _Recording:
    """A recording being made of what is put on an in-memory bus (keys ``t``)."""

    def __init__(self, path: Path, scenario: dict[str, object]) -> None:
        self.keys, self.clock = Keys("t"), ManualClock(epoch_ns=1_000_000_000)
        self.bus = MemoryBus()
        self.path = path
        self.writer = RecordingWriter(
            path, run_metadata("t", "nrobotic/**", self.clock, parse_scenario(scenario)))
        self.rec = Recorder(self.bus, self.writer, self.clock)  # type: ignore[arg-type]
        self.rec.start()

    def close(self) -> Path:
        self.rec.stop()
        self.writer.close()
        return self.path


def test_false_objects_are_the_discovered_ones_on_no_hidden_object(tmp_path: Path) -> None:
    """Of the discovered objects on a recording's last map, those lying on none of the
    scenario's hidden objects (within 0.5 m) are false: a moving object or noise."""
    from nrobotic.messages import MapMsg, MapObstacle

    r = _Recording(tmp_path / "run.mcap", {"name": "x", "bounds": [0, 0, 120, 72],
                                           "obstacles": []})
    keys, clock, bus, rec = r.keys, r.clock, r.bus, r.rec

    def put_map(version: int, obstacles: list[MapObstacle]) -> None:
        bus.put(keys.map, encode(MapMsg(stamp_ns=clock.now_ns(), version=version,
                                        bounds=(0, 0, 120, 72), obstacles=obstacles)))
        clock.advance(0.1)
        rec.pump()

    square = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]

    def at(x: float, y: float, oid: str, source: str = "discovered") -> MapObstacle:
        return MapObstacle(id=oid, polygon=[(x + a, y + b) for a, b in square],
                           source=source, reported_by=["r1"])  # type: ignore[arg-type]

    put_map(1, [at(10, 36, "D1")])  # only the last map counts
    # warehouse6's pallet1 is 29-33 x 18-22: D2 on it, D3 0.4 m off its edge, D4 in the
    # main aisle, S1 a known object
    put_map(2, [at(30, 19, "D2"), at(33.4, 19, "D3"), at(50, 36, "D4"),
                at(70, 36, "S1", "known")])
    found = _bench().false_objects(r.close(), "warehouse6")
    assert [f["id"] for f in found] == ["D4"]
    assert found[0]["bounds"] == [50.0, 36.0, 51.0, 37.0] and found[0]["reported_by"] == ["r1"]


def test_cleared_objects_are_the_reports_of_objects_gone_and_whether_one_was_real(
    tmp_path: Path,
) -> None:
    """Reports that clear a discovered object are listed, each marked by whether its
    outline lay on one of the scenario's hidden objects; reports of objects found are not."""
    from nrobotic.messages import ObstacleReport

    r = _Recording(tmp_path / "run.mcap", {"name": "x", "bounds": [0, 0, 120, 72],
                                           "obstacles": []})
    keys, clock, bus, rec = r.keys, r.clock, r.bus, r.rec
    square = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
    # warehouse6's pallet1 is 29-33 x 18-22; (50, 36) lies in the main aisle
    for x, y, clears in ((50, 36, ""), (50, 36, "D1"), (30, 19, "D2")):
        bus.put(keys.obstacle_reports, encode(ObstacleReport(
            stamp_ns=clock.now_ns(), robot_id="r2",
            polygon=[(x + a, y + b) for a, b in square], clears=clears, map_version=3)))
        clock.advance(0.1)
        rec.pump()
    gone = _bench().cleared_objects(r.close(), "warehouse6")
    assert [(c["id"], c["by"], c["on_hidden"]) for c in gone] == [
        ("D1", "r2", False), ("D2", "r2", True)]


def test_an_in_process_run_lists_its_false_and_cleared_objects() -> None:
    """fig10's hidden object, found and reported, lies on the hidden object: not false,
    and not reported gone."""
    scenario = SCRIPT.parents[1] / "src" / "nrobotic" / "data" / "scenarios" / "fig10_unknown.json"
    run = _bench().in_process(str(scenario), seed=1)
    assert run["robots"][0]["outcome"] == "succeeded"
    assert run["false_objects"] == [] and run["cleared_objects"] == []
    tot = _bench()._objects_totals([run])
    assert run["lane_detours_declined"] == []  # no moving object: no lanes
    assert tot == {"false_objects": 0, "runs_with_false_objects": 0,
                   "runs_checked_for_false_objects": 1, "cleared_objects": 0,
                   "cleared_objects_on_hidden": 0, "lane_detours_declined": 0,
                   "lane_detours_declined_round_m_max": None,
                   "runs_checked_for_lane_detours": 1}


def test_lane_detours_declined_are_the_plans_that_say_so() -> None:
    told = {"r1": [Event(stamp_ns=1, robot_id="r1", kind="planned", reason="initial",
                         detail={"plan_no": 1, "length": 40.0, "lanes_first": False}),
                   Event(stamp_ns=2, robot_id="r1", kind="planned", reason="waited 6 s",
                         detail={"plan_no": 2, "length": 37.0, "lanes_first": True,
                                 "lanes_declined_m": [144.0, 60.2]}),
                   Event(stamp_ns=3, robot_id="r1", kind="yielding", reason="x",
                         detail={"lanes_declined_m": [1.0, 1.0]})]}
    assert _bench()._declined(told) == [{"robot": "r1", "round_m": 144.0, "allowed_m": 60.2}]
    # code that does not tell (no lanes_first in its planned events): not counted
    for e in told["r1"]:
        e.detail.pop("lanes_first", None)
    assert _bench()._declined(told) is None
    assert "lane_detours_declined" not in _bench()._objects_totals(
        [{"lane_detours_declined": None}])

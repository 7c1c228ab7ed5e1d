"""benchmarks/replay_robot.py: one robot of a recording, replayed open-loop in process."""

from __future__ import annotations

import gzip
import json
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest

from nrobotic.planner.scenario import parse_scenario
from nrobotic.platform.recorder import Recorder, RecordingWriter, run_metadata
from nrobotic.platform.simrun import FleetSim
from tests.unit.scripts import load_script

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "benchmarks" / "replay_robot.py"
SCENARIO = {
    "name": "corridor2", "bounds": [0, 0, 40, 12],
    "obstacles": [{"id": "wall", "polygon": [[0, 8], [40, 8], [40, 12], [0, 12]]}],
    "dynamic_obstacles": [{"id": "cart", "circle": {"center": [30, 4], "radius": 0.8},
                           "waypoints": [[30, 4], [30, 1]], "speed": 0.5}],
    "robots": [{"id": "r1", "start": [3, 4], "radius": 0.5, "max_speed": 2.0},
               {"id": "r2", "start": [37, 6], "radius": 0.5, "max_speed": 2.0}],
    "missions": [{"robot": "r1", "goal": [20, 4]}, {"robot": "r2", "goal": [20, 6]}],
}


def _tool() -> ModuleType:
    return load_script("replay_robot")


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A recording of both robots, 8 simulated seconds."""
    path = tmp_path_factory.mktemp("rec") / "run.mcap"
    scn = parse_scenario(SCENARIO)
    sim = FleetSim(scn, seed=3)
    writer = RecordingWriter(path, run_metadata("default", "nrobotic/**", sim.clock, scn))
    rec = Recorder(sim.bus, writer, sim.clock)  # type: ignore[arg-type]
    rec.start()
    try:
        while sim.clock.now_s() < 8.0:
            sim.step()
            rec.pump()
    finally:
        rec.stop()
        writer.close()
        sim.close()
    return path


def test_a_case_holds_the_robots_poses_and_what_the_others_published(
    recording: Path, tmp_path: Path
) -> None:
    case_file = tmp_path / "case.json.gz"
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), str(recording), "--robot", "r1", "--until", "7",
         "--extract", str(case_file)],
        capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    with gzip.open(case_file, "rt") as f:
        case = json.load(f)
    assert case["robot"] == "r1" and case["scenario"]["name"] == "corridor2"
    assert case["own"] and all(d["robot_id"] == "r1" for d in case["own"])
    assert max(d["t"] for d in case["own"]) <= 7.0
    assert {who for who, _, _ in case["other"]} == {"r2"}
    assert {leaf for _, leaf, _ in case["other"]} >= {"pose", "path"}
    assert case["paths"], "r1's plan"


def test_until_the_release_the_robot_is_where_the_recording_has_it(recording: Path) -> None:
    tool = _tool()
    case = tool.load_case(recording, "r1", 7.0)
    # the robot as recorded, 2 m behind where it drives by itself: it is put there
    for d in case["own"]:
        d["x"] = max(d["x"] - 2.0, 3.0)
    out = tool.replay(case, release=5.0, until=7.0, seed=1)
    times = [d["t"] for d in case["own"]]
    at = case["own"][max(i for i, t in enumerate(times) if t <= 5.0)]
    x, y = out["released_at"]
    assert abs(x - at["x"]) < 0.15 and abs(y - at["y"]) < 0.15
    assert out["others_known"] == ["r2"]
    # and then it drives itself, on towards its goal along the corridor
    assert out["end"][0] > x + 1.0
    assert out["least_gap_m"]["cart"] > 0 and out["contacts"] == []


def test_bad_windows_and_sources_are_refused_with_a_reason(recording: Path,
                                                           tmp_path: Path) -> None:
    for args, why in (
        ([str(recording), "--robot", "r1", "--release", "6", "--until", "5"],
         "release first"),
        ([str(recording), "--robot", "r9", "--until", "5", "--release", "2"],
         "no pose of robot 'r9'"),
        ([str(tmp_path / "none.mcap"), "--robot", "r1", "--until", "5", "--release", "2"],
         "no such file"),
    ):
        proc = subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True,
                              text=True, timeout=120, check=False)
        assert proc.returncode != 0 and why in proc.stderr, proc.stderr


def test_released_on_a_path_begun_far_behind_the_robot_goes_on_from_where_it_is(
    recording: Path
) -> None:
    """The path recorded before the release may begin far behind the robot (made long
    before): it goes on along the path from where it is, not back to the path's start."""
    tool = _tool()
    case = tool.load_case(recording, "r1", 7.0)
    for p in case["paths"]:
        p["points"] = [[12.0, 7.0], *p["points"]]  # a first leg, back to the start
    out = tool.replay(case, release=5.0, until=6.0, seed=1)
    x, _ = out["released_at"]
    assert out["end"][0] > x + 0.5, out

"""benchmarks/moving_objects.py --from-runs: the totals of launches made already."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "moving_objects.py"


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

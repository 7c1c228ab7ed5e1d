"""The ``nrobotic`` command line: the plan contract, exit statuses, plots, demo, bench."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import matplotlib.image
import pytest

from nrobotic import __version__, cli
from nrobotic.planner import PLANNERS, World, bench, load_scenario, path_length
from nrobotic.planner.base import PlanResult, Stopwatch, finish
from nrobotic.planner.plot import DPI, FIGSIZE_IN

CONTRACT_TYPES: dict[str, type | tuple[type, ...]] = {
    "scenario": str,
    "planner": str,
    "seed": int,
    "success": bool,
    "path": list,
    "length": (float, type(None)),
    "time_ms": float,
    "iterations": int,
    "valid": bool,
}

NROBOTIC = Path(sys.executable).with_name("nrobotic")


# -- test planners ---------------------------------------------------------------------


class StraightPlanner:
    """Proposes the straight segment; ``finish`` keeps it only when it is valid."""

    name = "straight"

    def __init__(self, seed: int = 1, time_limit_s: float = 5.0) -> None:
        self.seed = seed

    def plan(self, world: World, start: Sequence[float], goal: Sequence[float]) -> PlanResult:
        return finish(self.name, world, start, goal, [start, goal], Stopwatch(1.0), iterations=1)


class OverconfidentPlanner(StraightPlanner):
    """Claims success for the straight segment whatever it crosses."""

    name = "overconfident"

    def plan(self, world: World, start: Sequence[float], goal: Sequence[float]) -> PlanResult:
        pts = [(float(start[0]), float(start[1])), (float(goal[0]), float(goal[1]))]
        return PlanResult(self.name, True, pts, path_length(pts), 0.1, 1, True)


@pytest.fixture
def test_planners(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(PLANNERS, "straight", (__name__, "StraightPlanner"))
    monkeypatch.setitem(PLANNERS, "overconfident", (__name__, "OverconfidentPlanner"))


# -- scenarios -------------------------------------------------------------------------


def write(tmp_path: Path, name: str, doc: dict[str, Any]) -> Path:
    p = tmp_path / f"{name}.json"
    p.write_text(json.dumps({"name": name, **doc}))
    return p


def box(x0: float, y0: float, x1: float, y1: float) -> list[list[float]]:
    return [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]


@pytest.fixture
def wall(tmp_path: Path) -> Path:
    """A wall between start and goal with a way round it."""
    return write(tmp_path, "wall", {
        "bounds": [0, 0, 20, 10], "start": [2, 5], "goal": [18, 5], "robot_radius": 0.25,
        "obstacles": [{"polygon": box(9, 2, 11, 8)}],
    })


@pytest.fixture
def ring(tmp_path: Path) -> Path:
    """The goal sits in the hole of a ring: no path exists."""
    return write(tmp_path, "ring", {
        "bounds": [0, 0, 100, 100], "start": [5, 5], "goal": [50, 50],
        "obstacles": [{"polygon": box(40, 40, 60, 60), "holes": [box(45, 45, 55, 55)]}],
    })


@pytest.fixture
def hidden(tmp_path: Path) -> Path:
    """Open field; a hidden obstacle lies across the straight line."""
    return write(tmp_path, "hidden", {
        "bounds": [0, 0, 20, 10], "start": [2, 5], "goal": [18, 5],
        "hidden_obstacles": [{"polygon": box(9, 3, 11, 7)}],
    })


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def plan_json(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, dict[str, Any]]:
    code, out, _ = run(["plan", *argv, "--json"], capsys)
    lines = out.strip().splitlines()
    assert len(lines) == 1, out
    doc = json.loads(lines[0])
    assert isinstance(doc, dict)
    return code, doc


# -- plan: the JSON contract -----------------------------------------------------------


def test_plan_json_contract(wall: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, doc = plan_json([str(wall), "--planner", "visibility", "--seed", "7"], capsys)
    assert code == 0
    for key, typ in CONTRACT_TYPES.items():
        assert isinstance(doc[key], typ), (key, doc[key])
    assert (doc["scenario"], doc["planner"], doc["seed"]) == ("wall", "visibility", 7)
    assert doc["success"] and doc["valid"]
    sc = load_scenario(wall)
    start, goal, _ = sc.problem()
    assert doc["path"][0] == list(start) and doc["path"][-1] == list(goal)
    assert all(len(p) == 2 and all(isinstance(c, float) for c in p) for p in doc["path"])
    world = World.from_scenario(sc)
    assert world.path_valid(doc["path"], start, goal)
    assert doc["length"] == pytest.approx(path_length(doc["path"]), rel=1e-12)
    # the wall is in the way: the path bends round it
    assert len(doc["path"]) > 2
    assert doc["length"] > 16.0


def test_plan_no_path_exits_3_with_json(ring: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, doc = plan_json([str(ring), "--planner", "visibility"], capsys)
    assert code == 3
    assert doc["success"] is False and doc["valid"] is False
    assert doc["path"] == [] and doc["length"] is None
    assert doc["reason"]


@pytest.mark.usefixtures("test_planners")
def test_plan_rechecks_the_planners_claim(ring: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, doc = plan_json([str(ring), "--planner", "overconfident"], capsys)
    assert code == 3
    assert doc["success"] is False and doc["valid"] is False and doc["path"] == []


@pytest.mark.usefixtures("test_planners")
def test_include_hidden(hidden: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, doc = plan_json([str(hidden), "-p", "straight"], capsys)
    assert code == 0 and doc["path"] == [[2.0, 5.0], [18.0, 5.0]]
    code, doc = plan_json([str(hidden), "-p", "straight", "--include-hidden"], capsys)
    assert code == 3 and not doc["success"]
    code, doc = plan_json([str(hidden), "-p", "visibility", "--include-hidden"], capsys)
    assert code == 0 and doc["length"] > 16.0


def test_human_summary(wall: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(["plan", str(wall), "-p", "visibility"], capsys)
    assert code == 0 and err == ""
    assert "wall" in out and "visibility" in out and "valid path" in out
    with pytest.raises(json.JSONDecodeError):
        json.loads(out)


def test_bundled_scenario_by_name(capsys: pytest.CaptureFixture[str]) -> None:
    code, doc = plan_json(["paper_simple", "-p", "visibility"], capsys)
    assert code == 0 and doc["scenario"] == "paper_simple" and doc["valid"]


# -- plan: bad input -------------------------------------------------------------------


def _invalid_polygon(tmp_path: Path) -> list[str]:
    p = write(tmp_path, "bowtie", {
        "bounds": [0, 0, 10, 10], "start": [1, 1], "goal": [9, 9],
        "obstacles": [{"polygon": box(1, 6, 2, 7)}, {"polygon": [[4, 4], [6, 6], [6, 4], [4, 6]]}],
    })
    return ["plan", str(p)]


def _start_in_hidden(tmp_path: Path) -> list[str]:
    p = write(tmp_path, "buried", {
        "bounds": [0, 0, 10, 10], "start": [5, 5], "goal": [9, 9],
        "hidden_obstacles": [{"polygon": box(4, 4, 6, 6)}],
    })
    return ["plan", str(p), "-p", "visibility", "--include-hidden"]


def _not_json(tmp_path: Path) -> list[str]:
    p = tmp_path / "broken.json"
    p.write_text('{"bounds": [0, 0, 1, 1],')
    return ["plan", str(p)]


BAD_INPUTS: dict[str, tuple[Callable[[Path], list[str]], str]] = {
    "missing file": (lambda t: ["plan", str(t / "nope.json")], "nope.json"),
    "not json": (_not_json, "broken.json"),
    "invalid polygon": (_invalid_polygon, "obstacles[1].polygon"),
    "start in hidden obstacle": (_start_in_hidden, "start"),
    "unknown planner": (lambda t: ["plan", "paper_simple", "-p", "astar"], "astar"),
    "bad time limit": (lambda t: ["plan", "paper_simple", "--time-limit", "0"], "--time-limit"),
    "negative seed": (lambda t: ["plan", "paper_simple", "--seed", "-1"], "--seed"),
    "unknown option": (lambda t: ["plan", "paper_simple", "--fast"], "--fast"),
    "missing argument": (lambda t: ["plan"], "scenario"),
    "plot into a directory": (
        lambda t: ["plan", "paper_simple", "-p", "visibility", "--plot", str(t)], "directory"
    ),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_input_exits_2_with_one_line(
    case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    make_argv, needle = BAD_INPUTS[case]
    code, out, err = run(make_argv(tmp_path), capsys)
    assert code == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("error: ") and needle in lines[0]
    assert "Traceback" not in err


def test_console_script(tmp_path: Path) -> None:
    assert NROBOTIC.exists(), NROBOTIC
    version = subprocess.run([NROBOTIC, "--version"], capture_output=True, text=True, timeout=60)
    assert version.returncode == 0 and version.stdout.strip() == f"nrobotic {__version__}"

    bad = subprocess.run(
        [NROBOTIC, "plan", str(tmp_path / "x.json"), "--json"],
        capture_output=True, text=True, timeout=60,
    )
    assert bad.returncode == 2 and bad.stdout == ""
    assert bad.stderr.count("\n") == 1 and bad.stderr.startswith("error: ")

    ok = subprocess.run(
        [NROBOTIC, "plan", "fig11_partial", "-p", "visibility", "--json"],
        capture_output=True, text=True, timeout=60,
    )
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout)["valid"] is True


# -- plots -----------------------------------------------------------------------------


@pytest.mark.parametrize(("scenario", "status"), [("wall", 0), ("ring", 3)])
def test_plot_writes_png_of_fixed_size(
    scenario: str, status: int, request: pytest.FixtureRequest, tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    path: Path = request.getfixturevalue(scenario)
    png = tmp_path / "plots" / f"{scenario}.png"
    code, _, _ = run(["plan", str(path), "-p", "visibility", "--plot", str(png)], capsys)
    assert code == status
    img = matplotlib.image.imread(png)
    assert img.shape[:2] == (round(FIGSIZE_IN[1] * DPI), round(FIGSIZE_IN[0] * DPI))
    # something besides the white background was drawn
    assert (img[..., :3] < 0.9).any(axis=-1).mean() > 0.01


# -- demo ------------------------------------------------------------------------------


def test_demo_plans_the_paper_scenarios(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, _ = run(["demo", "-p", "visibility", "--runs-dir", str(tmp_path),
                        "--no-runtime"], capsys)
    assert code == 0
    (run_dir,) = tmp_path.iterdir()
    assert run_dir.name.startswith("demo-")
    records = json.loads((run_dir / "summary.json").read_text())
    assert [r["scenario"] for r in records] == list(cli.DEMO_SCENARIOS)
    for rec in records:
        assert rec["success"] and rec["valid"]
        assert (run_dir / rec["plot"]).is_file()
        assert rec["scenario"] in out


@pytest.mark.parametrize("fleet_ok", [True, False])
def test_demo_then_launches_both_fleets_recorded_in_its_run_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
    fleet_ok: bool,
) -> None:
    """The demo's second half: fig11_partial and crossing4 launched, each recorded into
    the demo's run folder; a failed mission fails the demo. (Both fleets run for real,
    as ``nrobotic launch`` processes, in tests/integration/test_runtime.py.)"""
    import nrobotic.platform.launch as launch_mod

    calls: list[tuple[str, Any]] = []

    def fake_launch(path: Path, scenario: Any, opts: Any) -> dict[str, Any]:
        calls.append((scenario.name, opts))
        return {"scenario": scenario.name, "ok": fleet_ok or scenario.name != "crossing4",
                "robots": [], "run_dir": str(opts.run_dir)}

    monkeypatch.setattr(launch_mod, "launch", fake_launch)
    code, out, _ = run(["demo", "-p", "visibility", "--runs-dir", str(tmp_path),
                        "--time-scale", "3"], capsys)
    assert code == (0 if fleet_ok else 1)
    (run_dir,) = tmp_path.iterdir()
    assert [name for name, _ in calls] == ["fig11_partial", "crossing4"]
    for name, opts in calls:
        assert opts.time_scale == 3.0
        assert opts.record == run_dir / f"{name}.mcap"
        assert opts.summary == run_dir / f"{name}-summary.json"
    assert "crossing4: NOT ok" in out or fleet_ok


# -- bench wiring ----------------------------------------------------------------------


@pytest.fixture
def bench_calls(monkeypatch: pytest.MonkeyPatch) -> list[dict[str, Any]]:
    calls: list[dict[str, Any]] = []

    def run_bench(**kwargs: Any) -> int:
        calls.append(kwargs)
        return 5

    monkeypatch.setattr(bench, "run_bench", run_bench)
    return calls


def test_bench_plan_passes_its_arguments(
    bench_calls: list[dict[str, Any]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["bench", "plan", "--scenarios", str(tmp_path), "--planners", "gsa,pso",
            "--planners", "visibility", "--seeds", "3", "--out", str(tmp_path / "b.json"),
            "--time-limit", "0.5"]
    code, _, _ = run(argv, capsys)
    assert code == 5
    assert bench_calls == [{
        "scenarios": [tmp_path], "planners": ["gsa", "pso", "visibility"], "seeds": 3,
        "out": tmp_path / "b.json", "time_limit_s": 0.5,
    }]


def test_bench_plan_defaults_and_errors(
    bench_calls: list[dict[str, Any]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, _ = run(["bench", "plan"], capsys)
    assert code == 5
    (call,) = bench_calls
    (scenario_dir,) = call["scenarios"]
    assert (scenario_dir / "paper_simple.json").is_file()
    assert call["planners"] == list(bench.DEFAULT_PLANNERS) and call["out"] is None

    code, _, err = run(["bench", "plan", "--planners", "gsa,astar"], capsys)
    assert code == 2 and "astar" in err
    code, _, err = run(["bench", "plan", "--scenarios", str(tmp_path / "none")], capsys)
    assert code == 2 and err.startswith("error: ")
    assert len(bench_calls) == 1

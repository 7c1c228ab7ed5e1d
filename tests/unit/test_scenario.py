"""Scenario files: every invalid file is one ScenarioError naming the field and the reason."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from nrobotic.errors import ScenarioError
from nrobotic.planner.scenario import Scenario, load_scenario

ROOT = Path(__file__).resolve().parents[2]
BUNDLED = sorted((ROOT / "src" / "nrobotic" / "data" / "scenarios").glob("*.json"))
MOVINGAI = sorted((ROOT / "benchmarks" / "movingai").glob("*.json"))

SQUARE = [[10, 10], [20, 10], [20, 20], [10, 20]]


def base(**fields: Any) -> dict[str, Any]:
    """A small valid single-robot scenario, with ``fields`` replaced or added."""
    doc: dict[str, Any] = {
        "bounds": [0, 0, 100, 100],
        "start": [1, 1],
        "goal": [99, 99],
        "obstacles": [{"id": "O1", "polygon": SQUARE}],
    }
    doc.update(fields)
    return doc


def fleet(**fields: Any) -> dict[str, Any]:
    """A small valid fleet scenario (robots and missions), with ``fields`` replaced."""
    doc: dict[str, Any] = {
        "bounds": [0, 0, 100, 100],
        "obstacles": [{"polygon": SQUARE}],
        "robots": [{"id": "a", "start": [5, 5]}, {"id": "b", "start": [90, 5]}],
        "missions": [{"robot": "a", "goal": [50, 50]}, {"robot": "b", "goal": [5, 90]}],
    }
    doc.update(fields)
    return doc


def load_error(path: Path) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    err = info.value
    text = str(err)
    assert "\n" not in text and text.strip() == text
    assert err.field in text and err.reason in text
    assert str(path) in text
    return err


def write_json(tmp_path: Path, doc: Any, name: str = "scenario.json") -> Path:
    path = tmp_path / name
    path.write_text(json.dumps(doc), encoding="utf-8")
    return path


# (case id, document, expected field, substring of the reason)
CASES: list[tuple[str, dict[str, Any], str, str]] = [
    ("start-in-obstacle", base(start=[15, 15]), "start", "inside the obstacle obstacles[0] (O1)"),
    ("start-out-of-bounds", base(start=[-0.5, 50]), "start", "outside the bounds"),
    ("goal-out-of-bounds", base(goal=[101, 50]), "goal", "outside the bounds"),
    ("goal-too-close-for-radius", base(robot_radius=2, goal=[21.5, 15]), "goal", "closer than"),
    (
        "robot-start-in-obstacle",
        fleet(robots=[{"id": "a", "start": [12, 18]}], missions=[]),
        "robots[0].start",
        "inside the obstacle obstacles[0]",
    ),
    (
        "mission-goal-in-obstacle",
        fleet(missions=[{"robot": "a", "goal": [50, 50]}, {"robot": "b", "goal": [19, 11]}]),
        "missions[1].goal",
        "inside the obstacle",
    ),
    (
        "bow-tie",
        base(obstacles=[{"polygon": [[40, 40], [60, 60], [60, 40], [40, 60]]}]),
        "obstacles[0].polygon",
        "self-intersecting",
    ),
    (
        "collinear",
        base(obstacles=[{"polygon": [[40, 40], [50, 45], [60, 50], [45, 42.5]]}]),
        "obstacles[0].polygon",
        "collinear",
    ),
    (
        "two-distinct-points",
        base(obstacles=[{"polygon": SQUARE}, {"polygon": [[40, 40], [50, 40], [40, 40]]}]),
        "obstacles[1].polygon",
        "at least 3 distinct points, got 2",
    ),
    (
        "degenerate-hole",
        base(
            obstacles=[
                {
                    "polygon": [[30, 30], [60, 30], [60, 60], [30, 60]],
                    "holes": [[[40, 40], [50, 40]]],
                }
            ]
        ),
        "obstacles[0].holes[0]",
        "at least 3 distinct points",
    ),
    (
        "hole-outside",
        base(
            obstacles=[
                {
                    "polygon": [[30, 30], [60, 30], [60, 60], [30, 60]],
                    "holes": [[[70, 70], [80, 70], [80, 80]]],
                }
            ]
        ),
        "obstacles[0].holes",
        "hole lies outside",
    ),
    (
        "negative-circle-radius",
        base(obstacles=[{"circle": {"center": [50, 50], "radius": -3}}]),
        "obstacles[0].circle.radius",
        "must be positive, got -3",
    ),
    (
        "zero-circle-radius",
        base(obstacles=[{"circle": {"center": [50, 50], "radius": 0}}]),
        "obstacles[0].circle.radius",
        "must be positive",
    ),
    (
        "negative-robot-radius",
        base(robot_radius=-0.5),
        "robot_radius",
        "must not be negative, got -0.5",
    ),
    (
        "negative-fleet-robot-radius",
        fleet(robots=[{"id": "a", "start": [5, 5], "radius": -1}], missions=[]),
        "robots[0].radius",
        "must not be negative",
    ),
    (
        "duplicate-obstacle-id",
        base(
            obstacles=[
                {"id": "O1", "polygon": SQUARE},
                {"id": "O1", "circle": {"center": [50, 50], "radius": 2}},
            ]
        ),
        "obstacles[1].id",
        "duplicate id 'O1'",
    ),
    (
        "duplicate-id-across-groups",
        base(hidden_obstacles=[{"id": "O1", "polygon": [[40, 40], [50, 40], [50, 50]]}]),
        "hidden_obstacles[0].id",
        "duplicate id 'O1' (also obstacles[0])",
    ),
    (
        "duplicate-robot-id",
        fleet(robots=[{"id": "a", "start": [5, 5]}, {"id": "a", "start": [90, 5]}], missions=[]),
        "robots[1].id",
        "duplicate robot id 'a'",
    ),
    ("unknown-top-level-field", base(colour="red"), "colour", "unknown field"),
    (
        "unknown-field-with-a-newline",
        base(hidden_obstacles=[{"\n": None}]),
        'hidden_obstacles[0]."\\n"',
        "unknown field",
    ),
    ("unknown-field-with-a-space", base(**{"bad key": 1}), '"bad key"', "unknown field"),
    ("misspelt-top-level-field", base(obstacle=[]), "obstacle", "did you mean 'obstacles'"),
    (
        "unknown-nested-field",
        base(obstacles=[{"polygon": SQUARE, "colour": "red"}]),
        "obstacles[0].colour",
        "unknown field",
    ),
    (
        "unknown-field-in-circle",
        base(obstacles=[{"circle": {"center": [50, 50], "radius": 2, "radious": 3}}]),
        "obstacles[0].circle.radious",
        "did you mean 'radius'",
    ),
    (
        "unknown-field-in-robot",
        fleet(robots=[{"id": "a", "start": [5, 5], "speed": 2}], missions=[]),
        "robots[0].speed",
        "unknown field",
    ),
    ("missing-bounds", {"start": [1, 1], "goal": [2, 2]}, "bounds", "required field is missing"),
    ("bounds-xmin-ge-xmax", base(bounds=[100, 0, 0, 100]), "bounds", "xmin < xmax"),
    ("bounds-empty-y", base(bounds=[0, 50, 100, 50]), "bounds", "ymin < ymax"),
    ("bounds-too-short", base(bounds=[0, 0, 100]), "bounds", "needs 4 numbers"),
    ("bounds-not-a-list", base(bounds="0 0 100 100"), "bounds", "must be a list"),
    (
        "string-for-number",
        base(robot_radius="big"),
        "robot_radius",
        "must be a number, got the string 'big'",
    ),
    ("numeric-string-for-number", base(robot_radius="1"), "robot_radius", "must be a number"),
    (
        "boolean-for-number",
        base(robot_radius=True),
        "robot_radius",
        "must be a number, got the boolean",
    ),
    (
        "string-in-polygon",
        base(obstacles=[{"polygon": [[10, 10], [20, "x"], [20, 20]]}]),
        "obstacles[0].polygon[1]",
        "y must be a number",
    ),
    ("point-with-three-numbers", base(start=[1, 1, 1]), "start", "needs 2 numbers [x, y], got 3"),
    ("obstacles-not-a-list", base(obstacles={"O1": SQUARE}), "obstacles", "must be a list"),
    ("obstacle-not-an-object", base(obstacles=[5]), "obstacles[0]", "must be an object"),
    ("obstacle-without-shape", base(obstacles=[{"id": "X"}]), "obstacles[0]", "exactly one of"),
    (
        "start-without-goal",
        {"bounds": [0, 0, 10, 10], "start": [1, 1]},
        "goal",
        "required field is missing",
    ),
    (
        "mission-unknown-robot",
        fleet(missions=[{"robot": "zz", "goal": [50, 50]}]),
        "missions[0].robot",
        "unknown robot 'zz'",
    ),
    (
        "bad-robot-id",
        fleet(robots=[{"id": "a b", "start": [5, 5]}], missions=[]),
        "robots[0].id",
        "letters, digits",
    ),
    (
        "dynamic-without-waypoints",
        base(dynamic_obstacles=[{"circle": {"center": [50, 50], "radius": 1}, "speed": 1}]),
        "dynamic_obstacles[0].waypoints",
        "required field is missing",
    ),
]


@pytest.mark.parametrize(
    ("doc", "field", "reason"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_invalid_document(tmp_path: Path, doc: dict[str, Any], field: str, reason: str) -> None:
    err = load_error(write_json(tmp_path, doc))
    assert err.field == field
    assert reason in err.reason


def test_a_control_character_in_an_id_stays_on_one_line(tmp_path: Path) -> None:
    doc = base(obstacles=[{"id": "a\nb", "polygon": SQUARE}, {"id": "a\nb", "polygon": SQUARE}])
    err = load_error(write_json(tmp_path, doc))
    assert "\n" not in str(err) and "a\\nb" in str(err)


def test_valid_documents_of_the_cases_load(tmp_path: Path) -> None:
    """The templates the error cases start from are themselves valid."""
    assert load_scenario(write_json(tmp_path, base(), "a.json")).name == "a"
    loaded = load_scenario(write_json(tmp_path, fleet(), "b.json"))
    assert [r.id for r in loaded.fleet()] == ["a", "b"]


@pytest.mark.parametrize(
    ("text", "field", "reason"),
    [
        (
            '"polygon": [[10, 10], [NaN, 10], [20, 20]]',
            "obstacles[0].polygon[1]",
            "x must be a finite number, got nan",
        ),
        (
            '"polygon": [[10, 10], [20, Infinity], [20, 20]]',
            "obstacles[0].polygon[1]",
            "y must be a finite",
        ),
        (
            '"circle": {"center": [50, -Infinity], "radius": 2}',
            "obstacles[0].circle.center",
            "y must be a finite",
        ),
        (
            '"circle": {"center": [50, 50], "radius": NaN}',
            "obstacles[0].circle.radius",
            "must be a finite number",
        ),
    ],
    ids=["nan-vertex", "inf-vertex", "inf-centre", "nan-radius"],
)
def test_non_finite_numbers_in_obstacles(
    tmp_path: Path, text: str, field: str, reason: str
) -> None:
    path = tmp_path / "nan.json"
    path.write_text(
        '{"bounds": [0, 0, 100, 100], "start": [1, 1], "goal": [99, 99], "obstacles": [{'
        + text
        + "}]}"
    )
    err = load_error(path)
    assert err.field == field
    assert reason in err.reason


@pytest.mark.parametrize(
    ("text", "field", "reason"),
    [
        (
            '"bounds": [0, 0, Infinity, 100], "start": [1, 1], "goal": [2, 2]',
            "bounds",
            "xmax must be a finite",
        ),
        (
            '"bounds": [0, 0, 100, 100], "start": [NaN, 1], "goal": [2, 2]',
            "start",
            "x must be a finite",
        ),
        (
            '"bounds": [0, 0, 100, 100], "start": [1, 1], "goal": [2, 2], "robot_radius": NaN',
            "robot_radius",
            "finite",
        ),
    ],
    ids=["inf-bounds", "nan-start", "nan-radius"],
)
def test_non_finite_numbers_at_top_level(
    tmp_path: Path, text: str, field: str, reason: str
) -> None:
    path = tmp_path / "nan.json"
    path.write_text("{" + text + "}")
    err = load_error(path)
    assert err.field == field
    assert reason in err.reason


def test_yaml_scenario_and_its_errors(tmp_path: Path) -> None:
    good = tmp_path / "small.yaml"
    good.write_text(
        "bounds: [0, 0, 10, 10]\nstart: [1, 1]\ngoal: [9, 9]\n"
        "obstacles:\n  - polygon: [[4, 4], [6, 4], [6, 6], [4, 6]]\n"
    )
    loaded = load_scenario(good)
    assert loaded.name == "small" and loaded.problem() == ((1.0, 1.0), (9.0, 9.0), 0.0)

    inside = tmp_path / "inside.yml"
    inside.write_text(good.read_text().replace("goal: [9, 9]", "goal: [5, 5]"))
    err = load_error(inside)
    assert err.field == "goal" and "inside the obstacle" in err.reason

    broken = tmp_path / "broken.yaml"
    broken.write_text("bounds: [0, 0, 10, 10\nstart: :\n")
    err = load_error(broken)
    assert err.field == "file" and "not valid YAML" in err.reason and "line 2" in err.reason


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ('{"bounds": [0, 0, 1, 1],', "not valid JSON"),
        ("hello", "not valid JSON"),
        ("  \n", "empty"),
    ],
    ids=["truncated", "text", "blank"],
)
def test_not_json(tmp_path: Path, text: str, reason: str) -> None:
    path = tmp_path / "bad.json"
    path.write_text(text)
    err = load_error(path)
    assert err.field == "file"
    assert reason in err.reason


def test_not_utf8(tmp_path: Path) -> None:
    path = tmp_path / "binary.json"
    path.write_bytes(b"\xff\xfe\x00{")
    err = load_error(path)
    assert err.field == "file" and "UTF-8" in err.reason


@pytest.mark.parametrize(
    ("text", "got"),
    [("[1, 2]", "a list of 2"), ("null", "null"), ("5", "5"), ('"x"', "the string 'x'")],
)
def test_not_an_object(tmp_path: Path, text: str, got: str) -> None:
    path = tmp_path / "list.json"
    path.write_text(text)
    err = load_error(path)
    assert err.field == "scenario"
    assert "must be an object" in err.reason and err.reason.endswith(got)


def test_missing_file(tmp_path: Path) -> None:
    err = load_error(tmp_path / "nowhere.json")
    assert err.field == "file"
    assert "cannot read" in err.reason and "No such file" in err.reason


def test_a_directory_is_not_a_file(tmp_path: Path) -> None:
    err = load_error(tmp_path)
    assert err.field == "file" and "cannot read" in err.reason


@pytest.mark.parametrize("path", BUNDLED + MOVINGAI, ids=lambda p: p.stem)
def test_shipped_scenarios_load(path: Path) -> None:
    scenario = load_scenario(path)
    assert isinstance(scenario, Scenario)
    assert scenario.name == path.stem
    assert scenario.fleet() and scenario.mission_list()


def test_shipped_scenarios_are_found() -> None:
    assert len(BUNDLED) >= 5 and len(MOVINGAI) >= 10

"""Bad input, fuzzed: mission requests, obstacle reports, scenario files, MCAP files.

Property-based (hypothesis), each test with an explicit ``max_examples``. The
coordinator runs on the in-memory bus as in ``test_coordinator.py``: every
request gets a structured reply, every report leaves the map alone unless it
is a valid polygon, and the fleet keeps going afterwards. Scenario files fail
with one :class:`ScenarioError` line; recordings with a clear message.
"""

from __future__ import annotations

import json
import math
import os
import random
from pathlib import Path
from typing import Any

import pytest
import shapely
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon, box

from nrobotic.bus import MemoryBus
from nrobotic.cli import main
from nrobotic.errors import RecordingError, ScenarioError
from nrobotic.keys import Keys
from nrobotic.messages import MissionList, MissionReply, Pose, decode, encode
from nrobotic.planner.scenario import load_scenario, parse_scenario
from nrobotic.platform.coordinator import Coordinator
from nrobotic.platform.inspect import file_report, run_report
from nrobotic.platform.parts import read_run_files
from nrobotic.platform.reader import decode_run

from .test_coordinator import SCENARIO

KEYS = Keys()
SCENARIOS = Path(__file__).resolve().parents[2] / "src" / "nrobotic" / "data" / "scenarios"


def fuzz(n: int) -> settings:
    """``n`` examples (times ``$FUZZ_SCALE`` for a deeper search by hand), no per-example
    deadline (a shared machine), fixtures allowed."""
    return settings(max_examples=n * int(os.environ.get("FUZZ_SCALE", "1")), deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                           HealthCheck.function_scoped_fixture])

# -- strategies --------------------------------------------------------------------------

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-100, 100),
    st.integers(-(10**30), 10**30),
    st.sampled_from([0, -0.0, 1e308, -1e308, 5e-324, 2**63, -(2**63)]),
)
scalars = st.one_of(st.none(), st.booleans(), numbers, st.text(max_size=30))
json_values = st.recursive(
    scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=6),
                            st.dictionaries(st.text(max_size=10), inner, max_size=6)),
    max_leaves=30,
)
goals = st.one_of(
    st.tuples(st.floats(-10, 60), st.floats(-10, 60)).map(list),  # in, out, inside the box
    st.tuples(numbers, numbers).map(list),
    st.lists(numbers, max_size=5),
    json_values,
)
mission_like = st.fixed_dictionaries(
    {},
    optional={
        "goal": goals,
        "robot": st.one_of(st.sampled_from(["a", "b", "zz", ""]), json_values),
        "priority": st.one_of(st.integers(-5, 5), json_values),
        "id": st.one_of(st.from_regex(r"[A-Za-z0-9_-]{1,70}", fullmatch=True),
                        st.sampled_from(["submit", "list", "a/b", "", "*", "$*"]), json_values),
        "requeue_on_loss": st.one_of(st.booleans(), json_values),
        "colour": json_values,
    },
)


def _dumps(v: Any) -> bytes:
    return json.dumps(v, allow_nan=True).encode()


mission_bodies = st.one_of(
    mission_like.map(_dumps),
    json_values.map(_dumps),
    st.binary(max_size=200),
    st.text(max_size=200).map(lambda s: s.encode("utf-8", "surrogatepass")),
)

# -- mission requests ----------------------------------------------------------------


def _fleet() -> tuple[MemoryBus, Coordinator]:
    bus = MemoryBus()
    coord = Coordinator(bus, parse_scenario(SCENARIO), KEYS)
    coord.start()
    for rid, (x, y) in (("a", (2, 2)), ("b", (48, 48))):
        bus.token(KEYS.alive(rid))
        bus.put(KEYS.pose(rid), encode(Pose(stamp_ns=1, robot_id=rid, x=x, y=y, theta=0,
                                            radius=0.5)))
    return bus, coord


def _submit(bus: MemoryBus, raw: bytes) -> MissionReply:
    (reply,) = bus.query(KEYS.mission_submit, raw)
    return decode(MissionReply, reply)  # a structured reply, or this raises


def _mission_ids(bus: MemoryBus) -> set[str]:
    (raw,) = bus.query(KEYS.mission_list, b"")
    return {m.id for m in decode(MissionList, raw).missions}


HUGE = [
    _dumps({"goal": [1.0] * 200_000}),
    _dumps({"goal": [5, 5], "id": "x" * 1_000_000}),
    _dumps({"goal": [5, 5], "robot": "r" * 1_000_000}),
    _dumps({"goal": [[[[[[[[[[[[5]]]]]]]]]]], 5]}),
    b"[" * 100_000 + b"]" * 100_000,  # nested deeper than the JSON parser's recursion limit
    b'{"goal": [1e999, 5]}',
    b'{"goal": [-Infinity, 5]}',
    b'{"goal": [5, 5], "priority": 1e400}',
    b'{"goal": [5, 5], "priority": 99999999999999999999999999999}',
    b"\xff\xfe\x00",
    b"",
    b"null",
]


def test_fuzzed_mission_requests_get_structured_replies() -> None:
    bus, coord = _fleet()
    accepted: set[str] = set()

    def check(raw: bytes) -> None:
        reply = _submit(bus, raw)
        if reply.ok:
            assert reply.mission is not None and reply.error is None
            accepted.add(reply.mission.id)
        else:
            assert reply.error is not None and reply.error.code and reply.error.message
            assert "Traceback" not in reply.error.message

    for raw in HUGE:
        check(raw)
    tried = [0]

    @fuzz(1500)
    @given(mission_bodies)
    def run(raw: bytes) -> None:
        tried[0] += 1
        check(raw)

    run()
    assert tried[0] >= 1500
    assert accepted, "some fuzzed requests are valid missions"
    good = _submit(bus, _dumps({"goal": [10, 40], "id": "after-fuzz"}))
    assert good.ok and good.mission is not None and good.mission.state == "queued"
    ids = _mission_ids(bus)
    assert accepted | {"after-fuzz"} <= ids  # no accepted mission lost
    assert ids == set(coord.missions)


# -- obstacle reports ----------------------------------------------------------------

coords = st.one_of(st.floats(-20, 70), numbers)
points = st.tuples(coords, coords).map(list)
polygons = st.one_of(
    st.lists(st.tuples(st.floats(-5, 55), st.floats(-5, 55)).map(list), max_size=12),
    st.lists(points, max_size=8),
    st.lists(points, min_size=513, max_size=600),
    st.just([[0, 0], [10, 10], [10, 0], [0, 10]]),  # a bow tie
    st.just([]),
    st.just([[1e6, 1e6], [1e6 + 1, 1e6], [1e6, 1e6 + 1]]),
    st.just([[-1000, -1000], [1000, -1000], [1000, 1000], [-1000, 1000]]),
    st.just([[50, 10], [60, 10], [60, 20], [50, 20]]),  # touches the map edge from outside
    st.just([[0, 0], [1, 1], [2, 2]]),  # collinear
    json_values,
)
report_like = st.fixed_dictionaries(
    {"stamp_ns": st.one_of(st.integers(0, 10**12), json_values),
     "robot_id": st.one_of(st.sampled_from(["a", "b", "ghost"]), json_values),
     "polygon": polygons},
    optional={"points": json_values, "x": coords, "y": coords},
)
report_bodies = st.one_of(
    report_like.map(_dumps), json_values.map(_dumps), st.binary(max_size=200)
)


def _independently_valid(raw: bytes, bounds: tuple[float, float, float, float]) -> bool:
    """What a report must be for the map to change (an oracle written from the contract)."""
    try:
        doc = json.loads(raw)
    except (ValueError, RecursionError):
        return False
    if not isinstance(doc, dict) or not isinstance(doc.get("robot_id"), str):
        return False
    pts = doc.get("polygon")
    if not isinstance(pts, list) or not 3 <= len(pts) <= 512:
        return False
    ok = all(isinstance(p, list) and len(p) == 2
             and all(isinstance(v, int | float) and not isinstance(v, bool) for v in p)
             for p in pts)
    if not ok or not all(math.isfinite(float(v)) for p in pts for v in p):
        return False
    poly = Polygon([(float(x), float(y)) for x, y in pts])
    area = box(*bounds)
    return bool(poly.is_valid and poly.area > 0 and poly.intersection(area).area > 0
                and poly.area <= 0.25 * area.area)


def test_fuzzed_obstacle_reports_change_the_map_only_when_valid() -> None:
    bus, coord = _fleet()
    accepted = _submit(bus, _dumps({"goal": [10, 40], "id": "before"}))
    assert accepted.ok
    changed = 0

    def check(raw: bytes) -> None:
        nonlocal changed
        before = coord.map.version
        bus.put(KEYS.obstacle_reports, raw)  # the coordinator's subscriber runs here
        if coord.map.version != before:
            changed += 1
            assert _independently_valid(raw, coord.map.bounds), raw[:200]
        for geom in coord.map._geoms.values():
            assert isinstance(geom, Polygon) and geom.is_valid and geom.area > 0
            assert shapely.within(geom, box(*coord.map.bounds).buffer(1e-6))

    # touching the map's edge from outside: its part inside the map is a line, not an area
    check(b'{"stamp_ns": 1, "robot_id": "a", "polygon": [[50, 10], [60, 10], [60, 20], [50, 20]]}')

    tried = [0]

    @fuzz(1500)
    @given(report_bodies)
    def run(raw: bytes) -> None:
        tried[0] += 1
        check(raw)

    run()
    assert tried[0] >= 1500
    good = _dumps({"stamp_ns": 2, "robot_id": "a", "polygon": [[5, 30], [7, 30], [7, 32]]})
    v = coord.map.version
    check(good)
    assert coord.map.version == v + 1  # the map service still merges valid reports
    assert changed >= 1
    assert "before" in _mission_ids(bus)
    # the coordinator still takes missions: one to a point the reports left free
    taken = shapely.union_all(list(coord.map._geoms.values()))
    x0, y0, x1, y1 = coord.map.bounds
    grid = [[x0 + (x1 - x0) * (i + 0.5) / 10, y0 + (y1 - y0) * (j + 0.5) / 10]
            for i in range(10) for j in range(10)]
    free = next(q for q in grid if taken.is_empty or taken.distance(shapely.Point(q)) > 2.0)
    assert _submit(bus, _dumps({"goal": free})).ok


# -- scenario files ------------------------------------------------------------------

VALID = [json.loads(p.read_text()) for p in sorted(SCENARIOS.glob("*.json"))]


def _paths(doc: Any, at: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [at]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _paths(v, (*at, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc[:20]):
            out += _paths(v, (*at, i))
    return out


def _mutate(doc: Any, rnd: random.Random, value: Any) -> Any:
    """``doc`` with one random node replaced, removed, or its list duplicated."""
    doc = json.loads(json.dumps(doc))
    where = rnd.choice(_paths(doc)[1:])
    parent = doc
    for k in where[:-1]:
        parent = parent[k]
    last = where[-1]
    op = rnd.randrange(3)
    if op == 0:
        parent[last] = value
    elif op == 1:
        del parent[last]
    else:
        parent[last] = [parent[last]] * rnd.randrange(0, 4)
    return doc


def _must_fail_cleanly(path: Path) -> None:
    try:
        load_scenario(path)
    except ScenarioError as err:
        assert "\n" not in str(err) and str(err)


@fuzz(500)
@given(st.integers(0, len(VALID) - 1), st.randoms(use_true_random=False), json_values,
       st.sampled_from([".json", ".yaml"]))
def test_mutated_scenarios_fail_with_one_scenario_error(
    tmp_path: Path, k: int, rnd: random.Random, value: Any, suffix: str
) -> None:
    import yaml

    doc = _mutate(VALID[k], rnd, value)
    path = tmp_path / f"s{suffix}"
    text = json.dumps(doc, allow_nan=True) if suffix == ".json" else yaml.safe_dump(doc)
    path.write_text(text)
    _must_fail_cleanly(path)


@fuzz(500)
@given(st.one_of(st.text(max_size=300), json_values.map(lambda v: json.dumps(v, allow_nan=True)),
                 st.binary(max_size=200).map(lambda b: b.decode("latin-1"))),
       st.sampled_from([".json", ".yaml", ".yml"]))
@example(text="a: &x [*x]", suffix=".yaml")
@example(text="[" * 5000, suffix=".yaml")
@example(text="[" * 100_000, suffix=".json")
@example(text="!!python/object:os.system ls", suffix=".yaml")
@example(text="name: x\nbounds: 2020-01-01\n", suffix=".yaml")
@example(text="{1: 2, null: [3]}", suffix=".yaml")
def test_random_scenario_text_fails_with_one_scenario_error(
    tmp_path: Path, text: str, suffix: str
) -> None:
    path = tmp_path / f"s{suffix}"
    path.write_bytes(text.encode("utf-8", "surrogatepass"))
    _must_fail_cleanly(path)


# -- MCAP files ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    from .test_recording import record_run

    path = tmp_path_factory.mktemp("fuzz") / "good.mcap"
    record_run(path, chunk_size=2_000)
    return path.read_bytes()


def _read_all(path: Path) -> None:
    try:
        rec = read_run_files(path)
    except RecordingError as err:
        assert "\n" not in str(err) and str(err)
        return
    file_report(rec)
    run_report(decode_run(rec))
    assert rec.lost() or rec.complete


@fuzz(600)
@given(data=st.data())
def test_damaged_recordings_are_read_as_far_as_they_go(
    tmp_path: Path, recording: bytes, data: st.DataObject
) -> None:
    kind = data.draw(st.sampled_from(["truncate", "flip", "both", "random", "magic+random"]))
    raw = bytearray(recording)
    if kind in ("truncate", "both"):
        raw = raw[: data.draw(st.integers(0, len(raw)))]
    if kind in ("flip", "both") and raw:
        for _ in range(data.draw(st.integers(1, 8))):
            i = data.draw(st.integers(0, len(raw) - 1))
            raw[i] ^= 1 << data.draw(st.integers(0, 7))
    if kind == "random":
        raw = bytearray(data.draw(st.binary(max_size=500)))
    if kind == "magic+random":
        raw = bytearray(recording[:8] + data.draw(st.binary(max_size=500)))
    path = tmp_path / "x.mcap"
    path.write_bytes(bytes(raw))
    _read_all(path)


def test_damaged_recordings_through_the_cli(tmp_path: Path, recording: bytes,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    rnd = random.Random(5)
    for n in range(30):
        raw = bytearray(recording[: rnd.randrange(len(recording) + 1)])
        for _ in range(rnd.randrange(4)):
            if raw:
                raw[rnd.randrange(len(raw))] ^= 1 << rnd.randrange(8)
        path = tmp_path / f"x{n}.mcap"
        path.write_bytes(bytes(raw))
        for args in (["inspect", str(path)], ["inspect", "--json", str(path)]):
            assert main(args) in (0, 1, 2)
            err = capsys.readouterr().err
            assert "Traceback" not in err
    (tmp_path / "not.mcap").write_text("hello")
    assert main(["inspect", str(tmp_path / "not.mcap")]) == 2
    assert "not an MCAP file" in capsys.readouterr().err

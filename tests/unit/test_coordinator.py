"""The coordinator's logic on the in-memory bus: missions, errors, map merging, replans."""

from __future__ import annotations

import json
import math

import pytest

from nrobotic.bus import MemoryBus
from nrobotic.keys import Keys
from nrobotic.messages import (
    Event,
    FleetMsg,
    MapMsg,
    Mission,
    MissionReply,
    ObstacleReport,
    PathMsg,
    Pose,
    ReplanRequest,
    decode,
    encode,
)
from nrobotic.planner.scenario import parse_scenario
from nrobotic.platform.coordinator import Coordinator

KEYS = Keys()

SCENARIO = {
    "name": "t",
    "bounds": [0, 0, 50, 50],
    "obstacles": [{"id": "box", "polygon": [[20, 20], [30, 20], [30, 30], [20, 30]]}],
    "robots": [
        {"id": "a", "start": [2, 2], "radius": 0.5},
        {"id": "b", "start": [48, 48], "radius": 0.5},
    ],
}


@pytest.fixture
def setup() -> tuple[MemoryBus, Coordinator]:
    bus = MemoryBus()
    coord = Coordinator(bus, parse_scenario(SCENARIO), KEYS)
    coord.start()
    for rid, (x, y) in (("a", (2, 2)), ("b", (48, 48))):
        bus.token(KEYS.alive(rid))
        bus.put(KEYS.pose(rid), encode(Pose(stamp_ns=1, robot_id=rid, x=x, y=y, theta=0,
                                            radius=0.5)))
    return bus, coord


def submit(bus: MemoryBus, body: object) -> MissionReply:
    raw = body if isinstance(body, bytes) else json.dumps(body).encode()
    (reply,) = bus.query(KEYS.mission_submit, raw)
    return decode(MissionReply, reply)


def states(bus: MemoryBus, mid: str) -> list[str]:
    return [decode(Mission, p).state for k, p in bus.log if k == KEYS.mission(mid)]


@pytest.mark.parametrize(
    ("body", "code", "field"),
    [
        (b"{not json", "malformed_json", None),
        (b"[1, 2]", "invalid_request", None),
        ({"goal": [1]}, "invalid_type", "goal"),
        ({"goal": ["a", 2]}, "invalid_type", "goal.0"),
        ({"goal": [1, 2], "robot": 7}, "invalid_type", "robot"),
        ({"goal": [1, 2], "colour": "red"}, "unknown_field", "colour"),
        ({}, "missing_field", "goal"),
        (b'{"goal": [NaN, 1]}', "non_finite", "goal"),
        (b'{"goal": [Infinity, 1]}', "non_finite", "goal"),
        ({"goal": [60, 1]}, "out_of_bounds", "goal"),
        ({"goal": [25, 25]}, "inside_obstacle", "goal"),
        ({"goal": [30.2, 25]}, "inside_obstacle", "goal"),
        ({"goal": [5, 5], "robot": "zz"}, "unknown_robot", "robot"),
        ({"goal": [5, 5], "id": "submit"}, "invalid_id", "id"),
        ({"goal": [5, 5], "id": "a/b"}, "invalid_id", "id"),
    ],
)
def test_bad_missions_get_structured_errors(
    setup: tuple[MemoryBus, Coordinator], body: object, code: str, field: str | None
) -> None:
    bus, coord = setup
    reply = submit(bus, body)
    assert not reply.ok
    assert reply.error is not None
    assert reply.error.code == code, reply.error
    assert reply.error.field == field
    assert reply.error.message
    assert coord.missions == {}
    # every answered submission is also published for recordings
    logged = [k for k, _ in bus.log if k == KEYS.mission_requests]
    assert logged


def test_mission_to_named_robot_is_assigned_and_follows_robot_events(
    setup: tuple[MemoryBus, Coordinator],
) -> None:
    bus, coord = setup
    reply = submit(bus, {"goal": [10, 40], "robot": "b"})
    assert reply.ok and reply.mission is not None
    mid = reply.mission.id
    assert states(bus, mid) == ["queued", "assigned"]
    assert coord.robots["b"].mission_id == mid
    for kind in ("planned", "replanning", "planned", "arrived"):
        bus.put(KEYS.events("b"), encode(Event(stamp_ns=2, robot_id="b", kind=kind,
                                               mission_id=mid)))
    assert states(bus, mid) == ["queued", "assigned", "moving", "replanning", "moving",
                                "succeeded"]
    assert coord.robots["b"].mission_id is None


def test_a_failure_told_by_the_pose_first_keeps_the_events_reason(
    setup: tuple[MemoryBus, Coordinator],
) -> None:
    """Poses and events come on different keys, in no fixed order between them: the
    pose of a robot that has just failed (no mission, state failed) can come before
    its failed event. The mission ends at once, and takes the event's reason when it
    comes (a recorded run had lost it: "failed while the coordinator was away")."""
    bus, coord = setup
    mid = submit(bus, {"goal": [10, 40], "robot": "b"}).mission.id  # type: ignore[union-attr]
    bus.put(KEYS.events("b"), encode(Event(stamp_ns=2, robot_id="b", kind="planned",
                                           mission_id=mid)))
    later = coord.clock.now_ns() + 1
    bus.put(KEYS.pose("b"), encode(Pose(stamp_ns=later, robot_id="b", x=40, y=40, theta=0,
                                        radius=0.5, state="failed")))
    last = decode(Mission, [p for k, p in bus.log if k == KEYS.mission(mid)][-1])
    assert last.state == "failed"
    why = "goal unreachable: the sensed objects close every way"
    bus.put(KEYS.events("b"), encode(Event(stamp_ns=later, robot_id="b", kind="failed",
                                           reason=why, mission_id=mid)))
    last = decode(Mission, [p for k, p in bus.log if k == KEYS.mission(mid)][-1])
    assert (last.state, last.reason) == ("failed", why)
    assert coord.missions[mid].reason == why
    assert coord.robots["b"].mission_id is None


def test_unnamed_mission_goes_to_the_nearest_idle_robot(
    setup: tuple[MemoryBus, Coordinator],
) -> None:
    bus, coord = setup
    reply = submit(bus, {"goal": [45, 40]})
    assert reply.ok
    assert coord.robots["b"].mission_id == reply.mission.id  # type: ignore[union-attr]
    second = submit(bus, {"goal": [45, 41]})
    assert coord.robots["a"].mission_id == second.mission.id  # type: ignore[union-attr]
    third = submit(bus, {"goal": [45, 42]})
    assert states(bus, third.mission.id) == ["queued"]  # type: ignore[union-attr]


def test_retried_submission_with_client_id_is_not_duplicated(
    setup: tuple[MemoryBus, Coordinator],
) -> None:
    bus, coord = setup
    body = {"goal": [10, 10], "robot": "a", "id": "job-1"}
    first = submit(bus, body)
    again = submit(bus, body)
    assert first.ok and again.ok
    assert again.mission is not None and again.mission.id == "job-1"
    assert list(coord.missions) == ["job-1"]
    clash = submit(bus, {**body, "goal": [11, 10]})
    assert not clash.ok and clash.error is not None and clash.error.code == "id_conflict"


def test_cancel_and_list(setup: tuple[MemoryBus, Coordinator]) -> None:
    bus, _coord = setup
    mid = submit(bus, {"goal": [10, 10], "robot": "a"}).mission.id  # type: ignore[union-attr]
    (raw,) = bus.query(KEYS.mission_cancel, json.dumps({"id": mid}).encode())
    assert decode(MissionReply, raw).ok
    assert states(bus, mid)[-1] == "cancelled"
    (raw,) = bus.query(KEYS.mission_cancel, json.dumps({"id": mid}).encode())
    assert decode(MissionReply, raw).error.code == "already_finished"  # type: ignore[union-attr]
    (raw,) = bus.query(KEYS.mission_cancel, json.dumps({"id": "nope"}).encode())
    assert decode(MissionReply, raw).error.code == "unknown_mission"  # type: ignore[union-attr]
    (raw,) = bus.query(KEYS.mission_list, b"{}")
    assert [m["id"] for m in json.loads(raw)["missions"]] == [mid]


def test_lost_robot_fails_its_mission(setup: tuple[MemoryBus, Coordinator]) -> None:
    bus = MemoryBus()
    coord = Coordinator(bus, parse_scenario(SCENARIO), KEYS)
    coord.start()
    token = bus.token(KEYS.alive("a"))
    bus.put(KEYS.pose("a"), encode(Pose(stamp_ns=1, robot_id="a", x=2, y=2, theta=0)))
    mid = submit(bus, {"goal": [10, 10], "robot": "a"}).mission.id  # type: ignore[union-attr]
    token.undeclare()
    last = decode(Mission, [p for k, p in bus.log if k == KEYS.mission(mid)][-1])
    assert (last.state, last.reason) == ("failed", "robot_lost")


def report(bus: MemoryBus, poly: list[tuple[float, float]], robot: str = "a") -> None:
    bus.put(KEYS.obstacle_reports, encode(ObstacleReport(stamp_ns=3, robot_id=robot,
                                                        polygon=poly)))


def maps(bus: MemoryBus) -> list[MapMsg]:
    return [decode(MapMsg, p) for k, p in bus.log if k == KEYS.map]


def test_reports_merge_into_one_growing_obstacle(setup: tuple[MemoryBus, Coordinator]) -> None:
    bus, _coord = setup
    v0 = maps(bus)[-1].version
    report(bus, [(5, 40), (8, 40), (8, 43), (5, 43)])
    report(bus, [(7, 40), (10, 40), (10, 43), (7, 43)], robot="b")
    m = maps(bus)[-1]
    assert m.version == v0 + 2
    found = [o for o in m.obstacles if o.source == "discovered"]
    assert len(found) == 1
    xs = [p[0] for p in found[0].polygon]
    assert min(xs) == pytest.approx(5) and max(xs) == pytest.approx(10)
    assert found[0].reported_by == ["a", "b"]
    report(bus, [(40, 5), (42, 5), (42, 7), (40, 7)])
    assert len([o for o in maps(bus)[-1].obstacles if o.source == "discovered"]) == 2
    # a late joiner gets the current map from the queryable
    (raw,) = bus.query(KEYS.map, b"")
    assert decode(MapMsg, raw).version == maps(bus)[-1].version


def test_a_discovered_obstacle_seen_through_is_cleared_unless_it_grew_since(
    setup: tuple[MemoryBus, Coordinator],
) -> None:
    bus, coord = setup
    report(bus, [(5, 40), (8, 40), (8, 43), (5, 43)])
    report(bus, [(40, 5), (42, 5), (42, 7), (40, 7)])
    m = maps(bus)[-1]
    d1, d2 = (o for o in m.obstacles if o.source == "discovered")

    def clear(oid: str, version: int, robot: str = "b") -> None:
        bus.put(KEYS.obstacle_reports, encode(ObstacleReport(
            stamp_ns=4, robot_id=robot, polygon=[(0, 0), (1, 0), (1, 1)], clears=oid,
            map_version=version)))

    # D2 grows after the version the clearing robot knew: its clear is refused
    v_known = m.version
    report(bus, [(41, 6), (44, 6), (44, 9), (41, 9)])
    clear(d2.id, v_known)
    assert any(f"clears '{d2.id}': its outline changed" in line for line in coord.log)
    clear("box", v_known)
    assert any("a known obstacle is never cleared" in line for line in coord.log)
    clear("D99", v_known)
    assert any("'D99': no such obstacle" in line for line in coord.log)
    v = maps(bus)[-1].version
    assert coord.map.version == v  # none of them changed the map
    clear(d1.id, v_known)
    after = maps(bus)[-1]
    assert after.version == v + 1
    assert {o.id for o in after.obstacles} == {"box", d2.id}
    # a report there later is a new obstacle
    report(bus, [(5, 40), (8, 40), (8, 43), (5, 43)])
    assert len([o for o in maps(bus)[-1].obstacles if o.source == "discovered"]) == 2


@pytest.mark.parametrize(
    ("poly", "why"),
    [
        ([(0, 0), (1, 1), (1, 0), (0, 1)], "invalid polygon"),
        ([(0, 0), (1, 1)], "at least 3"),
        ([(0, 0), (1, 1), (2, 2)], "zero area"),
        ([(100, 100), (101, 100), (101, 101)], "outside the map"),
        ([(0, 0), (50, 0), (50, 50), (0, 50)], "quarter of the map"),
        # NaN cannot travel as JSON: it arrives as null and the report is malformed
        ([(0, 0), (math.nan, 0), (1, 1)], "malformed"),
    ],
)
def test_bad_reports_are_rejected_with_a_reason(
    setup: tuple[MemoryBus, Coordinator], poly: list[tuple[float, float]], why: str
) -> None:
    bus, coord = setup
    v = coord.map.version
    report(bus, poly)
    assert coord.map.version == v
    assert any(why in line for line in coord.log), coord.log


def test_robot_whose_path_crosses_a_new_obstacle_is_asked_to_replan(
    setup: tuple[MemoryBus, Coordinator],
) -> None:
    bus, _coord = setup
    submit(bus, {"goal": [10, 45], "robot": "a"})
    submit(bus, {"goal": [45, 10], "robot": "b"})
    bus.put(KEYS.path("a"), encode(PathMsg(stamp_ns=1, robot_id="a", points=[(2, 2), (10, 45)],
                                           planner="gsa", length=43.7)))
    bus.put(KEYS.path("b"), encode(PathMsg(stamp_ns=1, robot_id="b", points=[(48, 48), (45, 10)],
                                           planner="gsa", length=38.1)))
    report(bus, [(4, 20), (8, 20), (8, 24), (4, 24)], robot="b")
    asked = [decode(ReplanRequest, p).robot_id for k, p in bus.log if k.endswith("/replan")]
    assert asked == ["a"]


def test_fleet_snapshot(setup: tuple[MemoryBus, Coordinator]) -> None:
    bus, coord = setup
    coord.tick()
    snap = decode(FleetMsg, [p for k, p in bus.log if k == KEYS.fleet][-1])
    assert {r.robot_id for r in snap.robots} == {"a", "b"}
    assert all(r.alive for r in snap.robots)
